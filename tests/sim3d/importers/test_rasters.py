"""Orthophoto + DSM (+ labels) rasters: hand-made GeoTIFFs written into tmp_path."""

import numpy as np
import pytest
import tifffile
from typer.testing import CliRunner

from sim3d.classes import IGNORE
from sim3d.importers import RastersConfig, SceneImportError, SceneImportWarning, read_raster
from sim3d.scene import Scene

X0, Y0 = 1000.0, 2005.0  # north-west corner, CRS metres


def geotiff(path, data, gsd, x0=X0, y0=Y0, nodata=None, epsg=None):
    """Write ``data`` with ModelPixelScale / ModelTiepoint (+ GDAL no-data, EPSG) tags."""
    tags = [
        (33550, "d", 3, (gsd, gsd, 0.0), False),
        (33922, "d", 6, (0.0, 0.0, 0.0, x0, y0, 0.0), False),
    ]
    if nodata is not None:
        tags.append((42113, "s", 0, str(nodata), False))
    if epsg is not None:
        tags.append((34735, "H", 8, (1, 1, 0, 1, 3072, 0, 1, epsg), False))
    tifffile.imwrite(path, data, extratags=tags)
    return path


def plane(h, w, gsd, x0=X0, y0=Y0):
    """z = 0.1 x + 0.2 y - const at the pixel centres (CRS metres) -> (h, w) float32."""
    x = x0 + (np.arange(w) + 0.5) * gsd
    y = y0 - (np.arange(h) + 0.5) * gsd
    return (0.1 * (x[None] - X0) + 0.2 * (y[:, None] - 2000.0) + 50.0).astype(np.float32)


@pytest.fixture
def ortho(tmp_path):
    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[..., 1] = 120
    return geotiff(tmp_path / "odm_orthophoto.tif", rgb, 0.25, epsg=32632)


def test_geotiff_tags_read(ortho):
    r = read_raster(ortho)
    assert r.geo is not None
    assert (r.geo.x0, r.geo.y0, r.geo.gsd_x, r.geo.gsd_y) == (X0, Y0, 0.25, 0.25)
    assert r.geo.crs == "EPSG:32632"
    assert r.geo.bounds(r.shape) == (1000.0, 2000.0, 1007.5, 2005.0)


def test_same_grid_import_reads_gsd_and_origin(tmp_path, ortho):
    dsm = geotiff(tmp_path / "dsm.tif", plane(20, 30, 0.25), 0.25)
    scene = RastersConfig(ortho, dsm, shift_ground=False).build()
    assert scene.shape == (20, 30)
    assert scene.gsd == 0.25
    assert scene.size_m == (7.5, 5.0)
    assert scene.meta["origin_crs_m"] == [1000.0, 2000.0]  # the south-west corner
    assert scene.meta["crs"] == "EPSG:32632"
    np.testing.assert_allclose(scene.dsm, plane(20, 30, 0.25), atol=1e-5)
    assert scene.ignore_fraction() == 1.0  # no label raster given


def test_mismatched_dsm_resampled_to_the_ortho_grid(tmp_path, ortho):
    # Half the resolution over the same area: bilinear on a plane is exact inside.
    dsm = geotiff(tmp_path / "dsm.tif", plane(10, 15, 0.5), 0.5)
    scene = RastersConfig(ortho, dsm).build()
    assert scene.shape == (20, 30)
    shift = scene.meta["height_shift_m"]
    assert scene.meta["dsm_resampled"] == "georeferenced"
    np.testing.assert_allclose(
        scene.dsm[1:-1, 1:-1] + shift, plane(20, 30, 0.25)[1:-1, 1:-1], atol=1e-3
    )


def test_dsm_smaller_than_ortho_leaves_nodata_as_ignore(tmp_path, ortho):
    # The DSM covers only the western half: the eastern half is no-data -> ignore.
    dsm = geotiff(tmp_path / "dsm.tif", plane(20, 15, 0.25), 0.25)
    labels = np.ones((20, 30), np.uint8)
    lab = geotiff(tmp_path / "labels.tif", labels, 0.25)
    scene = RastersConfig(ortho, dsm, labels=lab).build()
    assert np.all(scene.labels[:, :15] == 1)
    assert np.all(scene.labels[:, 15:] == IGNORE)
    assert np.isfinite(scene.dsm).all()


