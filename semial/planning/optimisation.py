"""Optimisation planner: CMA-ES (the ``cma`` package) over a horizon of waypoints, receding.

Decision variables: ``horizon`` waypoints (x, y, z), each coordinate scaled to [0, 1] over
the scene's extent and the altitude limits (``cma``'s bound handling keeps them inside); a
waypoint below the surface floor is raised to it (a deterministic repair), one where even
the maximum altitude is too low makes the path infeasible.

Objective (maximised): information per second of flight,
``J = sum_k I_k / T``, with ``I_k`` the criterion of waypoint k given the earlier
waypoints (forward-simulated training counts, :func:`~semial.planning.information.
sequence_information`) and ``T`` the straight-line flight time of the whole path *from the
vehicle's position*: the first leg is charged like every other (the reference does not).
A path with ``T`` over the budget left, or a first waypoint closer than ``MIN_MOVE_M``, is
infeasible; CMA-ES sees a penalty growing with the overrun, and it is never chosen.

Greedy initialisation: waypoints are picked one after the other from a lattice
(``lattice_m`` spacing times ``altitudes_m``, scored once per step in one ``map.visible``
call), each maximising its marginal information per second of its own leg while the path
still fits the budget; the horizon shrinks when the budget allows fewer waypoints. CMA-ES
starts there; the result is the better of the greedy path and CMA-ES's best by ``J``, so it
is never worse than the initialisation. Only the first waypoint is flown (one OMPL leg);
then the planner replans. When that leg cannot be planned or does not fit, the greedy
first waypoint and then the lattice by marginal rate are tried.

Cost of a step: the whole scene's lattice (the scene's area over ``lattice_m`` squared, times
the altitudes: 300 poses on a 300 m scene, 2700 on a 900 m one) cast once for the greedy
initialisation, and ``population`` x ``generations`` paths of ``horizon`` waypoints; it
grows with the scene's area, not with what is mapped: this planner searches the whole
scene by design (a lattice limited to the budget's reach would bound it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from semial.planning.base import (
    PlannerConfig,
    PlanningContext,
    check_altitudes,
    check_at_least,
    check_positive,
    register_planner,
)
from semial.planning.information import InformationConfig
from semial.planning.map_based import (
    MIN_MOVE_M,
    InformativePlanner,
    altitude_levels,
    lift_at_heights,
)
from semial.planning.paths import PathPlanningError

__all__ = ["OptimisationConfig", "OptimisationPlanner", "OptimisationResult"]


@dataclass(frozen=True)
class OptimisationResult:
    """One replanning step: paths (H, 3) metres and their objective J (information per
    second, -inf when infeasible)."""

    greedy_path: np.ndarray
    greedy_value: float
    path: np.ndarray
    value: float
    evaluations: int


@register_planner
@dataclass(frozen=True)
class OptimisationConfig(PlannerConfig):
    """CMA-ES over a receding horizon of waypoints with a greedy lattice initialisation."""

    name: ClassVar[str] = "optimisation"
    uses_map: ClassVar[bool] = True

    @classmethod
    def with_altitude(cls, altitude_m: float) -> dict:
        """The options that make this planner fly at ``altitude_m`` only (metres above the
        datum): the campaign protocol's hook (:mod:`semial.campaign.protocol`)."""
        return {"fixed_altitude_m": altitude_m}

    horizon: int = 3
    """Waypoints optimised per step (fewer when the budget left is short)."""
    lattice_m: float = 30.0
    """Spacing of the greedy initialisation's lattice, metres."""
    altitudes_m: tuple[float, ...] = (20.0, 30.0, 45.0)
    """Heights of the lattice above the datum, metres (clipped to the altitude limits)."""
    fixed_altitude_m: float | None = None
    """Fly every waypoint at this height (raised where the surface requires): CMA-ES then
    moves only x and y, and the lattice has this one height; None: heights are optimised."""
    population: int = 10
    """CMA-ES population size (paths per generation)."""
    generations: int = 12
    """CMA-ES generations per step (a fixed count, so results do not depend on the CPU)."""
    sigma0: float = 0.1
    """Initial CMA-ES step size, as a share of the scene extent and altitude range."""
    max_attempts: int = 5
    """OMPL legs planned per step before the mission ends."""
    information: InformationConfig = field(default_factory=lambda: InformationConfig(rays=24))
    """The information criterion (24 x 24 rays: many paths are scored per step)."""

    def __post_init__(self) -> None:
        if self.horizon < 1 or self.population < 2 or self.generations < 0:
            raise PathPlanningError(
                "need horizon >= 1, population >= 2, generations >= 0, got "
                f"{self.horizon}, {self.population}, {self.generations}"
            )
        check_positive("lattice_m", self.lattice_m)
        if not 0 < self.sigma0 <= 0.5:
            raise PathPlanningError(f"sigma0 must lie in (0, 0.5], got {self.sigma0}")
        check_altitudes(self.altitudes_m)
        if self.fixed_altitude_m is not None:
            check_altitudes((self.fixed_altitude_m,))
        check_at_least("max_attempts", self.max_attempts, 1)

    def build(self, ctx: PlanningContext) -> OptimisationPlanner:
        return OptimisationPlanner(self, ctx)


