"""Campaign configs: the test set follows the flown scene, "none" writes None, and an
imported scene scored on a procedural town is named before any work."""

import pytest

from semial.campaign import campaign_preset, with_overrides
from semial.campaign.campaign import scene_roles
from tests.fixtures import make_scene


def test_a_new_scene_is_scored_on_its_own_held_out_strip():
    quick = campaign_preset("quick")
    assert quick.evaluation.scene == "default-test"
    assert with_overrides(quick, {"scene": "smoke"}).evaluation.scene is None
    # unless the overrides name a test scene, or the scene stays the preset's
    named = {"scene": "smoke", "evaluation": {"scene": "default-test"}}
    assert with_overrides(quick, named).evaluation.scene == "default-test"
    assert with_overrides(quick, {"scene": "default"}).evaluation.scene == "default-test"
    assert with_overrides(quick, {"seed": 3}).evaluation.scene == "default-test"


def test_none_writes_none_where_a_field_admits_it():
    quick = campaign_preset("quick")
    assert with_overrides(quick, {"evaluation": {"scene": "none"}}).evaluation.scene is None
    assert with_overrides(quick, {"evaluation": {"scene": "None"}}).evaluation.scene is None
    study = campaign_preset("study")
    assert study.planner_options == {}
    # a None-able field elsewhere keeps working as before when given a value
    assert with_overrides(study, {"evaluation": {"scene": "study-test"}}).evaluation.scene == (
        "study-test"
    )


def test_scene_roles_name_the_test_set_and_warn_of_a_procedural_one(tmp_path):
    folder = make_scene(h=40, w=40, gsd=0.5).save(tmp_path / "mine")
    quick = campaign_preset("quick")
    (own,) = scene_roles(with_overrides(quick, {"scene": str(folder)}))
    assert "test set: a held-out strip of" in own and "25% of its width" in own
    lines = scene_roles(
        with_overrides(quick, {"scene": str(folder), "evaluation": {"scene": "default-test"}})
    )
    assert len(lines) == 2 and lines[1].startswith("warning: the imported scene")
    assert "evaluation.scene=none" in lines[1]
    assert scene_roles(quick) == [
        "flying 'default'; test set: 'default-test'; pre-training on 'source'"
    ]


@pytest.mark.parametrize(
    ("where", "expected"),
    [("middle_and_last", [2, 5]), ("last", [5]), ("every", [0, 1, 2, 3, 4, 5])],
)
def test_evaluation_retrainings_run_at_the_stated_missions(where, expected):
    from semial.campaign.config import EvaluationConfig

    evaluation = EvaluationConfig(retrainings=2, retrain_missions=where)
    assert [m for m in range(6) if evaluation.evaluates(m, 6)] == expected
    assert not any(EvaluationConfig().evaluates(m, 6) for m in range(6))  # none by default


def test_the_test_area_is_a_strip_on_any_side_or_a_rectangle(tmp_path):
    import pytest

    from semial.campaign.config import campaign_areas
    from semial.config_io import ConfigError

    folder = make_scene(h=40, w=60, gsd=0.5).save(tmp_path / "mine")  # 30 x 20 m
    own = with_overrides(campaign_preset("quick"), {"scene": str(folder)})
    assert own.evaluation.test_side == "east" and own.evaluation.test_rect is None
    west = with_overrides(own, {"evaluation": {"test_side": "west", "test_fraction": 0.4}})
    _, area, test = campaign_areas(west)
    assert test.size_m == (12.0, 20.0) and test.meta["offset_m"] == [0.0, 0.0]
    assert area.size_m == (18.0, 20.0) and area.meta["offset_m"] == [12.0, 0.0]
    (line,) = scene_roles(west)
    assert (
        "a held-out strip of" in line and "(40% of its width, its western side, not flown)" in line
    )
    rect = with_overrides(own, {"evaluation": {"test_rect": [20.0, 0.0, 30.0, 10.0]}})
    _, area, test = campaign_areas(rect)
    assert test.size_m == (10.0, 10.0) and test.meta["offset_m"] == [20.0, 0.0]
    assert area.size_m == (20.0, 20.0) and area.meta["offset_m"] == [0.0, 0.0]  # west of it
    assert "(the rectangle x 20..30 m, y 0..10 m of" in scene_roles(rect)[0]
    north = with_overrides(own, {"evaluation": {"test_side": "north"}})
    assert "(25% of its height, its northern side, not flown)" in scene_roles(north)[0]
    # Refused before anything runs, naming the key: a rectangle beside a test scene, a
    # rectangle upside down, a side that does not exist.
    quick = campaign_preset("quick")
    with pytest.raises(ConfigError, match="test_side: a held-out area .* evaluation.scene=none"):
        with_overrides(quick, {"evaluation": {"test_side": "west"}})
    with pytest.raises(ConfigError, match=r"test_rect: \[5.0, 0.0, 1.0, 3.0\] must be"):
        with_overrides(own, {"evaluation": {"test_rect": [5.0, 0.0, 1.0, 3.0]}})
    with pytest.raises(ConfigError, match="evaluation.test_side"):
        with_overrides(own, {"evaluation": {"test_side": "up"}})
    outside = with_overrides(own, {"evaluation": {"test_rect": [20.0, 0.0, 40.0, 10.0]}})
    with pytest.raises(ValueError, match="does not lie inside the scene"):
        campaign_areas(outside)


def test_the_default_test_area_is_the_eastern_quarter_as_before(tmp_path):
    folder = make_scene(h=40, w=60, gsd=0.5).save(tmp_path / "mine")
    config = with_overrides(campaign_preset("quick"), {"scene": str(folder)})
    from semial.campaign.config import campaign_areas

    scene, area, test = campaign_areas(config)
    old_area, old_test = scene.split(0.25)  # what every committed result was scored on
    assert test.content_hash() == old_test.content_hash()
    assert area.content_hash() == old_area.content_hash()
    assert "test_rect" not in config.to_dict()["evaluation"]  # TOML holds no None


def test_a_scene_of_own_classes_needs_a_model_and_test_scene_of_them(tmp_path):
    import pytest

    from semial.campaign.config import check_classes
    from sim3d.classes import ClassTable
    from sim3d.scene import Scene, SceneError

    tiny = make_scene(h=40, w=40, gsd=0.5)
    table = ClassTable(("ground", "roof"), ((90, 90, 90), (200, 0, 0)))
    own = Scene(tiny.rgb, tiny.dsm, tiny.labels, tiny.gsd, table, "own").save(tmp_path / "own")
    config = with_overrides(campaign_preset("smoke"), {"scene": str(own)})
    with pytest.raises(SceneError, match="has the classes ground, roof, but the pre-training"):
        check_classes(config)
    (tmp_path / "classes.toml").write_text(
        '[[classes]]\nname = "ground"\nid = 0\ncolour = [90, 90, 90]\ntown = ["impervious"]\n'
        '[[classes]]\nname = "roof"\nid = 1\ncolour = [200, 0, 0]\ntown = ["building"]\n'
    )
    recipe = tmp_path / "own-source.toml"
    recipe.write_text('classes = "classes.toml"\n[town]\nsize_m = 100\ngsd = 1.0\nseed = 4\n')
    check_classes(with_overrides(config, {"pretrain": {"scene": str(recipe)}}))  # nothing built
    scored = with_overrides(
        config, {"pretrain": {"scene": str(recipe)}, "evaluation": {"scene": "smoke"}}
    )
    with pytest.raises(SceneError, match="the test scene 'smoke' has the classes impervious"):
        check_classes(scored)
