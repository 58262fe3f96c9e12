"""Coverage planner: a boustrophedon (lawnmower) pattern at a fixed altitude, the baseline.

Lanes run along x or y across the scene (less a margin); neighbouring lanes and
neighbouring waypoints on a lane are spaced so that the nadir images overlap by at least
``overlap`` (the spacing is the footprint times ``1 - overlap``, then shrunk so that the
pattern spans the area evenly, its outer images touching the area's edges), or ``spacing_m``
apart from the start corner on (the reference's pattern). The footprint
is the camera's at ``altitude_m - ctx.ground_z_m``. A waypoint whose surface is too high for
the altitude is lifted to the lowest valid height there (or dropped when even the maximum
altitude is too low); a waypoint that no leg reaches is skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from semial.planning.base import (
    MissionSetup,
    PlannerConfig,
    PlanningContext,
    register_planner,
)
from semial.planning.paths import Leg, NoPathError, PathPlanningError
from sim3d.camera import footprint_size

__all__ = [
    "REFERENCE_SPACINGS_M",
    "CoverageConfig",
    "CoveragePlanner",
    "RotatingCoverageConfig",
    "nearest_corner",
    "coverage_waypoints",
    "fixed_spacing",
    "lane_positions",
    "lawnmower",
]

_MIN_MOVE_M = 1e-6
"""Waypoints closer than this to the current position are passed without a leg."""


def lane_positions(lo: float, hi: float, footprint_m: float, spacing_m: float) -> np.ndarray:
    """Evenly spread centres (n,) metres of images ``footprint_m`` wide covering [lo, hi],
    at most ``spacing_m`` apart; the first and last image touch lo and hi (one image at
    the centre when the interval is no wider than the footprint)."""
    if not (hi > lo and footprint_m > 0 and spacing_m > 0):
        raise PathPlanningError(
            f"need hi > lo and a positive footprint and spacing, got [{lo}, {hi}], "
            f"{footprint_m} m, {spacing_m} m"
        )
    span = hi - lo - footprint_m
    if span <= 0:
        return np.array([0.5 * (lo + hi)])
    n = math.ceil(span / spacing_m - 1e-9) + 1
    return np.linspace(lo + 0.5 * footprint_m, hi - 0.5 * footprint_m, n)


def fixed_spacing(lo: float, hi: float, footprint_m: float, spacing_m: float) -> np.ndarray:
    """Image centres (n,) metres every ``spacing_m`` from the first image touching ``lo``
    (half a footprint in) to the last one that still lies inside [lo, hi] (the reference's
    pattern: the spacing is kept, not stretched to the area)."""
    first, last = lo + 0.5 * footprint_m, hi - 0.5 * footprint_m
    if last <= first:
        return np.array([0.5 * (lo + hi)])
    return first + spacing_m * np.arange(int(np.floor((last - first) / spacing_m + 1e-9)) + 1)


def lawnmower(
    xs: np.ndarray, ys: np.ndarray, orientation: Literal["x", "y"], corner: str
) -> np.ndarray:
    """Boustrophedon order of the grid ``xs`` (nx,) x ``ys`` (ny,) -> (nx * ny, 2) metres.

    orientation "x": lanes run along x, one per y; "y": lanes run along y, one per x.
    corner "sw", "se", "nw" or "ne": where the first lane starts; lanes then alternate.
    """
    if corner not in ("sw", "se", "nw", "ne") or orientation not in ("x", "y"):
        raise PathPlanningError(
            f"corner must be 'sw', 'se', 'nw' or 'ne' and orientation 'x' or 'y', got "
            f"{corner!r} and {orientation!r}"
        )
    xs = np.asarray(xs, np.float64)[:: -1 if corner[1] == "e" else 1]
    ys = np.asarray(ys, np.float64)[:: -1 if corner[0] == "n" else 1]
    along, across = (xs, ys) if orientation == "x" else (ys, xs)
    rows = []
    for k, c in enumerate(across):
        a = along if k % 2 == 0 else along[::-1]
        lane = np.stack([a, np.full_like(a, c)], axis=1)
        rows.append(lane if orientation == "x" else lane[:, ::-1])
    return np.concatenate(rows)


@register_planner
@dataclass(frozen=True)
class CoverageConfig(PlannerConfig):
    """A lawnmower pattern at a fixed altitude."""

    name: ClassVar[str] = "coverage"
    uses_map: ClassVar[bool] = False

    @classmethod
    def with_altitude(cls, altitude_m: float) -> dict:
        """The options that make this planner fly at ``altitude_m`` only (metres above the
        datum): the campaign protocol's hook (:mod:`semial.campaign.protocol`)."""
        return {"altitude_m": altitude_m}

    altitude_m: float = 30.0
    """Flight height above the datum, metres (the reference flies at 30 m)."""
    overlap: float = 0.2
    """Smallest overlap of neighbouring images, as a fraction of the footprint, in [0, 1)."""
    start_corner: Literal["sw", "se", "nw", "ne"] = "sw"
    """Scene corner where the first lane starts."""
    orientation: Literal["x", "y"] = "x"
    """Direction the lanes run in: "x" (east-west lanes) or "y" (north-south lanes)."""
    margin_m: float = 0.0
    """Inset of the covered area from the scene's edges, metres."""
    spacing_m: float | None = None
    """Distance between neighbouring lanes and between waypoints on a lane, metres (the
    reference cycles 30, 50, 70 m by mission); None: the footprint times ``1 - overlap``,
    shrunk to span the area evenly."""

    def __post_init__(self) -> None:
        if self.start_corner not in ("sw", "se", "nw", "ne"):
            raise PathPlanningError(
                f"start_corner must be 'sw', 'se', 'nw' or 'ne', got {self.start_corner!r}"
            )
        if self.orientation not in ("x", "y"):
            raise PathPlanningError(f"orientation must be 'x' or 'y', got {self.orientation!r}")
        if not 0 <= self.overlap < 1:
            raise PathPlanningError(f"overlap must lie in [0, 1), got {self.overlap}")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise PathPlanningError(f"margin_m must be finite and >= 0, got {self.margin_m}")
        if self.spacing_m is not None and not (
            math.isfinite(self.spacing_m) and self.spacing_m > 0
        ):
            raise PathPlanningError(f"spacing_m must be > 0 or None, got {self.spacing_m}")

    def build(self, ctx: PlanningContext) -> CoveragePlanner:
        return CoveragePlanner(self, ctx)

    @classmethod
    def for_mission(cls, setup: MissionSetup) -> dict:
        """The reference's pre-planned lawnmower: restarted from the corner nearest the
        start in every mission, lanes and waypoints ``(30, 50, 70)[m % 3]`` metres apart,
        the lane direction flipping every other mission, at the mission altitude."""
        m = setup.mission
        return {
            "altitude_m": setup.altitude_m,  # always: the lawnmower has one altitude
            "start_corner": nearest_corner(setup.start[:2], setup.size_m),
            "spacing_m": REFERENCE_SPACINGS_M[m % len(REFERENCE_SPACINGS_M)],
            "orientation": ("x", "y")[m % 2],
        }