def test_nodata_values_become_ignore(tmp_path, ortho):
    z = plane(20, 30, 0.25)
    z[4:6, 7:9] = -32767.0
    z[10, 10] = np.nan
    dsm = geotiff(tmp_path / "dsm.tif", z, 0.25, nodata=-32767)
    lab = np.full((20, 30), 3, np.uint8)
    lab[0, :] = 7  # the label file's own no-data value
    labels = geotiff(tmp_path / "labels.tif", lab, 0.25, nodata=7)
    scene = RastersConfig(ortho, dsm, labels=labels).build()
    assert np.all(scene.labels[4:6, 7:9] == IGNORE) and scene.labels[10, 10] == IGNORE
    assert np.all(scene.labels[0] == IGNORE)
    assert np.count_nonzero(scene.labels == 3) == 20 * 30 - 30 - 5
    # Holes filled from their neighbours: close to the plane, not -32767.
    shift = scene.meta["height_shift_m"]
    assert abs(scene.dsm[5, 8] + shift - z[5, 9]) < 0.5


def test_rgba_alpha_and_colour_labels(tmp_path):
    rgba = np.full((6, 8, 4), 255, np.uint8)
    rgba[:, :2, 3] = 0  # transparent = outside the survey
    ortho = geotiff(tmp_path / "o.tif", rgba, 0.1)
    dsm = geotiff(tmp_path / "d.tif", np.zeros((6, 8), np.float32), 0.1)
    colours = np.zeros((6, 8, 3), np.uint8)
    colours[:] = (0, 0, 255)  # building
    colours[0, 5] = (0, 0, 0)  # boundary
    labels = tmp_path / "l.tif"
    tifffile.imwrite(labels, colours)
    scene = RastersConfig(ortho, dsm, labels=labels).build()
    assert np.all(scene.labels[:, :2] == IGNORE)
    assert scene.labels[0, 5] == IGNORE
    assert np.count_nonzero(scene.labels == 1) == 6 * 6 - 1


def test_png_and_npy_need_a_gsd(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "rgb.png"), np.full((10, 12, 3), 90, np.uint8))
    np.save(tmp_path / "dsm.npy", np.full((10, 12), 3.0, np.float32))
    with pytest.raises(SceneImportError, match="no GeoTIFF georeference; pass its ground"):
        RastersConfig(tmp_path / "rgb.png", tmp_path / "dsm.npy").build()
    with pytest.warns(SceneImportWarning, match="taken to lie on the orthophoto's grid"):
        scene = RastersConfig(tmp_path / "rgb.png", tmp_path / "dsm.npy", gsd=0.2).build()
    assert scene.shape == (10, 12) and scene.gsd == 0.2
    assert "origin_crs_m" not in scene.meta
    assert scene.meta["dsm_placement"] == "assumed aligned"
    np.testing.assert_allclose(scene.dsm + scene.meta["height_shift_m"], 3.0)


def test_a_dsm_without_georeference_of_another_size_is_refused_not_stretched(tmp_path, ortho):
    # It was stretched over the orthophoto's extent, silently.
    np.save(tmp_path / "dsm.npy", np.full((5, 6), 3.0, np.float32))
    with pytest.raises(
        SceneImportError,
        match=r"the DSM has no georeference, so the DSM .*dsm.npy \(6 x 5 px\) cannot be "
        r"placed on the orthophoto .*odm_orthophoto.tif \(30 x 20 px\)",
    ):
        RastersConfig(ortho, tmp_path / "dsm.npy").build()


def test_label_raster_of_another_size_is_refused(tmp_path, ortho):
    dsm = geotiff(tmp_path / "dsm.tif", plane(20, 30, 0.25), 0.25)
    labels = geotiff(tmp_path / "labels.tif", np.zeros((10, 15), np.uint8), 0.5)
    with pytest.raises(SceneImportError, match=r"is 15 x 10 px but the orthophoto is 30 x 20"):
        RastersConfig(ortho, dsm, labels=labels).build()


def test_label_ids_outside_the_table_are_refused(tmp_path, ortho):
    dsm = geotiff(tmp_path / "dsm.tif", plane(20, 30, 0.25), 0.25)
    lab = np.zeros((20, 30), np.uint8)
    lab[0, 0] = 9
    labels = geotiff(tmp_path / "labels.tif", lab, 0.25)
    with pytest.raises(SceneImportError, match=r"holds ids 9 \(1 px\)"):
        RastersConfig(ortho, dsm, labels=labels).build()


