"""Collision-free legs between waypoints: straight where possible, OMPL RRT-Connect otherwise.

The simulator knows the true surface, so legs are checked against the scene's DSM, seen as
a field of vertical columns (one per pixel, square, from below the datum up to the pixel's
height). A point is *valid* when it lies inside the scene's xy extent, inside the altitude
limits, and at least ``floor_z(x, y)`` high, where the floor is the DSM max-filtered over a
disc (a clearance-inflated height field) plus the clearance. The disc's radius and the
vertical clearance carry two small margins, so that

* the nearest-pixel look-up of the floor (a point may lie up to ``gsd / sqrt(2)`` from its
  pixel's centre, a column up to that far from the centre it is filtered at), and
* the dense check of a segment at a step ``s`` (points between samples lie within ``s / 2``
  of one)

cannot hide a violation: every point of a segment that passes :meth:`LegPlanner.segments_valid`
is at least ``clearance_m`` away (in 3D) from every column of the DSM.

Flight times come from the :class:`sim3d.flight.FlightModel`, stopping at every vertex.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from ompl import base as ob
from ompl import geometric as og
from ompl import util as ou
from scipy.ndimage import maximum_filter, maximum_filter1d

from sim3d.flight import FlightModel
from sim3d.scene import Scene

__all__ = [
    "Leg",
    "LegPlanner",
    "NoPathError",
    "PathPlannerConfig",
    "PathPlanningError",
    "inflate_height_field",
]


class PathPlanningError(ValueError):
    """A leg cannot be planned from the given inputs; the message says what to change."""


class NoPathError(PathPlanningError):
    """No valid leg to the goal was found (goal invalid, enclosed, or out of planning effort).

    Planners catch this one to choose another waypoint; other PathPlanningErrors are bugs.
    """


@dataclass(frozen=True, eq=False)
class Leg:
    """A planned leg: a polyline the vehicle flies, stopping at every vertex.

    points (N, 3) float64 metres in the scene frame, N >= 2, ``points[0]`` the start and
    ``points[-1]`` the goal; length_m the polyline's length; time_s its flight time.
    """

    points: np.ndarray
    length_m: float
    time_s: float

    @property
    def start(self) -> np.ndarray:
        return self.points[0]

    @property
    def end(self) -> np.ndarray:
        return self.points[-1]


def inflate_height_field(height: np.ndarray, radius_px: float) -> np.ndarray:
    """Maximum of ``height`` (H, W) over a disc of ``radius_px`` pixels around every pixel.

    The disc is the set of integer offsets (i, j) with i^2 + j^2 <= radius_px^2, written as
    a union of centred rectangles, each max-filtered separably (O(H W) per rectangle,
    independent of its size). Edges extend the border pixels. Returns (H, W), same dtype.
    """
    if not (math.isfinite(radius_px) and radius_px >= 0):
        raise PathPlanningError(f"inflation radius must be finite and >= 0 px, got {radius_px}")
    r = int(math.floor(radius_px))
    half_widths = [int(math.floor(math.sqrt(radius_px**2 - dy * dy))) for dy in range(r + 1)]
    out = np.array(height, copy=True)
    for dy, w in enumerate(half_widths):
        # The rectangle of row offset dy is inside the next one when the width does not shrink.
        if dy < r and half_widths[dy + 1] == w:
            continue
        rect = maximum_filter1d(height, size=2 * dy + 1, axis=0, mode="nearest")
        rect = maximum_filter1d(rect, size=2 * w + 1, axis=1, mode="nearest")
        np.maximum(out, rect, out=out)
    return out


@dataclass(frozen=True)
class PathPlannerConfig:
    """How legs are planned and checked. Clearance and altitude limits come from the
    :class:`sim3d.flight.FlightConfig` passed to :meth:`build`."""

    PLANNERS: ClassVar[tuple[str, ...]] = ("rrtconnect", "rrt")

    planner: str = "rrtconnect"
    """OMPL geometric planner used when the straight segment is blocked: one of PLANNERS."""
    max_motion_checks: int = 4000
    """Work limit of one OMPL attempt, in motion (segment) checks. Planning stops on this
    count, not on a clock, so that results are identical under one seed on any machine."""
    time_limit_s: float = 0.5
    """Wall-clock safety cap of one OMPL attempt, seconds. Only reached on a badly loaded
    machine; when it stops an attempt, results may depend on the CPU's speed."""
    attempts: int = 3
    """OMPL attempts (each with a fresh seed from the caller's generator) before giving up."""
    simplify: bool = True
    """Shorten OMPL's path: OMPL vertex reduction, then a greedy straight shortcut (fewer
    vertices also means fewer stops, so less flight time)."""
    check_step_m: float | None = None
    """Step of the dense segment check, metres; None: half of min(gsd, clearance)."""

    def __post_init__(self) -> None:
        if self.planner not in self.PLANNERS:
            raise PathPlanningError(
                f"unknown OMPL planner {self.planner!r}; choose one of {list(self.PLANNERS)}"
            )
        if self.max_motion_checks < 1 or self.attempts < 1:
            raise PathPlanningError(
                f"max_motion_checks and attempts must be >= 1, got {self.max_motion_checks} "
                f"and {self.attempts}"
            )
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise PathPlanningError(f"time_limit_s must be positive, got {self.time_limit_s}")
        if self.check_step_m is not None and not (
            math.isfinite(self.check_step_m) and self.check_step_m > 0
        ):
            raise PathPlanningError(f"check_step_m must be positive, got {self.check_step_m}")

    def build(self, scene: Scene, flight: FlightModel) -> LegPlanner:
        return LegPlanner(scene, flight, self)


