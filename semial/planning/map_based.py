"""What the informative (map-based) planners share: checking a request, lifting candidate
positions to valid heights, the first goal that OMPL reaches within the budget, and the
:class:`InformativePlanner` base class that ties them to the information criterion."""

from __future__ import annotations

import math

import numpy as np

from semial.planning.base import PlanningContext, check_start
from semial.planning.information import MissionMemory
from semial.planning.paths import Leg, NoPathError, PathPlanningError

__all__ = [
    "MIN_MOVE_M",
    "InformativePlanner",
    "altitude_levels",
    "check_request",
    "first_fitting_leg",
    "lift_at_heights",
    "lift_to_floor",
]

MIN_MOVE_M = 1.0
"""Goals closer than this to the vehicle are not proposed (a leg must move)."""


def check_request(
    ctx: PlanningContext, position: np.ndarray, budget_left_s: float, planner: str
) -> np.ndarray:
    """Validate one ``next_leg`` call: the context has a map, the budget is a finite number
    of seconds >= 0 and the position is valid (StartError otherwise) -> position (3,)."""
    if ctx.map is None:
        raise PathPlanningError(
            f"planner {planner!r} reads a voxel map but ctx.map is None; build the context "
            "with PlanningContext.from_scene(scene, map=VoxelMapConfig().build(...))"
        )
    b = float(budget_left_s)
    if not (math.isfinite(b) and b >= 0):
        raise PathPlanningError(
            f"budget_left_s must be a finite number of seconds >= 0, got {budget_left_s}; "
            "pass Budget.remaining_s"
        )
    return check_start(ctx, position)


def lift_to_floor(ctx: PlanningContext, xyz: np.ndarray) -> np.ndarray:
    """Candidate positions (P, 3) with z raised to the lowest valid height where needed;
    candidates outside the scene, or where even the maximum altitude is too low, are
    dropped -> (M, 3), M <= P, in the input order."""
    p = np.array(xyz, np.float64).reshape(-1, 3)
    lo, hi = ctx.altitude_limits
    p[:, 2] = np.clip(p[:, 2], lo, hi)
    floor = ctx.legs.floor_z(p[:, 0], p[:, 1])
    p[:, 2] = np.maximum(p[:, 2], floor)
    return p[np.isfinite(p[:, 2]) & (p[:, 2] <= hi)]


def altitude_levels(ctx: PlanningContext, altitudes_m) -> np.ndarray:
    """The distinct heights (K,) metres of ``altitudes_m`` clipped to the altitude limits,
    ascending."""
    lo, hi = ctx.altitude_limits
    return np.unique(np.clip(np.asarray(altitudes_m, np.float64), lo, hi))


def lift_at_heights(ctx: PlanningContext, xy: np.ndarray, heights_m: np.ndarray) -> np.ndarray:
    """Candidate positions at every height of ``heights_m`` (K,) metres above each of
    ``xy`` (N, 2) metres, xy by xy, through :func:`lift_to_floor` -> (M, 3), M <= N K."""
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    z = np.asarray(heights_m)
    return lift_to_floor(ctx, np.column_stack([np.repeat(xy, len(z), axis=0), np.tile(z, len(xy))]))


def first_fitting_leg(
    ctx: PlanningContext,
    position: np.ndarray,
    goals: np.ndarray,
    budget_left_s: float,
    rng: np.random.Generator,
    max_attempts: int,
) -> Leg | None:
    """The leg to the first of ``goals`` (M, 3), in preference order, that OMPL reaches
    within the budget; goals whose straight-line time (a lower bound) already exceeds it,
    or closer than MIN_MOVE_M, are skipped without planning. At most ``max_attempts``
    legs are planned. None when nothing fits."""
    goals = np.asarray(goals, np.float64).reshape(-1, 3)
    dist = np.linalg.norm(goals - position, axis=1)
    ok = (dist >= MIN_MOVE_M) & (ctx.flight.leg_time(dist) <= budget_left_s)
    for goal in goals[ok][:max_attempts]:
        try:
            leg = ctx.legs.plan(position, goal, rng)
        except NoPathError:
            continue
        if leg.time_s <= budget_left_s:
            return leg
    return None


class InformativePlanner:
    """What the map-based planners share; one per mission.

    ``next_leg`` checks the request (:func:`check_request`), asks :meth:`goals` for goals in
    preference order and returns the leg to the first that fits (:func:`first_fitting_leg`,
    ``config.max_attempts`` legs at most); when none fits, the mission is over for good.
    Subclasses implement :meth:`goals`; their config has ``name``, ``information`` (the
    criterion, built into ``model``) and ``max_attempts``.
    """

    def __init__(self, config, ctx: PlanningContext) -> None:
        self.config = config
        self.model = config.information.build(ctx)
        self.memory = MissionMemory()
        """The images this mission has taken (see :meth:`record_view`)."""
        self._done = False

    def record_view(self, ctx: PlanningContext, position: np.ndarray) -> None:
        """Remember the image taken at ``position`` (3,) metres in ``memory``."""
        info = self.config.information
        self.memory.record(
            self.model.views(ctx.map, position[None]), info.simulated_count, info.count == "voxel"
        )

    def goals(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """Goals (M, 3) metres for the next leg from ``position`` (3,), best first; M = 0
        when nothing is worth flying to."""
        raise NotImplementedError(f"{type(self).__name__} must implement goals()")

    def next_leg(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> Leg | None:
        position = check_request(ctx, position, budget_left_s, self.config.name)
        if self._done:
            return None
        goals = self.goals(ctx, position, budget_left_s, rng)
        leg = first_fitting_leg(ctx, position, goals, budget_left_s, rng, self.config.max_attempts)
        if leg is None:
            self._done = True
        return leg