def test_unreadable_and_missing_files(tmp_path, ortho):
    bad = tmp_path / "dsm.tif"
    bad.write_bytes(b"this is not a tiff")
    with pytest.raises(SceneImportError, match=r"cannot read .*dsm.tif as a TIFF"):
        RastersConfig(ortho, bad).build()
    with pytest.raises(SceneImportError, match="does not exist"):
        RastersConfig(ortho, tmp_path / "nope.tif").build()
    with pytest.raises(SceneImportError, match="unsupported raster format '.xyz'"):
        (tmp_path / "a.xyz").write_text("1 2 3")
        RastersConfig(ortho, tmp_path / "a.xyz").build()


def test_dsm_outside_the_ortho_is_refused(tmp_path, ortho):
    dsm = geotiff(tmp_path / "dsm.tif", plane(20, 30, 0.5), 0.5, x0=5000.0)
    with pytest.raises(SceneImportError, match="does not overlap"):
        RastersConfig(ortho, dsm).build()


def test_cli_import_rasters(tmp_path, ortho):
    from semial.cli import app

    dsm = geotiff(tmp_path / "dsm.tif", plane(10, 15, 0.5), 0.5)
    out = tmp_path / "scene"
    result = CliRunner().invoke(
        app,
        ["scene", "import", "rasters", "--rgb", str(ortho), "--dsm", str(dsm), "--out", str(out)],
    )
    assert result.exit_code == 0, result.output
    assert "7.5 x 5.0 m" in result.output
    scene = Scene.load(out)
    assert scene.shape == (20, 30) and scene.meta["origin_crs_m"] == [1000.0, 2000.0]


def test_damaged_rasters_are_named_never_a_traceback(tmp_path, ortho):
    """Cut, shortened and byte-flipped GeoTIFFs and .npy files (what fuzzing found: a
    TypeError inside tifffile, a tokenizer error inside numpy's header parser) give a
    SceneImportError naming the file, or load."""
    np.save(tmp_path / "dsm.npy", np.zeros((4, 5), np.float32))
    for good in (ortho, tmp_path / "dsm.npy"):
        data = good.read_bytes()
        for k in range(60):
            at = (k * 7919) % len(data)
            if k % 3 == 0:
                bad = data[:at]
            elif k % 3 == 1:
                bad = data[:at] + data[at + 299 :]
            else:
                bad = data[:at] + bytes(b ^ 0xFF for b in data[at : at + 4]) + data[at + 4 :]
            path = tmp_path / f"bad{good.suffix}"
            path.write_bytes(bad)
            try:
                read_raster(path)
            except SceneImportError as err:
                assert str(path) in str(err)


def test_a_raster_that_is_not_an_image_is_refused(tmp_path, ortho):
    # What the fuzz run of 2026-12-24 found: a damaged TIFF whose first page reads as an
    # empty 1-D array reached the size message as lab.shape[1] (an IndexError).
    for shape in ((0,), (7,), (2, 3, 4, 5), (0, 4)):
        path = tmp_path / "odd.npy"
        np.save(path, np.zeros(shape, np.uint8))
        with pytest.raises(SceneImportError, match=r"odd.npy holds an array of shape"):
            read_raster(path)
    with pytest.raises(SceneImportError, match=r"odd.npy holds an array of shape \(0, 4\)"):
        RastersConfig(
            ortho, geotiff(tmp_path / "dsm.tif", plane(20, 30, 0.25), 0.25), labels=path
        ).build()


def test_a_georeference_that_is_not_finite_is_refused(tmp_path):
    path = geotiff(tmp_path / "nan.tif", np.zeros((4, 4), np.float32), float("nan"))
    with pytest.raises(SceneImportError, match="georeference is not finite"):
        read_raster(path)


def test_a_geokey_directory_shorter_than_it_claims_is_refused(tmp_path):
    path = tmp_path / "geokeys.tif"
    tags = [(34735, "H", 8, (1, 1, 0, 2, 1024, 0, 1, 1), False)]  # 2 keys, 1 written
    tifffile.imwrite(path, np.zeros((4, 4), np.float32), extratags=tags)
    with pytest.raises(SceneImportError, match="damaged GeoKeyDirectory"):
        read_raster(path)


# --- GeoTIFFs as GDAL writes them (rasterio): compressions, CRSs, no-data ----------------


