"""Reading GeoTIFFs through rasterio: files written by rasterio itself in tmp_path, in the
variants real data comes in (compressions, CRSs, masks)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import Affine

from sim3d.importers import SceneImportError, read_raster
from sim3d.importers.geotiff import same_crs
from tests.fixtures import X0, Y0, write_tif


def smooth_rgb(h=32, w=48):
    """A smooth colour ramp (JPEG keeps it within a few levels) -> (h, w, 3) uint8."""
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x * 255 // w, y * 255 // h, np.full_like(x, 120)], -1).astype(np.uint8)


@pytest.mark.parametrize("compress", [None, "lzw", "deflate", "zstd"])
def test_lossless_compressions_read_exactly(tmp_path, compress):
    kw = {"compress": compress} if compress else {}
    rgb = smooth_rgb()
    z = np.linspace(400, 420, 32 * 48, dtype=np.float32).reshape(32, 48)
    r = read_raster(write_tif(tmp_path / "rgb.tif", rgb, **kw))
    d = read_raster(write_tif(tmp_path / "dsm.tif", z, **kw, nodata=-9999.0))
    np.testing.assert_array_equal(r.data, rgb)
    np.testing.assert_array_equal(d.data, z)
    assert r.data.dtype == np.uint8 and d.data.dtype == np.float32
    assert (r.geo.x0, r.geo.y0, r.geo.gsd_x, r.geo.gsd_y) == (X0, Y0, 0.25, 0.25)
    assert r.geo.crs == "EPSG:32632" and r.nodata is None and d.nodata == -9999.0
    assert r.geo.bounds(r.shape) == (1000.0, 1997.0, 1012.0, 2005.0)


@pytest.mark.parametrize("photometric", ["ycbcr", "rgb"])
def test_jpeg_compressed_rgb(tmp_path, photometric):
    rgb = smooth_rgb()
    path = write_tif(
        tmp_path / "ortho.tif", rgb, compress="jpeg", photometric=photometric, tiled=True
    )
    r = read_raster(path)
    assert r.data.shape == (32, 48, 3) and r.data.dtype == np.uint8
    assert np.abs(r.data.astype(int) - rgb).mean() < 3  # lossy, but the same picture
    assert r.geo.gsd_x == 0.25 and r.geo.crs == "EPSG:32632"


def test_geographic_crs_is_refused_with_the_reprojection_to_run(tmp_path):
    # What the issue met: a degree-based orthophoto imported as "0.0 x 0.0 m at 5e-06 m/px".
    path = write_tif(
        tmp_path / "ortho.tif", smooth_rgb(), crs="EPSG:4326",
        transform=Affine(5e-6, 0.0, 7.0, 0.0, -5e-6, 46.5),
    )  # fmt: skip
    with pytest.raises(SceneImportError) as err:
        read_raster(path, "orthophoto")
    text = str(err.value)
    assert "orthophoto" in text and "EPSG:4326 (geographic: degrees, not metres)" in text
    out = tmp_path / "ortho-metres.tif"
    assert f"`gdalwarp -t_srs EPSG:32632 -r bilinear {path} {out}`" in text
    rio = f"rio warp {path} {out} --dst-crs EPSG:32632 --resampling bilinear"
    assert f"`{rio}`" in text
    # The command given works, and its output reads in metres.
    cli = Path(sys.executable).with_name("rio")
    subprocess.run([str(cli), *rio.split()[1:]], check=True, capture_output=True)
    warped = read_raster(out)
    assert warped.geo.crs == "EPSG:32632"
    assert 0.3 < warped.geo.gsd_x < 0.6  # 5e-6 degrees is about 0.38-0.56 m here


def test_labels_are_told_to_reproject_by_nearest(tmp_path):
    path = write_tif(
        tmp_path / "labels.tif", np.zeros((8, 8), np.uint8), crs="EPSG:4326",
        transform=Affine(1e-5, 0.0, -70.0, 0.0, -1e-5, -33.0),
    )  # fmt: skip
    with pytest.raises(SceneImportError, match=r"-t_srs EPSG:32719 -r near .*--resampling nearest"):
        read_raster(path, "label raster")  # Santiago de Chile: UTM 19 south


def test_a_crs_in_feet_is_refused(tmp_path):
    path = write_tif(tmp_path / "ny.tif", np.zeros((8, 8), np.float32), crs="EPSG:2263")
    with pytest.raises(SceneImportError, match=r"EPSG:2263 \(its unit is the US survey foot"):
        read_raster(path, "DSM")


def test_rotated_grid_is_refused(tmp_path):
    rotated = Affine.translation(X0, Y0) @ Affine.rotation(10) @ Affine.scale(0.25, -0.25)
    path = write_tif(tmp_path / "rot.tif", np.zeros((8, 8), np.float32), transform=rotated)
    with pytest.raises(SceneImportError, match=r"rotated or not north-up .*`gdalwarp"):
        read_raster(path, "DSM")


def test_plain_tiff_has_no_georeference(tmp_path):
    r = read_raster(write_tif(tmp_path / "plain.tif", smooth_rgb(), crs=None, transform=False))
    assert r.geo is None and r.data.shape == (32, 48, 3)


def test_a_transform_without_crs_keeps_the_placement(tmp_path):
    r = read_raster(write_tif(tmp_path / "nocrs.tif", np.zeros((4, 6), np.float32), crs=None))
    assert (r.geo.x0, r.geo.y0, r.geo.gsd_x, r.geo.crs) == (X0, Y0, 0.25, "")


def test_an_internal_mask_band_is_read(tmp_path):
    path = tmp_path / "masked.tif"
    write_tif(path, smooth_rgb())
    with rasterio.Env(GDAL_TIFF_INTERNAL_MASK=True), rasterio.open(path, "r+") as dst:
        mask = np.full((32, 48), 255, np.uint8)
        mask[:, :10] = 0
        dst.write_mask(mask)
    r = read_raster(path)
    assert r.mask is not None and r.mask.shape == (32, 48)
    assert not r.mask[:, :10].any() and r.mask[:, 10:].all()


def test_rgba_keeps_its_alpha_band(tmp_path):
    rgba = np.dstack([smooth_rgb(), np.full((32, 48), 255, np.uint8)])
    rgba[0, 0, 3] = 0
    r = read_raster(write_tif(tmp_path / "rgba.tif", rgba, photometric="rgb", alpha="yes"))
    assert r.data.shape == (32, 48, 4) and r.data[0, 0, 3] == 0 and r.mask is None


def test_reading_writes_nothing_beside_the_file(tmp_path):
    path = write_tif(tmp_path / "dsm.tif", np.ones((8, 8), np.float32), nodata=-9999.0)
    before = sorted(p.name for p in tmp_path.iterdir())
    read_raster(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no dsm.tif.aux.xml


def test_same_crs_compares_definitions_not_spellings():
    from rasterio.crs import CRS

    assert same_crs("EPSG:2056", CRS.from_epsg(2056).to_wkt())
    assert not same_crs("EPSG:2056", "EPSG:32632")
    assert same_crs("", "EPSG:32632")  # a raster that names none matches any


def test_a_crs_without_a_geotransform_is_no_georeference(tmp_path):
    r = read_raster(
        write_tif(tmp_path / "crs-only.tif", np.zeros((4, 6), np.float32), transform=False)
    )
    assert r.geo is None
