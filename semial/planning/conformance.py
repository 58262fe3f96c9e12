"""Conformance check of planners: a whole mission without rendering, against the rules of
:mod:`semial.planning.base`. Every registered planner is run through it in the tests.

The mission is flown twice from fresh contexts and planners under one seed; each leg is
checked, charged to a :class:`sim3d.flight.Budget`, and handed to an optional ``on_leg``
callback (map-based planners fuse their observations there). Checked:

* each leg starts at the current position, moves, and reports its true length and flight
  time (``ctx.flight.path_time``: stops at every vertex);
* each leg fits the remaining budget, so the budget is never exceeded;
* every point of every leg, sampled densely, lies inside the scene's xy extent and the
  altitude limits and clears the surface (``ctx.legs``);
* the mission ends (None) within ``max_steps`` legs, None is returned again on later calls,
  and a fresh planner with a zero budget returns None at once;
* both runs give identical legs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from semial.planning.base import Planner, PlannerConfig, PlanningContext, check_start
from semial.planning.paths import Leg
from sim3d.flight import Budget, BudgetExceededError

__all__ = ["ConformanceReport", "PlannerConformanceError", "check_planner"]


class PlannerConformanceError(AssertionError):
    """A planner broke a rule of the planner protocol; the message says which and where."""


@dataclass(frozen=True)
class ConformanceReport:
    """What one conforming mission did."""

    legs: int
    """Legs flown in one run."""
    spent_s: float
    """Flight time charged, seconds."""
    budget_s: float
    """The mission's budget, seconds."""
    points_checked: int
    """Densely sampled path points checked for bounds and clearance in one run."""


@dataclass(frozen=True, eq=False)
class _Run:
    legs: list[Leg]
    spent_s: float
    points_checked: int


def check_planner(
    planner: PlannerConfig | Callable[[PlanningContext], Planner],
    ctx: PlanningContext | Callable[[], PlanningContext],
    start: np.ndarray,
    budget_s: float,
    seed: int = 0,
    max_steps: int = 500,
    on_leg: Callable[[PlanningContext, Leg], None] | None = None,
) -> ConformanceReport:
    """Fly a mission twice and raise PlannerConformanceError at the first broken rule.

    planner: a config with ``build(ctx)`` or a function ctx -> planner; a fresh planner is
    built for every run. ctx: a context, or a function returning a fresh one per run (give
    one when ``on_leg`` changes the context's map, so that both runs start alike).
    start (3,) metres; budget_s seconds; seed of each run's ``numpy.random.Generator``.
    """
    build = planner.build if hasattr(planner, "build") else planner
    make_ctx = ctx if callable(ctx) else (lambda: ctx)
    first = _run(build, make_ctx, start, budget_s, seed, max_steps, on_leg)
    second = _run(build, make_ctx, start, budget_s, seed, max_steps, on_leg)
    _compare(first, second, seed)

    fresh_ctx = make_ctx()
    fresh = build(fresh_ctx)
    position = check_start(fresh_ctx, start)
    leg = fresh.next_leg(fresh_ctx, position.copy(), 0.0, np.random.default_rng(seed))
    if leg is not None:
        raise PlannerConformanceError(
            f"with a zero budget the planner returned a leg of {leg.time_s:.3f} s instead of "
            "None; check the budget before returning a leg"
        )
    return ConformanceReport(
        legs=len(first.legs),
        spent_s=first.spent_s,
        budget_s=float(budget_s),
        points_checked=first.points_checked,
    )


