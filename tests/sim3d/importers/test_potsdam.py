"""ISPRS Potsdam layout: hand-made tiny tiles written into tmp_path."""

import cv2
import numpy as np
import pytest
import tifffile

from sim3d.classes import IGNORE, POTSDAM
from sim3d.importers import PotsdamConfig, SceneImportError, parse_tiles

H, W = 8, 10


def _write_tile(root, r, c, labels, dsm, ndsm=None, rgb_value=0):
    """Write one tile: labels (H, W) ids (255 -> black boundary), dsm (H, W) metres."""
    lut = np.zeros((256, 3), np.uint8)
    lut[: POTSDAM.num_classes] = POTSDAM.colours
    for sub in ("2_Ortho_RGB", "5_Labels_all", "1_DSM", "1_DSM_normalisation"):
        (root / sub).mkdir(exist_ok=True)
    rgb = np.full((*labels.shape, 3), rgb_value, np.uint8)
    tifffile.imwrite(root / "2_Ortho_RGB" / f"top_potsdam_{r}_{c}_RGB.tif", rgb)
    tifffile.imwrite(root / "5_Labels_all" / f"top_potsdam_{r}_{c}_label.tif", lut[labels])
    if dsm is not None:
        tifffile.imwrite(root / "1_DSM" / f"dsm_potsdam_{r:02d}_{c:02d}.tif", dsm)
    if ndsm is not None:
        path = root / "1_DSM_normalisation" / f"dsm_potsdam_{r:02d}_{c:02d}_normalized_lastools.jpg"
        cv2.imwrite(str(path), ndsm)


def _labels_a():
    lab = np.zeros((H, W), np.uint8)
    lab[2:5, 2:6] = 1  # a building
    lab[6:, :] = 2
    lab[0, 0] = IGNORE  # boundary
    return lab


def _labels_b():
    lab = np.full((H, W), 3, np.uint8)
    lab[1:3, 7:9] = 4  # a car
    lab[7, 9] = 5
    return lab


@pytest.fixture
def two_tiles(tmp_path):
    dsm_a = np.full((H, W), 30.0, np.float32)
    dsm_a[2:5, 2:6] = 45.0
    dsm_b = np.full((H, W), 32.0, np.float32)
    _write_tile(tmp_path, 2, 10, _labels_a(), dsm_a, rgb_value=10)
    _write_tile(tmp_path, 2, 11, _labels_b(), dsm_b, rgb_value=200)
    return tmp_path


def test_parse_tiles():
    assert parse_tiles("2_10, 2_11") == ((2, 10), (2, 11))
    with pytest.raises(SceneImportError, match="ROW_COL"):
        parse_tiles("2-10")
    with pytest.raises(SceneImportError, match="twice"):
        parse_tiles("2_10,2_10")


def test_two_tiles_mosaicked_side_by_side(two_tiles):
    scene = PotsdamConfig(two_tiles, parse_tiles("2_10,2_11")).build()
    assert scene.shape == (H, 2 * W)
    assert scene.gsd == 0.05
    np.testing.assert_array_equal(scene.labels[:, :W], _labels_a())
    np.testing.assert_array_equal(scene.labels[:, W:], _labels_b())
    assert np.all(scene.rgb[:, :W] == 10) and np.all(scene.rgb[:, W:] == 200)
    # Heights are absolute minus the ground shift (the 1st percentile = 30 m).
    shift = scene.meta["height_shift_m"]
    assert shift == pytest.approx(30.0)
    assert scene.dsm[3, 3] + shift == pytest.approx(45.0)
    assert scene.dsm[0, W + 1] + shift == pytest.approx(32.0)
    assert scene.meta["tiles"] == ["2_10", "2_11"] and scene.meta["heights"] == "dsm"
    fr = scene.class_fractions()
    assert fr["car"] == pytest.approx(4 / (2 * H * W - 1))


def test_tiles_in_a_column_stack_southwards(tmp_path):
    _write_tile(tmp_path, 3, 10, _labels_a(), np.zeros((H, W), np.float32))
    _write_tile(tmp_path, 4, 10, _labels_b(), np.zeros((H, W), np.float32))
    scene = PotsdamConfig(tmp_path, ((4, 10), (3, 10))).build()
    assert scene.shape == (2 * H, W)
    np.testing.assert_array_equal(scene.labels[:H], _labels_a())  # row 3 is north of row 4