class OptimisationPlanner(InformativePlanner):
    """Receding-horizon CMA-ES planner (see the module docstring); one per mission."""

    def __init__(self, config: OptimisationConfig, ctx: PlanningContext) -> None:
        super().__init__(config, ctx)
        w, h = ctx.size_m
        lo, hi = ctx.altitude_limits
        self._lo = np.array([0.0, 0.0, lo])
        self._span = np.array([w, h, hi - lo])
        xx, yy = np.meshgrid(_axis(w, config.lattice_m), _axis(h, config.lattice_m), indexing="ij")
        xy = np.column_stack([xx.ravel(), yy.ravel()])
        heights = (
            config.altitudes_m if config.fixed_altitude_m is None else (config.fixed_altitude_m,)
        )
        self.lattice = lift_at_heights(ctx, xy, altitude_levels(ctx, heights))
        self.last: OptimisationResult | None = None

    # --- objective ------------------------------------------------------------------------
    def decode(self, ctx: PlanningContext, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x (B, 3H) in [0, 1] -> (paths (B, H, 3) metres, repaired z; valid (B,) bool)."""
        x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
        p = self._lo + x.reshape(len(x), -1, 3) * self._span
        if self.config.fixed_altitude_m is not None:
            p[..., 2] = self.config.fixed_altitude_m
        floor = ctx.legs.floor_z(p[..., 0], p[..., 1])
        p[..., 2] = np.maximum(p[..., 2], np.where(np.isfinite(floor), floor, 0.0))
        valid = np.all(np.isfinite(floor) & (p[..., 2] <= self._lo[2] + self._span[2]), axis=1)
        return p, valid

    def encode(self, path: np.ndarray) -> np.ndarray:
        """A path (H, 3) metres -> x (3H,) in [0, 1]."""
        return ((np.asarray(path) - self._lo) / self._span).reshape(-1)

    def path_times(self, ctx: PlanningContext, position: np.ndarray, paths: np.ndarray):
        """Straight-line flight times (B,) seconds of paths (B, H, 3) from ``position``,
        the first leg included, and the first legs' lengths (B,) metres."""
        full = np.concatenate([np.broadcast_to(position, (len(paths), 1, 3)), paths], axis=1)
        legs = np.linalg.norm(np.diff(full, axis=1), axis=2)
        return ctx.flight.leg_time(legs).sum(axis=1), legs[:, 0]

    def objective(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        paths: np.ndarray,
        budget_left_s: float,
        valid: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """J (B,) of paths (B, H, 3) (-inf when infeasible) and the overrun (B,) seconds
        (0 when feasible; the CMA-ES penalty). Call ``self.model.refresh`` first."""
        paths = np.asarray(paths, np.float64)
        b_n, h_n, _ = paths.shape
        t, first = self.path_times(ctx, position, paths)
        ok = (first >= MIN_MOVE_M) & (t <= budget_left_s)
        if valid is not None:
            ok &= valid
        value = np.full(b_n, -np.inf)
        if ok.any():
            views = self.model.views(ctx.map, paths[ok].reshape(-1, 3))
            info = self.model.score_paths(views, (int(ok.sum()), h_n), self.memory).sum(axis=1)
            value[ok] = info / t[ok]
        overrun = np.maximum(t - budget_left_s, 0.0) + (first < MIN_MOVE_M) * 1.0
        if valid is not None:
            overrun = overrun + (~valid) * budget_left_s
        return value, overrun

    # --- one step -------------------------------------------------------------------------
    def greedy(
        self, ctx: PlanningContext, position: np.ndarray, budget_left_s: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Greedy path (H', 3), H' <= horizon (may be empty), and the lattice order of the
        first pick (by marginal information per second) for fallbacks."""
        vmap = ctx.map
        views = self.model.views(vmap, self.lattice)
        ratio = self.model.config.form == "ratio"
        table = self.model.pose_table(views, self.memory) if ratio else None
        picks: list[int] = []
        first_order = np.zeros(0, np.int64)
        here, left = position, budget_left_s
        for k in range(self.config.horizon):
            dist = np.linalg.norm(self.lattice - here, axis=1)
            t = ctx.flight.leg_time(dist)
            fits = (dist >= MIN_MOVE_M) & (t <= left)
            if not fits.any():
                break
            cand = np.flatnonzero(fits)
            path_idx = np.concatenate(
                [np.broadcast_to(np.array(picks, np.int64), (len(cand), k)), cand[:, None]], axis=1
            )
            if table is not None:
                gain = table.path_values(path_idx)[:, -1]
            else:
                sub = views.take(path_idx.reshape(-1))
                gain = self.model.score_paths(sub, (len(cand), k + 1), self.memory)[:, -1]
            rate = gain / t[cand]
            order = cand[np.argsort(-rate, kind="stable")]
            if k == 0:
                first_order = order
            best = int(order[0])
            picks.append(best)
            left -= float(t[best])
            here = self.lattice[best]
        return self.lattice[picks], first_order

    def optimise(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> tuple[OptimisationResult | None, np.ndarray]:
        """Greedy initialisation, then CMA-ES -> (result or None when nothing fits, the
        fallback lattice order)."""
        greedy_path, first_order = self.greedy(ctx, position, budget_left_s)
        if not len(greedy_path):
            return None, first_order
        greedy_value = float(self.objective(ctx, position, greedy_path[None], budget_left_s)[0][0])
        best_path, best_value, evaluations = greedy_path, greedy_value, 1
        cfg = self.config
        if cfg.generations > 0:
            x0 = np.clip(self.encode(greedy_path), 1e-6, 1 - 1e-6)
            import cma  # imported here: it takes ~2 s to import

            es = cma.CMAEvolutionStrategy(
                x0,
                cfg.sigma0,
                {
                    "bounds": [0.0, 1.0],
                    "popsize": cfg.population,
                    "maxiter": cfg.generations,
                    "seed": np.nan,  # never touch numpy's global generator ...
                    "randn": lambda lam, n: rng.standard_normal((lam, n)),  # ... draw from ours
                    "verbose": -9,
                    "verb_log": 0,
                    "verb_disp": 0,
                    "tolfun": 0.0,
                    "tolx": 0.0,
                    "tolflatfitness": cfg.generations + 1,
                },
            )
            for _ in range(cfg.generations):
                xs = np.array(es.ask())
                paths, valid = self.decode(ctx, xs)
                value, overrun = self.objective(ctx, position, paths, budget_left_s, valid)
                evaluations += len(xs)
                # J >= 0 when feasible, so every infeasible path ranks below every feasible one.
                fitness = np.where(np.isfinite(value), -value, 1.0 + overrun)
                es.tell(list(xs), fitness.tolist())
                k = int(np.argmax(value))
                if value[k] > best_value:
                    best_path, best_value = paths[k], float(value[k])
        result = OptimisationResult(greedy_path, greedy_value, best_path, best_value, evaluations)
        return result, first_order

    def goals(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """The first waypoint of the best path, of the greedy path, then the lattice by
        marginal rate."""
        self.record_view(ctx, position)
        self.model.refresh(ctx.map, self.memory)
        result, fallback = self.optimise(ctx, position, budget_left_s, rng)
        self.last = result
        if result is None:
            return np.zeros((0, 3))
        return np.concatenate([result.path[:1], result.greedy_path[:1], self.lattice[fallback]])


def _axis(extent: float, spacing: float) -> np.ndarray:
    """Cell centres (n,) covering [0, extent] at most ``spacing`` apart."""
    n = max(1, math.ceil(extent / spacing - 1e-9))
    return (np.arange(n) + 0.5) * (extent / n)
