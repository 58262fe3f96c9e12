"""The campaign's scenes: flown area, start, the representative test set, validation set."""

import numpy as np
import pytest

from semial.campaign import campaign_preset, with_overrides
from semial.campaign.campaign import retrain_config
from semial.campaign.world import World, class_mix
from semial.metrics import IGNORE_INDEX


@pytest.fixture(scope="module")
def world():
    config = with_overrides(
        campaign_preset("smoke"),
        {"seed": 1, "evaluation": {"scene": "smoke-source", "num_images": 12}},
    )
    return config, World(config)


def test_a_separate_test_scene_leaves_the_whole_scene_to_fly(world):
    config, w = world
    assert w.area is w.scene and w.area.size_m == pytest.approx((120.0, 120.0))
    assert w.test_area.name == "smoke-source"
    assert w.test_rgb.shape == (12, 96, 96, 3) and w.test_labels.shape == (12, 96, 96)
    # Every test view lies wholly inside its area: no pixel sees past the edge.
    assert not np.any(w.test_labels == IGNORE_INDEX)
    # Seed 1 starts at the second corner (top-right), 6 m in on the 120 m scene.
    assert w.start == pytest.approx([114.0, 114.0, 25.0])


def test_test_images_are_the_same_for_every_seed(world):
    config, w = world
    other = World(with_overrides(config, {"seed": 2}))
    assert np.array_equal(other.test_rgb, w.test_rgb)
    # ... while the validation views are the seed's own
    assert not np.array_equal(other.validation[0].rgb, w.validation[0].rgb)
    assert len(w.validation) == config.validation_images
    assert all(not np.any(s.labels == IGNORE_INDEX) for s in w.validation)


def test_mixes_report_both_areas(world):
    _, w = world
    mixes = w.mixes()
    assert set(mixes) >= {"flown_area", "test_area", "test_images", "flown_districts"}
    assert sum(mixes["flown_area"].values()) == pytest.approx(1.0, abs=1e-3)
    assert mixes["test_area"] == class_mix(w.test_area.labels, w.area.classes.names)


def test_class_mix_counts_labelled_pixels_only():
    labels = np.array([[0, 0, 1, 255]], np.uint8)
    assert class_mix(labels, ("a", "b", "c")) == {"a": 0.6667, "b": 0.3333, "c": 0.0}


def test_retraining_runs_to_convergence_within_one_budget_for_every_strategy():
    assert campaign_preset("study").precision == "auto"
    # as a run folder resolves it on a CPU without native bfloat16
    config = with_overrides(campaign_preset("study"), {"precision": "float32"})
    cfg = retrain_config(config, seed=7)
    assert cfg.epochs * cfg.steps_per_epoch == config.retraining.steps == 2000
    assert cfg.schedule == "plateau"  # the budget only caps it
    # a budget between two validations is rounded down to whole validation intervals
    odd = with_overrides(config, {"retraining": {"steps": 2010}})
    assert odd.retraining.budget == 2000 == retrain_config(odd, seed=7).epochs * 20
    assert cfg.steps_per_epoch == config.retraining.validate_every
    assert cfg.patience == config.retraining.patience
    semi = with_overrides(config, {"labelling": {"strategy": "semi"}})
    assert retrain_config(semi, seed=7) == cfg


def flat_scene(size_px=400, gsd=0.5):
    from sim3d.classes import POTSDAM
    from sim3d.scene import Scene

    n = size_px
    return Scene(
        np.zeros((n, n, 3), np.uint8),
        np.zeros((n, n), np.float32),
        np.zeros((n, n), np.uint8),
        gsd,
        POTSDAM,
        "flat",
        {},
    )


def test_tiled_views_tile_the_area_without_overlap():
    from semial.campaign.world import tiled_views

    scene = flat_scene()  # 200 x 200 m
    poses = tiled_views(scene, 30.0, 60.0)
    xy = poses[:, :2, 3]
    assert len(poses) == 9  # 3 x 3 footprints of 60 m; 20 m of margin split 10 / 10
    assert sorted(set(np.round(xy[:, 0], 6))) == pytest.approx([40.0, 100.0, 160.0])
    assert sorted(set(np.round(xy[:, 1], 6))) == pytest.approx([40.0, 100.0, 160.0])
    assert np.allclose(poses[:, 2, 3], 30.0)
    with pytest.raises(Exception, match="holds no whole footprint"):
        tiled_views(scene, 30.0, 250.0)


