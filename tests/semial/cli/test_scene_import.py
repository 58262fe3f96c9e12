"""``semial scene import potsdam|pointcloud|rasters``: hand-made inputs (as in
tests/sim3d/importers/) and one real point cloud from ../shared/data (skipped where absent;
data: OpenDroneMap contributors, CC BY-SA 4.0)."""

import os
from pathlib import Path

import numpy as np
import pytest
import tifffile

from sim3d.classes import IGNORE, POTSDAM
from sim3d.scene import Scene
from tests.semial.cli.runner import assert_user_error, semial_cli
from tests.sim3d.importers.test_pointcloud import make_points, write_las

ROOT = Path(__file__).resolve().parents[3]
DATA = Path(os.environ.get("SEMIAL_SHARED_DATA", ROOT.parent / "shared" / "data"))
BRIGHTON = DATA / "odm-brighton" / "brighton_small.laz"


def potsdam_folder(root: Path) -> tuple[np.ndarray, np.ndarray]:
    """One 8 x 10 px tile 2_10 in the Potsdam layout: a 45 m building on 30 m ground, a
    row of trees, one boundary pixel. Returns its labels and DSM."""
    labels = np.zeros((8, 10), np.uint8)
    labels[2:5, 2:6] = 1  # building
    labels[6:, :] = 3  # tree
    labels[0, 0] = IGNORE  # boundary (black)
    dsm = np.full((8, 10), 30.0, np.float32)
    dsm[2:5, 2:6] = 45.0
    lut = np.zeros((256, 3), np.uint8)
    lut[: POTSDAM.num_classes] = POTSDAM.colours
    for sub in ("2_Ortho_RGB", "5_Labels_all", "1_DSM"):
        (root / sub).mkdir(parents=True)
    tifffile.imwrite(
        root / "2_Ortho_RGB" / "top_potsdam_2_10_RGB.tif", np.full((8, 10, 3), 90, np.uint8)
    )
    tifffile.imwrite(root / "5_Labels_all" / "top_potsdam_2_10_label.tif", lut[labels])
    tifffile.imwrite(root / "1_DSM" / "dsm_potsdam_02_10.tif", dsm)
    return labels, dsm


def test_import_potsdam_writes_the_tile_as_a_scene(tmp_path):
    labels, dsm = potsdam_folder(tmp_path / "potsdam")
    out = tmp_path / "scene"
    result = semial_cli(
        "scene", "import", "potsdam", tmp_path / "potsdam", "--tiles", "2_10", "--out", out
    )
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0] == f"wrote {out} (10 x 8 px at 0.05 m/px)"
    assert lines[1] == "scene potsdam: 0.5 x 0.4 m, 10 x 8 px"
    # heights relative to the ground (the 1st percentile, 30 m), said on the last line
    assert lines[-1] == "source height = scene z +30.000 m (meta height_shift_m)"
    scene = Scene.load(out)
    np.testing.assert_array_equal(scene.labels, labels)
    np.testing.assert_allclose(scene.dsm, dsm - 30.0)
    assert scene.meta["tiles"] == ["2_10"] and scene.meta["heights"] == "dsm"


def test_import_potsdam_refuses_bad_input_in_one_line(tmp_path):
    potsdam_folder(tmp_path / "potsdam")
    out = tmp_path / "scene"
    cmd = ("scene", "import", "potsdam", tmp_path / "potsdam", "--out", out)
    assert_user_error(semial_cli(*cmd, "--tiles", "2-10"), "ROW_COL")
    assert_user_error(semial_cli(*cmd, "--tiles", "3_3"), "top_potsdam_3_3_RGB.tif")
    assert_user_error(semial_cli(*cmd, "--tiles", "2_10", "--heights", "lidar"), "heights")
    assert not out.exists()
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("mine")
    result = semial_cli(
        "scene",
        "import",
        "potsdam",
        tmp_path / "potsdam",
        "--tiles",
        "2_10",
        "--out",
        tmp_path / "notes",
    )
    assert_user_error(result, "not a scene folder")
    assert [p.name for p in (tmp_path / "notes").iterdir()] == ["a.txt"]


