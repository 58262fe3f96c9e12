"""Planners: where the UAV flies next, and collision-free legs between waypoints.

``PLANNERS`` (a :class:`semial.registry.Registry`) maps a planner's name to its config
class; configs are saved as plain data and loaded back through it
(``planner_config(name, **fields)``). A planner is a config (a frozen dataclass subclassing
:class:`~semial.planning.base.PlannerConfig`: ``name``, ``uses_map``, ``build(ctx)``,
``with_altitude``, optionally ``for_mission``) and a planner obeying
:class:`~semial.planning.base.Planner`. semial's own register with ``@register_planner``;
one of your own is named ``"module:Class"`` or declared as a ``semial.planners`` entry point
(docs/how-to/extend.md), and the conformance tests run over every registered one.
"""

from __future__ import annotations

from semial.config_io import ConfigError, from_plain, to_plain
from semial.planning.base import (
    PLANNERS,
    MissionSetup,
    Planner,
    PlannerConfig,
    PlanningContext,
    StartError,
    check_start,
    register_planner,
)
from semial.planning.coverage import CoverageConfig, CoveragePlanner, RotatingCoverageConfig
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
from semial.registry import PluginError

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
    "MissionSetup",
    "NoPathError",
    "OptimisationConfig",
    "OptimisationPlanner",
    "PLANNERS",
    "PathPlannerConfig",
    "PathPlanningError",
    "Planner",
    "PlannerConfig",
    "PlanningContext",
    "RotatingCoverageConfig",
    "SamplingConfig",
    "SamplingPlanner",
    "StartError",
    "UnknownPrior",
    "check_start",
    "planner_config",
    "register_planner",
]


def planner_config(name: str, /, **overrides: object) -> PlannerConfig:
    """The config of planner ``name`` with its defaults, some fields replaced by
    ``overrides`` (plain data, as in a TOML file); values are checked strictly
    (:func:`semial.config_io.from_plain`) and problems named as ``planner_options.KEY``."""
    try:
        cls = PLANNERS.get(name)
    except PluginError as err:
        raise ConfigError(str(err)) from None
    plain = {k: to_plain(v) for k, v in overrides.items()}
    try:
        return from_plain(cls, plain, "planner_options")
    except ConfigError as err:
        raise ConfigError(f"planner {name!r}: {err}") from None