def test_stratified_views_put_one_view_in_each_grid_cell():
    from semial.campaign.world import stratified_views

    scene = flat_scene()
    poses = stratified_views(scene, 9, 30.0, 10.0, np.random.default_rng(0))
    xy = poses[:, :2, 3]
    cells = {(int((x - 10) // 60), int((y - 10) // 60)) for x, y in xy}  # 180 m / 3 cells
    assert cells == {(i, j) for i in range(3) for j in range(3)}
    seven = stratified_views(scene, 7, 30.0, 10.0, np.random.default_rng(0))
    again = stratified_views(scene, 7, 30.0, 10.0, np.random.default_rng(0))
    assert len(seven) == 7 and np.array_equal(seven, again)
    assert len({(int((x - 10) // 60), int((y - 10) // 60)) for x, y in seven[:, :2, 3]}) == 7


@pytest.mark.parametrize("unlabelled, match", [("east", "test area"), ("all", "flown area")])
def test_a_scene_without_labels_where_they_are_needed_is_refused_before_flying(
    tmp_path, unlabelled, match
):
    from sim3d.recipes import resolve_scene
    from sim3d.scene import Scene, SceneError

    smoke = resolve_scene("smoke")
    labels = smoke.labels.copy()
    cut = labels.shape[1] if unlabelled == "all" else int(labels.shape[1] * 0.7)
    labels[:, :cut] = labels[:, :cut] if unlabelled == "east" else IGNORE_INDEX
    if unlabelled == "east":
        labels[:, cut:] = IGNORE_INDEX  # the eastern 30 % that the test strip takes
    scene = Scene(smoke.rgb, smoke.dsm, labels, smoke.gsd, smoke.classes, "unlabelled")
    folder = scene.save(tmp_path / "scene")
    config = with_overrides(
        campaign_preset("smoke"), {"scene": str(folder), "evaluation": {"scene": None}}
    )
    with pytest.raises(SceneError, match=match):
        World(config)


def _smoke_with_labels(tmp_path, keep):
    """The smoke scene (120 x 120 m at 0.4 m) saved with its labels kept only where
    ``keep`` (300, 300) bool is True -> the campaign config flying it, scored on a held-out
    area of its own."""
    from sim3d.recipes import resolve_scene
    from sim3d.scene import Scene

    smoke = resolve_scene("smoke")
    labels = np.where(keep, smoke.labels, IGNORE_INDEX).astype(np.uint8)
    scene = Scene(smoke.rgb, smoke.dsm, labels, smoke.gsd, smoke.classes, "partly")
    folder = scene.save(tmp_path / "scene")
    return with_overrides(campaign_preset("smoke"), {"scene": str(folder)})


def test_an_unlabelled_east_is_refused_naming_the_area_and_the_fix(tmp_path):
    from sim3d.scene import SceneError

    keep = np.zeros((300, 300), bool)
    keep[:, :200] = True  # the eastern third unlabelled: the default test strip sees nothing
    config = _smoke_with_labels(tmp_path, keep)
    with pytest.raises(SceneError) as err:
        World(config)
    text = str(err.value)
    assert text.startswith("the test area (the eastern 25% of ") and "no labelled pixel" in text
    assert "evaluation.test_side" in text and "evaluation.test_rect" in text
    # The fix it names works: the western strip is labelled, and so is the rest.
    west = World(with_overrides(config, {"evaluation": {"test_side": "west"}}))
    assert west.test_area.meta["offset_m"] == [0.0, 0.0]
    assert west.area.meta["offset_m"] == pytest.approx([30.0, 0.0])
    assert (west.test_labels != IGNORE_INDEX).mean() > 0.5  # views reach past the strip


def test_test_images_that_see_no_label_are_refused(tmp_path):
    from sim3d.scene import SceneError

    keep = np.zeros((300, 300), bool)
    keep[:, 0] = True  # a test scene labelled on its western edge alone, outside every view
    test_scene = _smoke_with_labels(tmp_path, keep).scene
    config = with_overrides(
        campaign_preset("smoke"), {"evaluation": {"scene": test_scene, "altitude_m": 10.0}}
    )
    with pytest.raises(SceneError, match=r"the 6 test images of the test area \('.*scene'\) see"):
        World(config)


def test_validation_views_that_see_no_label_are_refused(tmp_path):
    from sim3d.scene import SceneError

    keep = np.zeros((300, 300), bool)
    keep[:, 225:] = True  # the test strip
    keep[:2, :] = True  # and the northern edge of the flown area, which no view sees
    config = _smoke_with_labels(tmp_path, keep)
    with pytest.raises(SceneError, match="the 4 validation views of the flown area of"):
        World(config)
    # held-out validation reads the campaign's own labels, not these views
    World(with_overrides(config, {"validation": "held_out"}))
