"""docs/how-to/extend.md, done: a toy strategy and a toy planner are one class and one
registry line each, and a campaign runs with both."""

import dataclasses
from typing import ClassVar

import pytest

from semial.campaign import campaign_preset, protocol, run_campaign, strategies, with_overrides
from semial.config_io import ConfigError
from semial.labelling.strategies import Full, register_strategy
from semial.planning import PLANNERS, CoverageConfig


class FullAndPseudo(Full):
    """Dense human labels on the waypoint images, sparse pseudo labels on the rest."""

    name = "full_and_pseudo"
    description = "dense human labels of waypoint images, pseudo labels on the others"

    def wants_pseudo(self, kind, has_human):
        return kind == "stream"


@dataclasses.dataclass(frozen=True)
class ToyLawnmower(CoverageConfig):
    """Coverage under another name: a planner registered from outside semial.planning."""

    name: ClassVar[str] = "toy_lawnmower"


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(strategies.STRATEGY_TYPES, FullAndPseudo.name, FullAndPseudo)
    monkeypatch.setitem(PLANNERS, ToyLawnmower.name, ToyLawnmower)
    monkeypatch.setitem(protocol.CAMPAIGN_PLANNERS, ToyLawnmower.name, ToyLawnmower.name)


def test_unregistered_names_are_refused_when_the_config_is_built():
    with pytest.raises(ConfigError, match="labelling.strategy: unknown strategy 'full_and_p"):
        with_overrides(campaign_preset("smoke"), {"labelling": {"strategy": "full_and_pseudo"}})
    with pytest.raises(ConfigError, match="unknown planner 'toy_lawnmower'"):
        with_overrides(campaign_preset("smoke"), {"planner": "toy_lawnmower"})


def test_register_strategy_refuses_a_name_taken():
    class Again(Full):
        name = "full"

    with pytest.raises(ValueError, match="a new, non-empty name"):
        register_strategy(Again)


@pytest.mark.slow
def test_a_campaign_runs_a_toy_strategy_with_a_toy_planner(registered, tmp_path):
    config = with_overrides(
        campaign_preset("smoke"),
        {
            "planner": "toy_lawnmower",
            "missions": 1,
            "threads": 1,
            "labelling": {"strategy": "full_and_pseudo"},
        },
    )
    (row,) = run_campaign(config, tmp_path / "run", progress=False).rows
    assert row["planner"] == "toy_lawnmower" and row["strategy"] == "full_and_pseudo"
    # dense human labels on the waypoint images and pseudo labels on the stream images
    assert row["human_images"] > 0 and row["human_pixels"] > 0 and row["pseudo_pixels"] > 0
    assert row["train_images"] > row["human_images"]
    assert row["human_seconds"] == pytest.approx(
        config.labelling.cost.seconds(row["human_images"], 0, 0), abs=0.1
    )