def _odm_like(tmp_path, *, rgb_kw=None, dsm_kw=None, dsm_crs="EPSG:32632", dsm=None):
    """An orthophoto (20 x 30 px at 0.25 m), a DSM plane on its grid and labels (ids 0..5)
    written by rasterio; returns (ortho, dsm, labels) paths."""
    from tests.fixtures import write_tif

    rgb = np.zeros((20, 30, 3), np.uint8)
    rgb[..., 0] = np.arange(30, dtype=np.uint8)[None] * 8
    rgb[..., 1] = 120
    lab = (np.arange(30)[None, :] // 5 + np.zeros((20, 1), int)).astype(np.uint8)
    z = plane(20, 30, 0.25) if dsm is None else dsm
    return (
        write_tif(tmp_path / "ortho.tif", rgb, **(rgb_kw or {})),
        write_tif(tmp_path / "dsm.tif", z, crs=dsm_crs, **(dsm_kw or {})),
        write_tif(tmp_path / "labels.tif", lab, compress="lzw"),
    )


@pytest.mark.parametrize("compress", ["lzw", "deflate"])
def test_compressed_geotiffs_import_with_their_real_values(tmp_path, compress):
    ortho, dsm, labels = _odm_like(
        tmp_path, rgb_kw={"compress": compress}, dsm_kw={"compress": compress}
    )
    scene = RastersConfig(ortho, dsm, labels=labels, shift_ground=False).build()
    assert scene.shape == (20, 30) and scene.gsd == 0.25 and scene.size_m == (7.5, 5.0)
    assert scene.meta["origin_crs_m"] == [1000.0, 2000.0] and scene.meta["crs"] == "EPSG:32632"
    np.testing.assert_allclose(scene.dsm, plane(20, 30, 0.25), atol=1e-5)
    assert scene.class_fractions() == pytest.approx({n: 1 / 6 for n in scene.classes.names})
    assert scene.meta["dsm_filled_px"] == 0 and "dsm_resampled" not in scene.meta


def test_jpeg_compressed_orthophoto_imports(tmp_path):
    ortho, dsm, labels = _odm_like(
        tmp_path, rgb_kw={"compress": "jpeg", "photometric": "ycbcr", "tiled": True}
    )
    scene = RastersConfig(ortho, dsm, labels=labels).build()
    assert scene.size_m == (7.5, 5.0) and scene.gsd == 0.25
    assert abs(int(scene.rgb[..., 1].mean()) - 120) <= 3


def test_orthophoto_in_degrees_is_refused_before_it_imports_as_nothing(tmp_path):
    from rasterio.transform import Affine

    from tests.fixtures import write_tif

    _, dsm, _ = _odm_like(tmp_path)
    ortho = write_tif(
        tmp_path / "wgs84.tif", np.zeros((20, 30, 3), np.uint8), crs="EPSG:4326",
        transform=Affine(5e-6, 0.0, 9.0, 0.0, -5e-6, 45.0),
    )  # fmt: skip
    with pytest.raises(
        SceneImportError, match=r"orthophoto .*wgs84.tif is in EPSG:4326 \(geographic.*"
        r"gdalwarp -t_srs EPSG:32632 -r bilinear",
    ):  # fmt: skip
        RastersConfig(ortho, dsm).build()


def test_dsm_in_another_crs_is_refused_naming_both(tmp_path):
    ortho, dsm, _ = _odm_like(tmp_path, dsm_crs="EPSG:2056")
    with pytest.raises(SceneImportError) as err:
        RastersConfig(ortho, dsm).build()
    text = str(err.value)
    assert f"orthophoto {ortho} is in EPSG:32632 but the DSM {dsm} in EPSG:2056" in text
    assert f"gdalwarp -t_srs EPSG:32632 -r bilinear {dsm}" in text


def test_label_raster_in_another_crs_or_place_is_refused(tmp_path):
    from tests.fixtures import X0, Y0, write_tif

    ortho, dsm, _ = _odm_like(tmp_path)
    lab = np.zeros((20, 30), np.uint8)
    other = write_tif(tmp_path / "l1.tif", lab, crs="EPSG:2056")
    with pytest.raises(SceneImportError, match="but the label raster .*l1.tif in EPSG:2056"):
        RastersConfig(ortho, dsm, labels=other).build()
    from rasterio.transform import Affine

    moved = write_tif(tmp_path / "l2.tif", lab, transform=Affine(0.25, 0, X0 + 1, 0, -0.25, Y0))
    with pytest.raises(SceneImportError, match=r"l2.tif lies at \(1001.0, 2000.0, 1008.5"):
        RastersConfig(ortho, dsm, labels=moved).build()


def test_dsm_nodata_is_filled_counted_and_labelled_ignore(tmp_path):
    z = plane(20, 30, 0.25)
    z[2:4, 2:5] = -9999.0  # GDAL no-data
    z[10, 20] = np.nan
    ortho, dsm, labels = _odm_like(tmp_path, dsm=z, dsm_kw={"nodata": -9999.0})
    with pytest.warns(SceneImportWarning, match=r"7 of the scene's 600 cells \(1.2%\) have no"):
        scene = RastersConfig(ortho, dsm, labels=labels, shift_ground=False).build()
    assert scene.meta["dsm_filled_px"] == 7
    assert np.all(scene.labels[2:4, 2:5] == IGNORE) and scene.labels[10, 20] == IGNORE
    assert np.count_nonzero(scene.labels == IGNORE) == 7
    assert np.isfinite(scene.dsm).all() and scene.dsm.min() > 40  # filled from neighbours


def test_dsm_geotiff_without_georeference(tmp_path):
    from tests.fixtures import write_tif

    ortho, _, _ = _odm_like(tmp_path)
    same = write_tif(tmp_path / "same.tif", plane(20, 30, 0.25), crs=None, transform=False)
    with pytest.warns(SceneImportWarning, match="the DSM has no georeference: the DSM"):
        scene = RastersConfig(ortho, same, shift_ground=False).build()
    assert scene.meta["dsm_placement"] == "assumed aligned"
    np.testing.assert_allclose(scene.dsm, plane(20, 30, 0.25), atol=1e-5)
    small = write_tif(tmp_path / "small.tif", plane(10, 15, 0.5), crs=None, transform=False)
    with pytest.raises(SceneImportError, match=r"small.tif \(15 x 10 px\) cannot be placed"):
        RastersConfig(ortho, small).build()


def test_cli_prints_the_import_warnings(tmp_path):
    from semial.cli import app

    z = plane(20, 30, 0.25)
    z[0, 0] = -9999.0
    ortho, dsm, labels = _odm_like(tmp_path, dsm=z, dsm_kw={"nodata": -9999.0})
    out = tmp_path / "scene"
    args = ["scene", "import", "rasters", "--rgb", str(ortho), "--dsm", str(dsm)]
    result = CliRunner().invoke(app, [*args, "--labels", str(labels), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "warning: DSM" in result.output and "1 of the scene's 600 cells" in result.output
    assert "7.5 x 5.0 m" in result.output


def test_own_classes_from_a_class_file(tmp_path):
    from sim3d.classes import read_class_file
    from tests.fixtures import write_tif

    ortho, dsm, _ = _odm_like(tmp_path)
    (tmp_path / "classes.toml").write_text(
        "ignore = 0\n"
        '[[classes]]\nname = "road"\nid = 10\ncolour = [90, 90, 90]\n'
        '[[classes]]\nname = "roof"\nid = 20\ncolour = [220, 30, 30]\n'
    )
    own = read_class_file(tmp_path / "classes.toml")
    lab = np.full((20, 30), 10, np.uint8)
    lab[:, 20:] = 20
    lab[0, :] = 0
    labels = write_tif(tmp_path / "own-labels.tif", lab)
    scene = RastersConfig(ortho, dsm, labels=labels, classes=own).build()
    assert scene.classes.names == ("road", "roof")
    assert np.count_nonzero(scene.labels == 0) == 19 * 20  # road: row 0 is ignore
    assert np.count_nonzero(scene.labels == 1) == 19 * 10
    assert np.all(scene.labels[0] == IGNORE)
    # Colour-coded labels by the file's colours, its ignore colour black by default.
    colours = np.zeros((20, 30, 3), np.uint8)
    colours[:] = (220, 30, 30)
    colours[5, 5] = (0, 0, 0)
    coded = write_tif(tmp_path / "own-colours.tif", colours)
    scene = RastersConfig(ortho, dsm, labels=coded, classes=own).build()
    assert np.count_nonzero(scene.labels == 1) == 599 and scene.labels[5, 5] == IGNORE
    with pytest.raises(SceneImportError, match=r"holds ids 30 \(600 px\) outside the table"):
        RastersConfig(
            ortho, dsm, labels=write_tif(tmp_path / "l.tif", lab * 0 + 30), classes=own
        ).build()
    out = tmp_path / "scene"
    scene.save(out)
    assert Scene.load(out).classes.names == ("road", "roof")
