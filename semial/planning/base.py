"""The planner protocol: what a planner is given, what it returns, and the rules it obeys.

A mission loop holds a :class:`PlanningContext` and a :class:`sim3d.flight.Budget`, and
repeatedly asks its planner for the next leg::

    leg = planner.next_leg(ctx, position, budget.remaining_s, rng)
    if leg is None: mission over
    budget.charge(leg.time_s); fly leg; position = leg.end; (render, fuse into ctx.map)

Rules (checked by :func:`semial.planning.conformance.check_planner`):

* a leg starts at ``position``, moves (positive length), fits ``budget_left_s``, and every
  point of it is valid for ``ctx.legs`` (inside the xy extent and altitude limits, clear of
  the surface); plan legs with ``ctx.legs.plan`` to get this for free;
* None ends the mission: once a planner has returned None it returns None forever, and it
  returns None whenever nothing fits the budget (with a zero budget, always);
* the same seed gives the same legs: all randomness comes from the ``rng`` argument.

Planners are built from frozen configs by ``config.build(ctx)``, one planner per mission;
configs declare what the planner needs (``uses_map``) instead of being probed for it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

from semial.planning.paths import Leg, LegPlanner, PathPlannerConfig, PathPlanningError
from semial.registry import Registry
from sim3d.camera import Intrinsics
from sim3d.errors import UserError
from sim3d.flight import FlightConfig, FlightModel
from sim3d.scene import Scene

__all__ = [
    "PLANNERS",
    "MissionSetup",
    "Planner",
    "PlannerConfig",
    "PlanningContext",
    "StartError",
    "check_altitudes",
    "check_at_least",
    "check_positive",
    "check_start",
    "register_planner",
]


class StartError(UserError, PathPlanningError):
    """A mission's start position is not a valid place for the vehicle."""


@dataclass(frozen=True, eq=False)
class PlanningContext:
    """What planners may use. Planners must not read the scene's rasters directly: the
    surface is known to them only through ``legs`` (for collision checks) and ``map``."""

    size_m: tuple[float, float]
    """Scene extent (width along x, height along y), metres: x in [0, w], y in [0, h]."""
    flight: FlightModel
    """Flight-time model; its config holds the altitude limits and clearance."""
    legs: LegPlanner
    """Plans and checks collision-free legs against the true surface."""
    intrinsics: Intrinsics
    """The downward camera's intrinsics (footprints, visibility)."""
    ground_z_m: float
    """Reference ground height (the DSM's median), metres above the datum; footprints of
    patterns flown at a fixed altitude are computed at ``altitude - ground_z_m``."""
    map: Any = None
    """The voxel map of map-based planners (``semial.mapping``), updated by the mission
    loop between legs; None for planners whose config has ``uses_map = False``."""
    unknown_prior: Any = None
    """A :class:`semial.planning.prior.UnknownPrior` that weighs unknown space by the
    model's expected uncertainty there; None: unknown space is worth the same everywhere."""
    class_counts: np.ndarray | None = None
    """(K,) training images' worth per class that a replay buffer lends to every observed
    voxel of the class (:mod:`semial.planning.prior`); None: nothing lent."""

    @classmethod
    def from_scene(
        cls,
        scene: Scene,
        flight: FlightConfig | None = None,
        paths: PathPlannerConfig | None = None,
        intrinsics: Intrinsics | None = None,
        map: Any = None,
    ) -> PlanningContext:
        """A context over ``scene``; None arguments take their configs' defaults
        (intrinsics: ``Intrinsics.from_fov()``)."""
        model = (flight or FlightConfig()).build()
        return cls(
            size_m=scene.size_m,
            flight=model,
            legs=(paths or PathPlannerConfig()).build(scene, model),
            intrinsics=intrinsics or Intrinsics.from_fov(),
            ground_z_m=float(np.median(scene.dsm)),
            map=map,
        )

    @property
    def altitude_limits(self) -> tuple[float, float]:
        """(min, max) flight height above the datum, metres."""
        c = self.flight.config
        return c.min_altitude_m, c.max_altitude_m