def test_downscale_takes_labels_by_nearest(two_tiles):
    scene = PotsdamConfig(two_tiles, ((2, 10), (2, 11)), downscale=2).build()
    full = np.concatenate([_labels_a(), _labels_b()], axis=1)
    assert scene.shape == (H // 2, W)
    assert scene.gsd == pytest.approx(0.1)
    np.testing.assert_array_equal(scene.labels, full[1::2, 1::2])
    assert set(np.unique(scene.labels)) <= set(np.unique(full))  # no blended ids


def test_ndsm_scaled_by_factor(tmp_path):
    ndsm = np.full((H, W), 100, np.uint8)  # flat: JPEG keeps it exactly
    _write_tile(tmp_path, 2, 10, _labels_a(), None, ndsm=ndsm)
    scene = PotsdamConfig(tmp_path, ((2, 10),)).build()
    assert scene.meta["heights"] == "ndsm"
    assert scene.meta["height_shift_m"] == 0.0
    np.testing.assert_allclose(scene.dsm, 10.0, atol=0.11)
    scaled = PotsdamConfig(tmp_path, ((2, 10),), ndsm_scale_m=0.05).build()
    np.testing.assert_allclose(scaled.dsm, 5.0, atol=0.06)


def test_unknown_colour_is_refused_with_colour_and_count(tmp_path):
    _write_tile(tmp_path, 2, 10, _labels_a(), np.zeros((H, W), np.float32))
    path = tmp_path / "5_Labels_all" / "top_potsdam_2_10_label.tif"
    colours = tifffile.imread(path)
    colours[1, 1] = colours[1, 2] = (10, 20, 30)
    colours[7, 7] = (250, 250, 250)
    tifffile.imwrite(path, colours)
    with pytest.raises(SceneImportError, match=r"\(10, 20, 30\) in 2 pixels") as err:
        PotsdamConfig(tmp_path, ((2, 10),)).build()
    assert "(250, 250, 250) in 1 pixel" in str(err.value)
    # A tolerance snaps the near-white pixel, but not the far-off colour.
    with pytest.raises(SceneImportError, match=r"\(10, 20, 30\)"):
        PotsdamConfig(tmp_path, ((2, 10),), colour_tolerance=5).build()
    colours[1, 1] = colours[1, 2] = (0, 0, 255)
    tifffile.imwrite(path, colours)
    scene = PotsdamConfig(tmp_path, ((2, 10),), colour_tolerance=5).build()
    assert scene.labels[7, 7] == 0


def test_missing_tile_names_the_file(two_tiles):
    with pytest.raises(SceneImportError, match="top_potsdam_3_10_RGB.tif does not exist"):
        PotsdamConfig(two_tiles, ((2, 10), (3, 10))).build()


def test_bad_settings_are_refused(two_tiles):
    with pytest.raises(SceneImportError, match="downscale"):
        PotsdamConfig(two_tiles, ((2, 10),), downscale=0)
    with pytest.raises(SceneImportError, match="heights"):
        PotsdamConfig(two_tiles, ((2, 10),), heights="lidar")


def test_georeferenced_tiles_placed_by_their_tags(tmp_path):
    # Tile 2_11's tags put it west of 2_10, against the name order: the tags win.
    _write_tile(tmp_path, 2, 10, _labels_a(), np.zeros((H, W), np.float32), rgb_value=10)
    _write_tile(tmp_path, 2, 11, _labels_b(), np.zeros((H, W), np.float32), rgb_value=200)
    for c, x0 in ((10, 1000.0 + W * 0.05), (11, 1000.0)):
        path = tmp_path / "2_Ortho_RGB" / f"top_potsdam_2_{c}_RGB.tif"
        tifffile.imwrite(
            path,
            tifffile.imread(path),
            extratags=[
                (33550, "d", 3, (0.05, 0.05, 0.0), False),
                (33922, "d", 6, (0, 0, 0, x0, 5000.0, 0), False),
            ],
        )
    scene = PotsdamConfig(tmp_path, ((2, 10), (2, 11))).build()
    np.testing.assert_array_equal(scene.labels[:, :W], _labels_b())
    np.testing.assert_array_equal(scene.labels[:, W:], _labels_a())
    assert scene.meta["origin_crs_m"] == [1000.0, pytest.approx(5000.0 - H * 0.05)]
