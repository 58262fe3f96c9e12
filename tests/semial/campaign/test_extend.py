"""docs/how-to/extend.md, done in-process: a toy strategy and a toy planner of a module
outside semial are named as "module:Class" and a campaign runs with both (the installed
plug-in package, found by entry points in fresh processes: tests/test_plugins.py)."""

import dataclasses
from typing import ClassVar

import numpy as np
import pytest

from semial.campaign import campaign_preset, run_campaign, with_overrides
from semial.campaign.protocol import mission_planner
from semial.config_io import ConfigError
from semial.labelling.strategies import STRATEGIES, Full, register_strategy
from semial.planning import PLANNERS, CoverageConfig, MissionSetup


class FullAndPseudo(Full):
    """Dense human labels on the waypoint images, sparse pseudo labels on the rest."""

    name = "full_and_pseudo"
    description = "dense human labels of waypoint images, pseudo labels on the others"

    def wants_pseudo(self, kind, has_human):
        return kind == "stream"


@dataclasses.dataclass(frozen=True)
class ToyLawnmower(CoverageConfig):
    """Coverage under another name: a planner from outside semial.planning."""

    name: ClassVar[str] = "toy_lawnmower"


STRATEGY = f"{__name__}:FullAndPseudo"
PLANNER = f"{__name__}:ToyLawnmower"


def test_unknown_names_are_refused_when_the_config_is_built():
    with pytest.raises(ConfigError, match="labelling.strategy: unknown strategy 'full_and_p"):
        with_overrides(campaign_preset("smoke"), {"labelling": {"strategy": "full_and_pseudo"}})
    with pytest.raises(ConfigError, match="planner: unknown planner 'toy_lawnmower'"):
        with_overrides(campaign_preset("smoke"), {"planner": "toy_lawnmower"})
    with pytest.raises(ConfigError, match="planner: planner 'tests.nowhere:X': cannot import"):
        with_overrides(campaign_preset("smoke"), {"planner": "tests.nowhere:X"})


def test_module_class_names_are_found_without_registering():
    config = with_overrides(
        campaign_preset("smoke"), {"planner": PLANNER, "labelling": {"strategy": STRATEGY}}
    )
    assert PLANNERS.get(config.planner) is ToyLawnmower
    assert STRATEGIES.get(config.labelling.strategy) is FullAndPseudo
    # the reference schedule is coverage's own hook, so the toy subclass flies it too
    setup = MissionSetup(1, np.array([10.0, 90.0, 30.0]), (100.0, 100.0), 30.0, False)
    toy = mission_planner(PLANNER, {}, setup)
    assert type(toy) is ToyLawnmower
    assert (toy.spacing_m, toy.orientation, toy.start_corner) == (50.0, "y", "nw")


def test_register_strategy_refuses_a_name_taken():
    class Again(Full):
        name = "full"

    with pytest.raises(ValueError, match="a strategy named 'full' is registered already"):
        register_strategy(Again)


@pytest.mark.slow
def test_a_campaign_runs_a_toy_strategy_with_a_toy_planner(tmp_path):
    config = with_overrides(
        campaign_preset("smoke"),
        {"planner": PLANNER, "missions": 1, "threads": 1, "labelling": {"strategy": STRATEGY}},
    )
    (row,) = run_campaign(config, tmp_path / "run", progress=False).rows
    assert row["planner"] == PLANNER and row["strategy"] == STRATEGY
    # dense human labels on the waypoint images and pseudo labels on the stream images
    assert row["human_images"] > 0 and row["human_pixels"] > 0 and row["pseudo_pixels"] > 0
    assert row["train_images"] > row["human_images"]
    assert row["human_seconds"] == pytest.approx(
        config.labelling.cost.seconds(row["human_images"], 0, 0), abs=0.1
    )