def _run(
    build: Callable[[PlanningContext], Planner],
    make_ctx: Callable[[], PlanningContext],
    start: np.ndarray,
    budget_s: float,
    seed: int,
    max_steps: int,
    on_leg: Callable[[PlanningContext, Leg], None] | None,
) -> _Run:
    ctx = make_ctx()
    position = check_start(ctx, start)
    planner = build(ctx)
    budget = Budget(budget_s)
    rng = np.random.default_rng(seed)
    legs: list[Leg] = []
    checked = 0
    for step in range(max_steps):
        leg = planner.next_leg(ctx, position.copy(), budget.remaining_s, rng)
        if leg is None:
            for again in (1, 2):
                later = planner.next_leg(ctx, position.copy(), budget.remaining_s, rng)
                if later is not None:
                    raise PlannerConformanceError(
                        f"the planner returned None after {step} legs, then a leg on call "
                        f"{again} after that; None must end the mission for good"
                    )
            return _Run(legs=legs, spent_s=budget.spent_s, points_checked=checked)
        checked += _check_leg(ctx, leg, position, budget.remaining_s, step)
        try:
            budget.charge(leg.time_s)
        except BudgetExceededError as err:
            raise PlannerConformanceError(f"leg {step}: {err}") from err
        if on_leg is not None:
            on_leg(ctx, leg)
        legs.append(leg)
        position = np.array(leg.points[-1], np.float64)
    raise PlannerConformanceError(
        f"the mission did not end within {max_steps} legs ({budget.remaining_s:.1f} s of "
        f"{budget.total_s:.1f} s left); the planner must return None once nothing fits the "
        "budget; or raise max_steps / lower budget_s if the mission is just long"
    )


def _check_leg(
    ctx: PlanningContext, leg: Leg, position: np.ndarray, budget_left_s: float, step: int
) -> int:
    """Check one leg; returns the number of densely sampled points checked."""
    where = f"leg {step}"
    points = np.asarray(getattr(leg, "points", None), dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 2:
        raise PlannerConformanceError(f"{where}: points must be (N, 3), N >= 2, got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise PlannerConformanceError(f"{where}: points hold non-finite values")
    if not np.allclose(points[0], position, rtol=0, atol=1e-9):
        raise PlannerConformanceError(
            f"{where} starts at {points[0].tolist()}, not at the vehicle's position "
            f"{position.tolist()}"
        )
    length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
    if not length > 0:
        raise PlannerConformanceError(f"{where} does not move; skip waypoints already reached")
    if not np.isclose(leg.length_m, length, rtol=1e-9, atol=1e-9):
        raise PlannerConformanceError(
            f"{where} reports length {leg.length_m} m, its points span {length} m"
        )
    true_time = ctx.flight.path_time(points)
    if not np.isclose(leg.time_s, true_time, rtol=1e-9, atol=1e-9):
        raise PlannerConformanceError(
            f"{where} reports {leg.time_s} s of flight; the flight model gives {true_time} s "
            "(stopping at every vertex); compute times with ctx.flight or LegPlanner.make_leg"
        )
    if leg.time_s > budget_left_s:
        raise PlannerConformanceError(
            f"{where} takes {leg.time_s:.3f} s but only {budget_left_s:.3f} s of budget are "
            "left; return None when the next leg does not fit"
        )
    samples = ctx.legs.densify(points)
    (w, h), (z0, z1) = ctx.size_m, ctx.altitude_limits
    x, y, z = samples.T
    outside = (x < 0) | (x > w) | (y < 0) | (y > h) | (z < z0) | (z > z1)
    if outside.any():
        p = samples[np.argmax(outside)]
        raise PlannerConformanceError(
            f"{where} leaves the scene's [0, {w}] x [0, {h}] m or the altitude limits "
            f"[{z0}, {z1}] m at {np.round(p, 3).tolist()}"
        )
    bad = ~ctx.legs.valid(samples)
    if bad.any() or not ctx.legs.segments_valid(points).all():
        p = samples[np.argmax(bad)] if bad.any() else points[0]
        raise PlannerConformanceError(
            f"{where} does not clear the surface: {ctx.legs.why_invalid(p)}; plan legs with "
            "ctx.legs.plan"
        )
    return int(samples.shape[0])


def _compare(first: _Run, second: _Run, seed: int) -> None:
    if len(first.legs) != len(second.legs):
        raise PlannerConformanceError(
            f"two runs under seed {seed} flew {len(first.legs)} and {len(second.legs)} legs; "
            "draw all randomness from the rng argument"
        )
    for k, (a, b) in enumerate(zip(first.legs, second.legs, strict=True)):
        if not (np.array_equal(a.points, b.points) and a.time_s == b.time_s):
            raise PlannerConformanceError(
                f"two runs under seed {seed} differ at leg {k}: {np.round(a.end, 3).tolist()} "
                f"vs {np.round(b.end, 3).tolist()}; draw all randomness from the rng argument"
            )
