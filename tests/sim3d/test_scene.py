import numpy as np
import pytest

from sim3d.classes import POTSDAM
from sim3d.files import OutputError
from sim3d.scene import Scene, SceneError
from tests.fixtures import make_scene


def test_geometry_and_pixel_convention():
    s = make_scene()
    assert s.size_m == (15.0, 10.0)
    # Row 0 is the northern edge: pixel (0, 0) is centred at (0.25, 9.75).
    x, y = s.to_xy(0, 0)
    assert (x, y) == (0.25, 9.75)
    col, row = s.to_pixel(x, y)
    assert (col, row) == (0.0, 0.0)
    # The building occupies rows 5..9, cols 5..9 -> x 2.5..5, y 5..7.5.
    assert s.height_at(3.0, 6.0) == 12.0
    assert s.height_at(10.0, 2.0) == 0.0
    assert s.height_range == (0.0, 12.0)


def test_class_fractions_exclude_ignore():
    s = make_scene()
    fr = s.class_fractions()
    labelled = 20 * 30 - 1
    assert fr["building"] == pytest.approx(25 / labelled)
    assert fr["impervious"] == pytest.approx((labelled - 25) / labelled)
    assert sum(fr.values()) == pytest.approx(1.0)
    assert s.ignore_fraction() == pytest.approx(1 / 600)


def test_nan_dsm_is_refused_with_count():
    s = make_scene()
    dsm = s.dsm.copy()
    dsm[1, 1:4] = np.nan
    with pytest.raises(SceneError, match="3 non-finite"):
        Scene(s.rgb, dsm, s.labels, s.gsd)


def test_mismatched_shapes_are_refused():
    s = make_scene()
    with pytest.raises(SceneError, match="differ in shape"):
        Scene(s.rgb, s.dsm[:-1], s.labels, s.gsd)


def test_unknown_label_ids_and_bad_gsd_are_refused():
    s = make_scene()
    labels = s.labels.copy()
    labels[3, 3] = 9
    with pytest.raises(SceneError, match=r"ids \[9\]"):
        Scene(s.rgb, s.dsm, labels, s.gsd)
    with pytest.raises(SceneError, match="gsd"):
        Scene(s.rgb, s.dsm, s.labels, 0.0)


def test_save_load_roundtrip(tmp_path):
    s = make_scene()
    s.save(tmp_path / "scene")
    t = Scene.load(tmp_path / "scene")
    np.testing.assert_array_equal(t.rgb, s.rgb)
    np.testing.assert_array_equal(t.dsm, s.dsm)
    np.testing.assert_array_equal(t.labels, s.labels)
    assert t.gsd == s.gsd and t.name == "tiny" and t.classes == POTSDAM


def test_load_missing_folder_says_what_to_do(tmp_path):
    with pytest.raises(SceneError, match="semial scene build"):
        Scene.load(tmp_path / "nope")
    (tmp_path / "half").mkdir()
    (tmp_path / "half" / "scene.toml").write_text("gsd = 0.5\n")
    with pytest.raises(SceneError, match="lacks"):
        Scene.load(tmp_path / "half")


def test_split_is_disjoint_and_covers():
    s = make_scene()
    train, test = s.split(0.2)
    assert train.shape[1] + test.shape[1] == s.shape[1]
    assert train.meta["offset_m"] == [0.0, 0.0]
    assert test.meta["offset_m"] == [12.0, 0.0]
    np.testing.assert_array_equal(test.rgb, s.rgb[:, 24:])
    with pytest.raises(SceneError):
        s.crop(100, 100, 120, 120)


def test_save_never_replaces_a_folder_that_is_not_a_scene(tmp_path, monkeypatch):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "draft.tex").write_text("years of work")
    for force in (False, True):
        with pytest.raises(OutputError, match="not a scene folder .*nothing was changed"):
            make_scene().save(thesis, force=force)
    assert [p.name for p in thesis.iterdir()] == ["draft.tex"]
    monkeypatch.chdir(thesis)
    with pytest.raises(OutputError, match="not a scene folder"):
        make_scene().save(".")
    assert [p.name for p in thesis.iterdir()] == ["draft.tex"]


