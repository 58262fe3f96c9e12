"""The real data sets of ``../shared/data`` (see its README.md) import into usable scenes.

Figures checked against that README: extents, point-cloud height ranges, classes.
Data: OpenDroneMap contributors (CC BY-SA 4.0); AHN / PDOK (CC0); (c) swisstopo.
"""

import os
from pathlib import Path

import numpy as np
import pytest

from sim3d.camera import Intrinsics, camera_pose
from sim3d.classes import IGNORE
from sim3d.importers import PointCloudConfig
from sim3d.render import Renderer

ROOT = Path(__file__).resolve().parents[3]
DATA = Path(os.environ.get("SEMIAL_SHARED_DATA", ROOT.parent / "shared" / "data"))
BRIGHTON = DATA / "odm-brighton" / "brighton_small.laz"
DELFT = (DATA / "ahn3-delft" / "ahn3_cropped_1.laz", DATA / "ahn3-delft" / "ahn3_cropped_2.laz")
LAUSANNE = DATA / "swisstopo-lausanne" / "lidar.laz"
LAUSANNE_RGB = DATA / "swisstopo-lausanne" / "ref-img.tif"


def _need(*paths):
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        pytest.skip(
            f"real data sets absent ({', '.join(missing)}); put ../shared/data next to the "
            "repository or set SEMIAL_SHARED_DATA"
        )


@pytest.fixture(scope="module")
def brighton():
    _need(BRIGHTON)
    return PointCloudConfig((BRIGHTON,), name="brighton").build()


@pytest.fixture(scope="module")
def delft():
    _need(*DELFT)
    return PointCloudConfig(DELFT, name="delft").build()


@pytest.fixture(scope="module")
def lausanne():
    _need(LAUSANNE, LAUSANNE_RGB)
    return PointCloudConfig((LAUSANNE,), rgb=LAUSANNE_RGB, name="lausanne").build()


def _absolute_heights(scene):
    lo, hi = scene.height_range
    shift = scene.meta["height_shift_m"]
    return lo + shift, hi + shift


def _classes_seen_from_above(scene, altitude=40.0):
    """Distinct class ids in a 400 x 400 px, 90 degree nadir frame above the centre of the
    labelled cells."""
    rows, cols = np.nonzero(scene.labels != IGNORE)
    x, y = scene.to_xy(np.median(cols), np.median(rows))
    z = scene.height_range[1] + altitude
    frame = Renderer(scene).render(camera_pose(float(x), float(y), z), Intrinsics.from_fov())
    seen = np.unique(frame.labels[frame.valid])
    return set(seen[seen != IGNORE].tolist())


def test_brighton_drone_cloud_with_its_colours(brighton):
    s = brighton
    sx, sy = s.size_m
    assert s.gsd == 0.25  # about two points per cell
    assert sx == pytest.approx(106, abs=0.5) and sy == pytest.approx(97, abs=0.5)
    lo, hi = _absolute_heights(s)
    assert lo == pytest.approx(156.6, abs=0.1) and hi == pytest.approx(167.8, abs=0.1)
    assert s.meta["rgb_sources"]["points"] > 0.35 and s.meta["rgb_sources"]["synthetic"] == 0
    fr = s.class_fractions()
    # ground -> impervious or (green) low vegetation; class 3 -> low vegetation; 6 -> building
    assert 0.3 < fr["impervious"] < 0.7 and 0.3 < fr["low_vegetation"] < 0.7
    assert 0.002 < fr["building"] < 0.05
    assert fr["car"] == 0 and fr["clutter"] < 0.05
    # rotated about 45 degrees: the empty corners are no data
    assert 0.4 < s.ignore_fraction() < 0.7
    assert len(_classes_seen_from_above(s)) > 1


def test_delft_lidar_with_synthesised_colours(delft):
    s = delft
    sx, sy = s.size_m
    assert s.gsd == 0.5
    assert sx == pytest.approx(264, abs=1) and sy == pytest.approx(228, abs=1)
    x0, y0 = s.meta["origin_crs_m"]
    assert x0 == pytest.approx(84808, abs=0.5) and y0 == pytest.approx(447413, abs=0.5)
    lo, hi = _absolute_heights(s)
    assert -1.0 < lo < 0.0 and 25.0 < hi < 27.0  # NAP metres: streets near 0, roofs to 26 m
    assert s.meta["rgb_sources"]["synthetic"] > 0.85
    assert s.rgb[s.labels != IGNORE].std() > 10
    fr = s.class_fractions()
    # 1 unclassified (trees above 2 m, clutter below), 2 ground, 6 building, 9 water, 26 bridge
    assert 0.3 < fr["building"] < 0.5
    assert 0.1 < fr["tree"] < 0.3
    assert 0.2 < fr["impervious"] < 0.45
    assert 0.02 < fr["clutter"] < 0.15
    assert fr["low_vegetation"] == 0 and fr["car"] == 0
    assert s.ignore_fraction() < 0.15  # canals return no lidar
    assert len(_classes_seen_from_above(s)) > 1


def test_lausanne_lidar_with_its_orthophoto(lausanne):
    s = lausanne
    sx, sy = s.size_m
    assert s.gsd == 0.5  # the orthophoto's
    assert sx == pytest.approx(487, abs=1) and sy == pytest.approx(495, abs=1)
    assert s.meta["origin_crs_m"] == [2690000.0, 1234000.0]
    assert s.meta["crs"] == "EPSG:2056"
    # The orthophoto covers 437.5 x 200 m of the 487.5 x 495.5 m scene.
    assert s.meta["rgb_sources"]["orthophoto"] == pytest.approx(875 * 400 / (975 * 991), rel=1e-3)
    lo, hi = _absolute_heights(s)
    assert 400 < lo < 410 and 420 < hi < 440  # noise points (7, down to 280 m, up to 503 m) dropped
    fr = s.class_fractions()
    # 2 ground, 3/4/5 vegetation, 6 building, 10 rail, 15 tower, 17 bridge
    # (sparse returns from the shallow lake floor are ground, too: impervious unless green)
    assert 0.15 < fr["low_vegetation"] < 0.45
    assert 0.05 < fr["tree"] < 0.3
    assert 0.02 < fr["building"] < 0.1
    assert 0.3 < fr["impervious"] < 0.7
    assert fr["car"] == 0
    assert s.ignore_fraction() > 0.7  # mostly lake, which is not classified
    assert len(_classes_seen_from_above(s)) > 1
