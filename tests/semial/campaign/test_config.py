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
