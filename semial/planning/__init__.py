"""Planners: where the UAV flies next, and collision-free legs between waypoints.

``PLANNERS`` maps a planner's name to its config class; configs are saved as plain data
and loaded back through it (``planner_config(name, **fields)``). To add a planner, write
``semial/planning/<name>.py`` with a ``<Name>Config`` (frozen dataclass with ``name``,
``uses_map`` and ``build(ctx)``) and a planner obeying :class:`~semial.planning.base.Planner`,
then add it to the table below: the conformance tests pick it up from there.
"""

from __future__ import annotations

from semial.config_io import ConfigError, from_plain, to_plain
from semial.planning.base import (
    Planner,
    PlannerConfig,
    PlanningContext,
    StartError,
    check_start,
)
from semial.planning.coverage import CoverageConfig, CoveragePlanner
from semial.planning.frontier import FrontierConfig, FrontierPlanner
from semial.planning.information import InformationConfig, InformationModel
from semial.planning.local import LocalConfig, LocalPlanner
from semial.planning.optimisation import OptimisationConfig, OptimisationPlanner
from semial.planning.paths import (
    Leg,
    LegPlanner,
    NoPathError,
    PathPlannerConfig,
    PathPlanningError,
)
from semial.planning.prior import UnknownPrior
from semial.planning.sampling import SamplingConfig, SamplingPlanner

__all__ = [
    "CoverageConfig",
    "CoveragePlanner",
    "FrontierConfig",
    "FrontierPlanner",
    "InformationConfig",
    "InformationModel",
    "Leg",
    "LegPlanner",
    "LocalConfig",
    "LocalPlanner",
    "NoPathError",
    "OptimisationConfig",
    "OptimisationPlanner",
    "PLANNERS",
    "PathPlannerConfig",
    "PathPlanningError",
    "Planner",
    "PlannerConfig",
    "PlanningContext",
    "SamplingConfig",
    "SamplingPlanner",
    "StartError",
    "UnknownPrior",
    "check_start",
    "planner_config",
]

PLANNERS: dict[str, type] = {
    "coverage": CoverageConfig,
    "local": LocalConfig,
    "frontier": FrontierConfig,
    "optimisation": OptimisationConfig,
    "sampling": SamplingConfig,
}
"""Planner name -> config class."""


def planner_config(name: str, /, **overrides: object) -> PlannerConfig:
    """The config of planner ``name`` with its defaults, some fields replaced by
    ``overrides`` (plain data, as in a TOML file); values are checked strictly
    (:func:`semial.config_io.from_plain`) and problems named as ``planner_options.KEY``."""
    try:
        cls = PLANNERS[name]
    except KeyError:
        raise ConfigError(
            f"unknown planner {name!r}; known planners are {', '.join(sorted(PLANNERS))}"
        ) from None
    plain = {k: to_plain(v) for k, v in overrides.items()}
    try:
        return from_plain(cls, plain, "planner_options")
    except ConfigError as err:
        raise ConfigError(f"planner {name!r}: {err}") from None