def test_save_replaces_a_scene_only_with_force_and_atomically(tmp_path):
    out = tmp_path / "scene"
    make_scene().save(out)
    with pytest.raises(OutputError, match="already holds a scene folder; pass --force"):
        make_scene(h=10, w=10).save(out)
    assert Scene.load(out).shape == (20, 30)
    make_scene(h=10, w=10).save(out, force=True)
    assert Scene.load(out).shape == (10, 10)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene"]  # no temporary left
    empty = tmp_path / "empty"
    empty.mkdir()
    make_scene().save(empty)
    assert Scene.load(empty).shape == (20, 30)


def test_saved_scenes_have_normal_permissions(tmp_path):
    import os

    mask = os.umask(0o022)
    try:
        out = make_scene().save(tmp_path / "scene")
    finally:
        os.umask(mask)
    assert out.stat().st_mode & 0o777 == 0o755
    assert {(p.stat().st_mode & 0o777) for p in out.iterdir()} == {0o644}


def test_damaged_scene_files_name_the_file(tmp_path):
    out = make_scene().save(tmp_path / "scene")
    (out / "dsm.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(SceneError, match=r"dsm.npy is damaged"):
        Scene.load(out)
    make_scene().save(out, force=True)
    header = bytearray((out / "dsm.npy").read_bytes())
    header[50] = ord("(")  # numpy's header parser then raises tokenize.TokenError
    (out / "dsm.npy").write_bytes(bytes(header))
    with pytest.raises(SceneError, match=r"dsm.npy is damaged"):
        Scene.load(out)
    make_scene().save(out, force=True)
    (out / "scene.toml").write_text("gsd = [")
    with pytest.raises(SceneError, match=r"scene.toml is damaged"):
        Scene.load(out)
    make_scene().save(out, force=True)
    import numpy as np

    np.save(out / "dsm.npy", np.zeros((3, 3), np.float32))
    with pytest.raises(SceneError, match=r"scene folder .* is damaged: rasters differ in shape"):
        Scene.load(out)


def test_content_hash_follows_the_rasters_not_the_name():
    a, b = make_scene(), make_scene()
    assert a.content_hash() == b.content_hash()
    assert Scene(a.rgb, a.dsm, a.labels, a.gsd, name="other").content_hash() == a.content_hash()
    dsm = a.dsm.copy()
    dsm[0, 0] += 0.01
    assert Scene(a.rgb, dsm, a.labels, a.gsd).content_hash() != a.content_hash()
    assert Scene(a.rgb, a.dsm, a.labels, 0.25).content_hash() != a.content_hash()


@pytest.mark.parametrize(
    "side, train_cols, train_rows, test_offset",
    [
        ("east", slice(0, 24), slice(0, 20), [12.0, 0.0]),
        ("west", slice(6, 30), slice(0, 20), [0.0, 0.0]),
        ("north", slice(0, 30), slice(4, 20), [0.0, 8.0]),  # row 0 is the northern edge
        ("south", slice(0, 30), slice(0, 16), [0.0, 0.0]),
    ],
)
def test_split_on_every_side(side, train_cols, train_rows, test_offset):
    s = make_scene()  # 30 x 20 px at 0.5 m: 15 x 10 m
    train, test = s.split(0.2, side)
    np.testing.assert_array_equal(train.rgb, s.rgb[train_rows, train_cols])
    assert test.meta["offset_m"] == test_offset
    assert train.shape[0] * train.shape[1] + test.shape[0] * test.shape[1] == 600
    with pytest.raises(SceneError, match="side must be east, west, north or south"):
        s.split(0.2, "up")


def test_hold_out_a_rectangle_flies_the_largest_strip_beside_it():
    s = make_scene()  # 15 x 10 m
    train, test = s.hold_out(2.0, 3.0, 6.0, 7.0)
    assert test.size_m == (4.0, 4.0) and test.meta["offset_m"] == [2.0, 3.0]
    np.testing.assert_array_equal(test.labels, s.labels[6:14, 4:12])
    # east of it: 9 x 10 m, larger than west (2 x 10), south (15 x 3) or north (15 x 3)
    assert train.size_m == (9.0, 10.0) and train.meta["offset_m"] == [6.0, 0.0]
    train, _ = s.hold_out(0.0, 0.0, 15.0, 4.0)  # the southern 4 m: the north flies
    assert train.size_m == (15.0, 6.0) and train.meta["offset_m"] == [0.0, 4.0]
    with pytest.raises(SceneError, match=r"does not lie inside the scene 'tiny' of 15 x 10 m"):
        s.hold_out(10.0, 0.0, 16.0, 5.0)
    with pytest.raises(SceneError, match="leaves no strip"):
        s.hold_out(0.0, 0.0, 14.8, 9.8)