@register_planner
@dataclass(frozen=True)
class RotatingCoverageConfig(CoverageConfig):
    """The lawnmower that changes its start corner every mission."""

    name: ClassVar[str] = "coverage_rotating"

    @classmethod
    def for_mission(cls, setup: MissionSetup) -> dict:
        """The stronger lawnmower semial used before the reference's: its start corner
        changes every mission and its lane direction every two, with a spacing from the
        image overlap, so that over four missions it sweeps the whole area."""
        m = setup.mission
        return {
            "altitude_m": setup.altitude_m,
            "start_corner": ("sw", "ne", "se", "nw")[m % 4],
            "orientation": ("x", "y")[(m // 2) % 2],
        }


REFERENCE_SPACINGS_M = (30.0, 50.0, 70.0)
"""The reference lawnmower's lane and waypoint spacing, cycled by mission."""


def nearest_corner(xy: np.ndarray, size_m: tuple[float, float]) -> str:
    """The area corner ("sw", "se", "nw", "ne") nearest to the position ``xy`` (2,) metres."""
    north = xy[1] > 0.5 * size_m[1]
    east = xy[0] > 0.5 * size_m[0]
    return ("n" if north else "s") + ("e" if east else "w")


class CoveragePlanner:
    """Flies the waypoints of a :class:`CoverageConfig` pattern in order.

    ``waypoints`` (M, 3) metres is fixed at construction; the first leg goes from the
    start position to the first waypoint and is charged like any other.
    """

    def __init__(self, config: CoverageConfig, ctx: PlanningContext) -> None:
        self.config = config
        self.waypoints = coverage_waypoints(config, ctx)
        self._next = 0
        self._done = False

    def next_leg(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> Leg | None:
        if self._done:
            return None
        position = np.asarray(position, np.float64)
        while self._next < len(self.waypoints):
            goal = self.waypoints[self._next]
            self._next += 1
            if np.linalg.norm(goal - position) < _MIN_MOVE_M:
                continue
            try:
                leg = ctx.legs.plan(position, goal, rng)
            except NoPathError:
                continue
            if leg.time_s > budget_left_s:
                break
            return leg
        self._done = True
        return None


def coverage_waypoints(config: CoverageConfig, ctx: PlanningContext) -> np.ndarray:
    """The pattern's waypoints (M, 3) metres, in flying order (see the module docstring)."""
    lo_z, hi_z = ctx.altitude_limits
    if not lo_z <= config.altitude_m <= hi_z:
        raise PathPlanningError(
            f"coverage altitude {config.altitude_m} m lies outside the flight's altitude limits "
            f"[{lo_z}, {hi_z}] m; change altitude_m or the FlightConfig"
        )
    height = config.altitude_m - ctx.ground_z_m
    if height <= 0:
        raise PathPlanningError(
            f"coverage altitude {config.altitude_m} m is not above the ground "
            f"({ctx.ground_z_m:.1f} m); raise altitude_m"
        )
    w, h = ctx.size_m
    m = config.margin_m
    if 2 * m >= min(w, h):
        raise PathPlanningError(
            f"margin {m} m leaves nothing of the {w:.1f} x {h:.1f} m scene; lower margin_m"
        )
    fw, fh = footprint_size(ctx.intrinsics, height)
    if config.spacing_m is None:
        keep = 1.0 - config.overlap
        xs = lane_positions(m, w - m, fw, fw * keep)
        ys = lane_positions(m, h - m, fh, fh * keep)
    else:
        # Anchored at the start corner, so that the first waypoint is the corner's image.
        xs = fixed_spacing(m, w - m, fw, config.spacing_m)
        ys = fixed_spacing(m, h - m, fh, config.spacing_m)
        if config.start_corner[1] == "e":
            xs = np.sort(w - xs)
        if config.start_corner[0] == "n":
            ys = np.sort(h - ys)
    xy = lawnmower(xs, ys, config.orientation, config.start_corner)
    z = np.maximum(config.altitude_m, ctx.legs.floor_z(xy[:, 0], xy[:, 1]))
    flyable = np.isfinite(z)
    return np.column_stack([xy[flyable], z[flyable]])