def test_import_pointcloud_rasterises_a_las_file(tmp_path):
    cloud = write_las(tmp_path / "cloud.laz", *make_points())  # 12 x 8 m, ground at 100 m
    out = tmp_path / "scene"
    result = semial_cli("scene", "import", "pointcloud", cloud, "--out", out, "--gsd", "0.5")
    assert result.exit_code == 0, result.output
    assert result.stdout.splitlines()[0] == f"wrote {out} (24 x 16 px at 0.5 m/px)"
    scene = Scene.load(out)
    assert scene.shape == (16, 24) and scene.gsd == 0.5
    assert scene.meta["height_shift_m"] == pytest.approx(100.0)  # the ground is z = 0
    # the building (x 2..4 m, y 2..4 m) stands 6 m above it
    col, row = scene.to_pixel(3.0, 3.0)
    assert scene.dsm[int(row), int(col)] == pytest.approx(6.0, abs=0.01)
    assert scene.labels[int(row), int(col)] == POTSDAM.names.index("building")


def test_import_pointcloud_refuses_bad_input(tmp_path):
    out = tmp_path / "scene"
    cloud = write_las(tmp_path / "cloud.laz", *make_points())
    assert_user_error(
        semial_cli("scene", "import", "pointcloud", tmp_path / "none.laz", "--out", out), "none.laz"
    )
    assert_user_error(
        semial_cli("scene", "import", "pointcloud", cloud, "--out", out, "--gsd", "-1"), "gsd"
    )
    assert not out.exists()
    # malformed option text is a usage error of the command line (exit code 2, no traceback)
    result = semial_cli("scene", "import", "pointcloud", cloud, "--out", out, "--bounds", "1,2")
    assert result.exit_code == 2 and "need 4 values: XMIN,YMIN,XMAX,YMAX" in result.output
    assert "Traceback" not in result.output and not out.exists()


def test_import_a_real_drone_point_cloud(tmp_path):
    if not BRIGHTON.is_file():
        pytest.skip(f"real data set absent ({BRIGHTON}); put ../shared/data next to the repository")
    out = tmp_path / "brighton"
    result = semial_cli(
        "scene", "import", "pointcloud", BRIGHTON, "--out", out, "--name", "brighton"
    )
    assert result.exit_code == 0, result.output
    # the extent of ../shared/data/README.md: 106 x 97 m, at the automatic 0.25 m cells
    assert result.stdout.splitlines()[1] == "scene brighton: 106.2 x 97.2 m, 425 x 389 px"
    scene = Scene.load(out)
    lo, hi = scene.height_range
    shift = scene.meta["height_shift_m"]
    assert lo + shift == pytest.approx(156.6, abs=0.1) and hi + shift == pytest.approx(
        167.8, abs=0.1
    )


def test_import_rasters_without_labels_warns_that_every_pixel_is_ignore(tmp_path):
    rgb, dsm = tmp_path / "ortho.npy", tmp_path / "dsm.npy"
    np.save(rgb, np.full((8, 10, 3), 90, np.uint8))
    np.save(dsm, np.full((8, 10), 30.0, np.float32))
    out = tmp_path / "scene"
    result = semial_cli(
        "scene", "import", "rasters", "--rgb", rgb, "--dsm", dsm, "--gsd", "0.5", "--out", out
    )
    assert result.exit_code == 0, result.output
    lines = result.stderr.splitlines()
    assert lines[0].startswith("warning: neither the orthophoto nor the DSM has a georeference")
    assert lines[1].startswith("warning: no --labels, so every pixel is 'ignore'")
    assert (Scene.load(out).labels == IGNORE).all()