@contextlib.contextmanager
def _ompl_log_level(level: ou.LogLevel) -> Iterator[None]:
    previous = ou.getLogLevel()
    ou.setLogLevel(level)
    try:
        yield
    finally:
        ou.setLogLevel(previous)


class _MotionValidator(ob.MotionValidator):
    """OMPL motion checks by :meth:`LegPlanner.segments_valid`, the final validation's check."""

    def __init__(self, si: ob.SpaceInformation, legs: LegPlanner) -> None:
        super().__init__(si)
        self.legs = legs
        self.count = 0

    def checkMotion(self, s1: ob.State, s2: ob.State) -> bool:
        self.count += 1
        a = (s1[0], s1[1], s1[2])
        b = (s2[0], s2[1], s2[2])
        return self.legs.segment_valid(np.array(a), np.array(b))


class LegPlanner:
    """Plans legs over one scene for one flight model (see the module docstring).

    Built by :meth:`PathPlannerConfig.build`. Holds the floor raster (H, W) float64: the
    lowest valid z of every pixel, metres (+inf where even the maximum altitude is too low).
    """

    def __init__(self, scene: Scene, flight: FlightModel, config: PathPlannerConfig) -> None:
        fc = flight.config
        self.scene = scene
        self.flight = flight
        self.config = config
        self.clearance_m = fc.clearance_m
        self.check_step_m = (
            config.check_step_m
            if config.check_step_m is not None
            else 0.5 * min(scene.gsd, fc.clearance_m)
        )
        margin = 0.5 * self.check_step_m
        radius_m = fc.clearance_m + margin + math.sqrt(2.0) * scene.gsd
        inflated = inflate_height_field(scene.dsm.astype(np.float64), radius_m / scene.gsd)
        floor = np.maximum(inflated + fc.clearance_m + margin, fc.min_altitude_m)
        floor[floor > fc.max_altitude_m] = np.inf
        if not np.isfinite(floor).any():
            raise PathPlanningError(
                f"no point of scene {scene.name!r} is flyable: the surface (up to "
                f"{scene.height_range[1]:.1f} m) plus the clearance {fc.clearance_m} m is above "
                f"the maximum altitude {fc.max_altitude_m} m everywhere; raise max_altitude_m "
                "or check the scene's height datum"
            )
        self.floor = floor
        self._inv_gsd = 1.0 / scene.gsd
        # Coarse floor: the pixel floor's maximum over blocks of ``_block`` pixels and their
        # 8 neighbours. A segment whose samples, at most one block width apart, all lie on or
        # above it is valid at every point: a point between two samples lies within one block
        # width of each, so its pixel lies in both samples' 3 x 3 block neighbourhoods, and
        # the segment's height there is at least the lower sample's.
        self._block = max(1, int(0.5 * fc.clearance_m / scene.gsd))
        self._block_m = self._block * scene.gsd
        hb, wb = -(-floor.shape[0] // self._block), -(-floor.shape[1] // self._block)
        padded = np.pad(
            floor,
            ((0, hb * self._block - floor.shape[0]), (0, wb * self._block - floor.shape[1])),
            mode="edge",
        )
        blocks = padded.reshape(hb, self._block, wb, self._block).max(axis=(1, 3))
        self._coarse = maximum_filter(blocks, size=3, mode="nearest")
        sx, sy = scene.size_m
        self.bounds = np.array([[0.0, sx], [0.0, sy], [fc.min_altitude_m, fc.max_altitude_m]])
        """(3, 2) [low, high] of x, y, z in metres."""

    # --- validity ---------------------------------------------------------------------------
    def floor_z(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Lowest valid z (metres) at each xy, +inf outside the scene or where unflyable."""
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        r, c = self._pixel(x, y)
        return np.where(self.scene.contains(x, y), self.floor[r, c], np.inf)

    def _pixel(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) int64 of the pixel containing each xy, clamped to the raster."""
        h, w = self.floor.shape
        c = np.minimum(np.maximum(np.floor(x * self._inv_gsd).astype(np.int64), 0), w - 1)
        r = np.minimum(np.maximum(h - 1 - np.floor(y * self._inv_gsd).astype(np.int64), 0), h - 1)
        return r, c

    def valid(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: points (N, 3) inside the xy extent, altitude limits and surface floor."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        z = p[:, 2]
        return (z <= self.bounds[2, 1]) & (z >= self.floor_z(p[:, 0], p[:, 1]))

    def why_invalid(self, point: np.ndarray) -> str | None:
        """Why one point (3,) is not valid, in words; None when it is valid."""
        x, y, z = (float(v) for v in np.asarray(point, np.float64).reshape(3))
        (x0, x1), (y0, y1), (z0, z1) = self.bounds
        if not all(map(math.isfinite, (x, y, z))):
            return f"({x}, {y}, {z}) is not finite"
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            return f"({x:.2f}, {y:.2f}) m lies outside the scene's [0, {x1}] x [0, {y1}] m"
        if z > z1:
            return f"z = {z:.2f} m is above the maximum altitude {z1} m"
        if z < z0:
            return f"z = {z:.2f} m is below the minimum altitude {z0} m"
        floor = float(self.floor_z(x, y))
        if z < floor:
            where = (
                "the surface there plus the clearance is above the maximum altitude"
                if not math.isfinite(floor)
                else f"the lowest valid height there is {floor:.2f} m"
            )
            return (
                f"({x:.2f}, {y:.2f}, {z:.2f}) m is closer than the clearance "
                f"{self.clearance_m} m to the surface; {where}"
            )
        return None

    def densify(self, points: np.ndarray, step_m: float | None = None) -> np.ndarray:
        """Points (M, 3) along a polyline (N, 3), N >= 1, at most ``step_m`` apart.

        Every vertex is kept; the default step is the planner's check step.
        """
        return _densify(np.asarray(points, np.float64), step_m or self.check_step_m)[0]

    def segments_valid(self, points: np.ndarray) -> np.ndarray:
        """(N - 1,) bool: each segment of a polyline (N, 3) is valid at every point.

        Exact in three stages: both ends inside the (convex) xy extent and altitude limits;
        samples one coarse block apart decide most segments (one under the pixel floor
        refuses it; all above the block floor accept it, see ``_coarse``); the remaining
        segments are sampled at the check step against the pixel floor.
        """
        p = np.asarray(points, np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise PathPlanningError(f"a polyline must be (N, 3), got shape {p.shape}")
        if p.shape[0] < 2:
            return np.zeros(0, bool)
        (x0, x1), (y0, y1), (_, z1) = self.bounds
        x, y, z = p.T
        inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (z <= z1)
        ok = inside[:-1] & inside[1:]
        todo = np.flatnonzero(ok)
        if todo.size:
            a, b = p[:-1][todo], p[1:][todo]
            samples, seg = _sample_segments(a, b, self._block_m)
            r, c = self._pixel(samples[:, 0], samples[:, 1])
            z = samples[:, 2]
            below_pixel = np.zeros(todo.size, bool)
            np.logical_or.at(below_pixel, seg, z < self.floor[r, c])
            above_block = np.ones(todo.size, bool)
            np.logical_and.at(
                above_block, seg, z >= self._coarse[r // self._block, c // self._block]
            )
            ok[todo[below_pixel]] = False
            fine = ~below_pixel & ~above_block
            if fine.any():
                samples, seg = _sample_segments(a[fine], b[fine], self.check_step_m)
                r, c = self._pixel(samples[:, 0], samples[:, 1])
                below = np.zeros(int(fine.sum()), bool)
                np.logical_or.at(below, seg, samples[:, 2] < self.floor[r, c])
                ok[todo[fine][below]] = False
        return ok

    def segment_valid(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether the one segment a (3,) -> b (3,) is valid: :meth:`segments_valid` for a
        single segment, with less overhead (OMPL calls it for every motion)."""
        (x0, x1), (y0, y1), (_, z1) = self.bounds
        for p in (a, b):
            if not (x0 <= p[0] <= x1 and y0 <= p[1] <= y1 and p[2] <= z1):
                return False
        d = b - a
        length = math.sqrt(float(d @ d))
        n = max(math.ceil(length / self._block_m), 1)
        samples = a + (np.arange(n + 1) / n)[:, None] * d
        r, c = self._pixel(samples[:, 0], samples[:, 1])
        z = samples[:, 2]
        if (z < self.floor[r, c]).any():
            return False
        if (z >= self._coarse[r // self._block, c // self._block]).all():
            return True
        n = max(math.ceil(length / self.check_step_m), 1)
        samples = a + (np.arange(n + 1) / n)[:, None] * d
        r, c = self._pixel(samples[:, 0], samples[:, 1])
        return bool((samples[:, 2] >= self.floor[r, c]).all())

    def path_valid(self, points: np.ndarray) -> bool:
        p = np.asarray(points, np.float64)
        return bool(self.valid(p[:1]).all() and self.segments_valid(p).all())

    # --- planning ---------------------------------------------------------------------------
    def make_leg(self, points: np.ndarray) -> Leg:
        """A :class:`Leg` of a polyline (N, 3), N >= 2, with its length and flight time."""
        p = np.array(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2:
            raise PathPlanningError(f"a leg needs (N, 3) points with N >= 2, got {p.shape}")
        p.setflags(write=False)
        length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        return Leg(points=p, length_m=length, time_s=self.flight.path_time(p))

    def plan(self, start: np.ndarray, goal: np.ndarray, rng: np.random.Generator) -> Leg:
        """A valid leg from ``start`` (3,) to ``goal`` (3,) metres.

        Straight when the straight segment is valid; otherwise OMPL (seeded from ``rng``,
        which is advanced by one draw per attempt) with simplification, densely validated.
        Raises PathPlanningError for an invalid start, NoPathError (with the reason) when
        the goal is invalid or no path was found.
        """
        start = _as_point(start, "start")
        goal = _as_point(goal, "goal")
        reason = self.why_invalid(start)
        if reason is not None:
            raise PathPlanningError(f"the leg's start is not valid: {reason}")
        reason = self.why_invalid(goal)
        if reason is not None:
            raise NoPathError(f"the leg's goal is not valid: {reason}")
        straight = np.stack([start, goal])
        if self.segment_valid(start, goal):
            return self.make_leg(straight)
        failures = []
        for _ in range(self.config.attempts):
            seed = int(rng.integers(1, 2**31 - 1))
            points, why = self._plan_ompl(start, goal, seed)
            if points is not None:
                return self.make_leg(points)
            failures.append(why)
        raise NoPathError(
            f"no valid leg from {np.round(start, 2).tolist()} to {np.round(goal, 2).tolist()} "
            f"after {self.config.attempts} {self.config.planner} attempts ({'; '.join(failures)})"
            "; the goal may be walled in by surfaces above the maximum altitude, or raise "
            "max_motion_checks"
        )

    def _plan_ompl(
        self, start: np.ndarray, goal: np.ndarray, seed: int
    ) -> tuple[np.ndarray | None, str]:
        """One seeded OMPL attempt: (points (N, 3), "") or (None, why it failed)."""
        space = ob.RealVectorStateSpace(3)
        bounds = ob.RealVectorBounds(3)
        for i, (lo, hi) in enumerate(self.bounds):
            bounds.setLow(i, float(lo))
            bounds.setHigh(i, float(hi))
        space.setBounds(bounds)
        # OMPL complains when re-seeding after the first use, yet every RNG created after
        # setSeed draws its seed from the re-seeded generator, which is all we need.
        with _ompl_log_level(ou.LogLevel.LOG_NONE):
            ou.RNG.setSeed(seed)
            setup = og.SimpleSetup(space)
            si = setup.getSpaceInformation()
            setup.setStateValidityChecker(
                lambda s: bool(self.valid(np.array([[s[0], s[1], s[2]]]))[0])
            )
            motion = _MotionValidator(si, self)
            si.setMotionValidator(motion)
            s, g = space.allocState(), space.allocState()
            for i in range(3):
                s[i], g[i] = float(start[i]), float(goal[i])
            setup.setStartAndGoalStates(s, g)
            planner = og.RRTConnect(si) if self.config.planner == "rrtconnect" else og.RRT(si)
            setup.setPlanner(planner)
            deadline = time.perf_counter() + self.config.time_limit_s
            limit = self.config.max_motion_checks
            ptc = ob.PlannerTerminationCondition(
                lambda: motion.count >= limit or time.perf_counter() >= deadline
            )
            status = setup.solve(ptc)
            if not setup.haveExactSolutionPath():
                return None, f"seed {seed}: {status.asString()} after {motion.count} checks"
            path = setup.getSolutionPath()
            if self.config.simplify:
                setup.getPathSimplifier().reduceVertices(path)
            states = path.getStates()
            points = np.array([[st[0], st[1], st[2]] for st in states], np.float64)
        points[0], points[-1] = start, goal
        if self.config.simplify:
            points = self._tighten(self._shortcut(points))
        if not self.path_valid(points):
            return None, f"seed {seed}: OMPL's path failed the dense check"
        return points, ""

    def _shortcut(self, points: np.ndarray) -> np.ndarray:
        """Greedy string pulling: from each kept vertex, jump to the farthest vertex that a
        valid straight segment reaches. Keeps a valid path valid."""
        keep = [0]
        n = points.shape[0]
        while keep[-1] < n - 1:
            i = keep[-1]
            later = np.arange(i + 1, n)
            pairs = np.empty((2 * later.size, 3))
            pairs[0::2], pairs[1::2] = points[i], points[later]
            ok = self.segments_valid(pairs)[0::2]
            reachable = later[ok]
            keep.append(int(reachable.max()) if reachable.size else i + 1)
        return points[keep]

    def _tighten(self, points: np.ndarray, rounds: int = 6) -> np.ndarray:
        """Pull each interior vertex towards the midpoint of its neighbours (half way, else
        a quarter, else an eighth) while both of its segments stay valid. Deterministic;
        never lengthens the path; keeps a valid path valid."""
        p = points.copy()
        for _ in range(rounds):
            moved = False
            for i in range(1, p.shape[0] - 1):
                pull = 0.5 * (p[i - 1] + p[i + 1]) - p[i]
                for t in (0.5, 0.25, 0.125):
                    candidate = p[i] + t * pull
                    if self.segment_valid(p[i - 1], candidate) and self.segment_valid(
                        candidate, p[i + 1]
                    ):
                        p[i] = candidate
                        moved = True
                        break
            if not moved:
                break
        return p


def _as_point(p: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(p, np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise PathPlanningError(f"{name} must be a finite (3,) point in metres, got {p!r}")
    return a


def _sample_segments(a: np.ndarray, b: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples (M, 3) along the segments a[i] -> b[i] (S, 3), ends included, at most
    ``step`` apart, and the segment index (M,) of each sample."""
    d = b - a
    pieces = np.maximum(np.ceil(np.linalg.norm(d, axis=1) / step).astype(np.int64), 1)
    seg = np.repeat(np.arange(a.shape[0]), pieces + 1)
    first = np.cumsum(pieces + 1) - (pieces + 1)
    t = (np.arange(seg.size) - first[seg]) / pieces[seg]
    return a[seg] + t[:, None] * d[seg], seg


def _densify(points: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Samples (M, 3) along a polyline (N, 3) and the index of each segment's first sample.

    Segment i has n_i = ceil(length_i / step) pieces; its samples are
    samples[starts[i] : starts[i] + n_i + 1], sharing ends with its neighbours.
    """
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 1:
        raise PathPlanningError(f"a polyline must be (N, 3) with N >= 1, got {points.shape}")
    if points.shape[0] == 1:
        return points.copy(), np.zeros(0, np.int64)
    d = np.diff(points, axis=0)
    pieces = np.maximum(np.ceil(np.linalg.norm(d, axis=1) / step).astype(np.int64), 1)
    starts = np.concatenate([[0], np.cumsum(pieces)[:-1]])
    seg = np.repeat(np.arange(pieces.size), pieces)
    t = (np.arange(seg.size) - starts[seg]) / pieces[seg]
    samples = np.empty((seg.size + 1, 3))
    samples[:-1] = points[seg] + t[:, None] * d[seg]
    samples[-1] = points[-1]
    return samples, starts