class Planner(Protocol):
    """Chooses the next leg of a mission (see the module docstring for the rules)."""

    def next_leg(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> Leg | None:
        """The leg from ``position`` (3,) metres to the next waypoint, whose ``time_s``
        is at most ``budget_left_s`` seconds; None when nothing fits or nothing is left."""
        ...


@dataclass(frozen=True)
class MissionSetup:
    """What a campaign's protocol fixes for one mission, handed to
    :meth:`PlannerConfig.for_mission`."""

    mission: int
    """Index of the mission in its campaign, from 0."""
    start: np.ndarray
    """(3,) start position, metres."""
    size_m: tuple[float, float]
    """Extent of the flown area (x, y), metres."""
    altitude_m: float
    """The mission altitude above the datum, metres."""
    altitude_choice: bool
    """Whether the planner may choose its altitude (False: it holds ``altitude_m``)."""


class PlannerConfig:
    """The base of planner configs: a frozen dataclass that builds a planner for one
    mission. Subclasses set ``name`` and ``uses_map``, implement :meth:`build` and
    :meth:`with_altitude`, and may override :meth:`for_mission`."""

    name: ClassVar[str] = ""
    """The planner's name in :data:`PLANNERS`."""
    uses_map: ClassVar[bool] = False
    """Whether the planner reads ``ctx.map`` (the mission loop must then fuse frames)."""

    def build(self, ctx: PlanningContext) -> Planner:
        raise NotImplementedError

    @classmethod
    def with_altitude(cls, altitude_m: float) -> dict:
        """Config options (plain data) that make the planner fly at ``altitude_m`` metres
        only."""
        raise NotImplementedError

    @classmethod
    def for_mission(cls, setup: MissionSetup) -> dict:
        """The options (plain data) the campaign's protocol sets for mission
        ``setup.mission`` (a run's own ``planner_options`` win over them): by default the
        mission altitude, unless the planner may choose its own. A planner with a
        per-mission schedule (the reference lawnmower) overrides this."""
        return {} if setup.altitude_choice else cls.with_altitude(setup.altitude_m)


PLANNERS: Registry[PlannerConfig] = Registry("planner", "semial.planners", base=PlannerConfig)
"""Planner name -> config class (:mod:`semial.registry`: ``"module:Class"`` names and the
``semial.planners`` entry points work too)."""

register_planner = PLANNERS.register
"""Class decorator: make a planner config selectable as ``planner = cls.name``."""


def check_start(ctx: PlanningContext, position: np.ndarray) -> np.ndarray:
    """The start position as a (3,) float64 array, or StartError saying why it is unusable
    (not finite, outside the scene or altitude limits, inside or too close to the surface)."""
    p = np.asarray(position, np.float64)
    if p.shape != (3,):
        raise StartError(f"a start position must be a (3,) point in metres, got shape {p.shape}")
    reason = ctx.legs.why_invalid(p)
    if reason is not None:
        raise StartError(
            f"the start position is not valid: {reason}; start the mission in free air, e.g. "
            "above the take-off point at a height inside the altitude limits"
        )
    return p


def check_positive(field: str, value: float) -> None:
    """PathPlanningError unless the config field ``field`` is a finite number > 0."""
    if not (math.isfinite(value) and value > 0):
        raise PathPlanningError(f"{field} must be > 0, got {value}")


def check_at_least(field: str, value: int, minimum: int) -> None:
    """PathPlanningError unless the config field ``field`` is at least ``minimum``."""
    if value < minimum:
        raise PathPlanningError(f"{field} must be >= {minimum}, got {value}")


def check_altitudes(altitudes_m: Sequence[float]) -> None:
    """PathPlanningError unless ``altitudes_m`` is a non-empty sequence of finite heights."""
    if not altitudes_m or not all(math.isfinite(a) for a in altitudes_m):
        raise PathPlanningError(f"altitudes_m must be finite heights, got {altitudes_m}")
