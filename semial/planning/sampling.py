"""Sampling planner: Monte Carlo tree search with UCT over discrete motions.

Motions. From a node the vehicle moves ``step_units`` grid units (``grid_m`` metres each)
in one of 8 directions (the 4 axes and the 4 diagonals), or stays in place, and at the same
time keeps its height level or changes it to the next level of ``altitudes_m`` up or down
(staying in place at the same level is not a motion): 8 * len(step_units) * 3 + 2 motions.
All positions a search can reach therefore lie on a lattice around the vehicle (its xy
plus grid offsets, at the levels); the lattice within ``horizon`` motions and within the
budget's straight-line reach is ray cast once per step, in one ``map.visible`` call, and
every simulation reads from it. A lattice pose below the surface floor is raised to it;
poses outside the scene or where even the maximum altitude is too low are not reachable.

Search. ``iterations`` simulations, each: select by UCT (``Q / N + c sqrt(ln N_parent /
N)``, ties to the lower motion index) down to a node with untried motions, expand one
(untried motions are shuffled with the caller's ``rng`` when a node is created), then roll
out uniformly random feasible motions (drawn from ``rng``) until the path has ``horizon``
motions or nothing fits. A motion is feasible when its target is reachable and the path's
straight-line flight time from the vehicle, this motion included, fits the budget left. The
return of a simulated path is its information per second, ``sum_k I_k / sum_k t_k``, with
``I_k`` computed with forward-simulated training counts (the counts the earlier images of
the path would add, :func:`~semial.planning.information.sequence_information`), divided
by ``I_max / t_min`` (best single lattice pose, shortest motion) so returns are about 0..1.
The tree holds at most ``max_nodes`` nodes; once full it stops expanding and simulations
roll out from the leaf they reach. Everything is a fixed amount of work, so one seed gives
one path on any machine.

Choice. The root's child visited most (ties: higher mean return, then lower motion index)
is the next waypoint; when its OMPL leg cannot be planned or does not fit the budget, the
next child by visits is tried. No feasible motion at the root ends the mission.

Cost of a step: the lattice within ``horizon`` motions (at most (2 r + 1)^2 poses per
level, r = horizon x the longest step) cast once, a pose table over the voxels those poses
see, and ``iterations`` simulations; it does not depend on the size of the map.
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
    check_positive,
    register_planner,
)
from semial.planning.information import InformationConfig
from semial.planning.map_based import MIN_MOVE_M, InformativePlanner, altitude_levels
from semial.planning.paths import PathPlanningError

__all__ = ["SamplingConfig", "SamplingPlanner", "SearchTree", "motions"]

_DIRS = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1]])


def motions(step_units: tuple[int, ...]) -> np.ndarray:
    """The motion set (A, 3) int64 of (dx, dy) grid units and a level change in {-1, 0, 1}
    (see the module docstring), in a fixed order."""
    out = [(0, 0, -1), (0, 0, 1)]
    for step in step_units:
        for dx, dy in _DIRS:
            for dl in (0, -1, 1):
                out.append((dx * step, dy * step, dl))
    return np.array(out, np.int64)


@register_planner
@dataclass(frozen=True)
class SamplingConfig(PlannerConfig):
    """MCTS with UCT over discrete motions, bounded tree, simulated training counts."""

    name: ClassVar[str] = "sampling"
    uses_map: ClassVar[bool] = True

    @classmethod
    def with_altitude(cls, altitude_m: float) -> dict:
        """The options that make this planner fly at ``altitude_m`` only (metres above the
        datum): the campaign protocol's hook (:mod:`semial.campaign.protocol`)."""
        return {"altitudes_m": (altitude_m,)}

    grid_m: float = 12.0
    """Grid unit of the motions, metres."""
    step_units: tuple[int, ...] = (1, 2)
    """Step lengths of the motions, in grid units (positive integers)."""
    altitudes_m: tuple[float, ...] = (20.0, 30.0, 45.0)
    """Height levels above the datum, metres (clipped to the altitude limits)."""
    horizon: int = 3
    """Motions per simulated path (tree depth plus rollout)."""
    iterations: int = 300
    """Simulations per replanning step."""
    max_nodes: int = 2000
    """Largest tree (nodes, root included)."""
    exploration: float = 0.7
    """UCT exploration constant c (returns are scaled to about 0..1)."""
    max_attempts: int = 5
    """OMPL legs planned per step before the mission ends."""
    information: InformationConfig = field(default_factory=lambda: InformationConfig(rays=24))
    """The information criterion (24 x 24 rays: the lattice holds hundreds of poses)."""

    def __post_init__(self) -> None:
        check_positive("grid_m", self.grid_m)
        if not self.step_units or any(int(s) != s or s < 1 for s in self.step_units):
            raise PathPlanningError(f"step_units must be positive integers, got {self.step_units}")
        check_altitudes(self.altitudes_m)
        if self.horizon < 1 or self.iterations < 1 or self.max_nodes < 2:
            raise PathPlanningError(
                "need horizon >= 1, iterations >= 1 and max_nodes >= 2, got "
                f"{self.horizon}, {self.iterations}, {self.max_nodes}"
            )
        if not self.exploration >= 0 or self.max_attempts < 1:
            raise PathPlanningError(
                f"need exploration >= 0 and max_attempts >= 1, got {self.exploration}, "
                f"{self.max_attempts}"
            )

    def build(self, ctx: PlanningContext) -> SamplingPlanner:
        return SamplingPlanner(self, ctx)


class SearchTree:
    """A bounded search tree in flat arrays; node 0 is the root.

    Per node: ``pose`` lattice pose index (-1 at the root), ``depth`` motions from the
    root, ``time`` straight-line flight time from the vehicle (seconds), ``visits``,
    ``value`` sum of returns, ``motion`` index of the motion from its parent, ``parent``;
    ``children[node]`` maps motion index -> child, ``untried[node]`` lists motion indices.
    """

    def __init__(self, max_nodes: int) -> None:
        self.max_nodes = max_nodes
        self.pose = np.full(max_nodes, -1, np.int64)
        self.cell = np.zeros((max_nodes, 3), np.int64)
        self.depth = np.zeros(max_nodes, np.int64)
        self.time = np.zeros(max_nodes)
        self.visits = np.zeros(max_nodes, np.int64)
        self.value = np.zeros(max_nodes)
        self.motion = np.full(max_nodes, -1, np.int64)
        self.parent = np.full(max_nodes, -1, np.int64)
        self.children: list[dict[int, int]] = []
        self.untried: list[list[int]] = []
        self.size = 0

    @property
    def full(self) -> bool:
        return self.size >= self.max_nodes

    def add(self, parent: int, motion: int, pose: int, cell, depth: int, time: float) -> int:
        k = self.size
        self.pose[k], self.cell[k], self.depth[k], self.time[k] = pose, cell, depth, time
        self.motion[k], self.parent[k] = motion, parent
        self.children.append({})
        self.untried.append([])
        self.size += 1
        if parent >= 0:
            self.children[parent][motion] = k
        return k


class SamplingPlanner(InformativePlanner):
    """MCTS planner (see the module docstring); one per mission."""

    def __init__(self, config: SamplingConfig, ctx: PlanningContext) -> None:
        super().__init__(config, ctx)
        self.motions = motions(tuple(int(s) for s in config.step_units))
        self.levels = altitude_levels(ctx, config.altitudes_m)
        self.tree: SearchTree | None = None
        """The last step's search tree (for inspection)."""

    # --- lattice ---------------------------------------------------------------------------
    def _lattice(self, ctx: PlanningContext, position: np.ndarray, budget_left_s: float):
        """The reachable lattice -> (positions (M, 3), cells (M, 3) int64 (i, j, level),
        lookup (2r+1, 2r+1, L) int64 pose index or -1, radius r in grid units)."""
        cfg = self.config
        r = cfg.horizon * max(int(s) for s in cfg.step_units)
        off = np.arange(-r, r + 1)
        i, j, lev = np.meshgrid(off, off, np.arange(len(self.levels)), indexing="ij")
        cells = np.stack([i, j, lev], -1).reshape(-1, 3)
        xy = position[:2] + cfg.grid_m * cells[:, :2]
        floor = ctx.legs.floor_z(xy[:, 0], xy[:, 1])
        z = np.maximum(self.levels[cells[:, 2]], floor)
        p = np.column_stack([xy, z])
        ok = np.isfinite(z) & (z <= ctx.altitude_limits[1])
        dist = np.linalg.norm(np.where(ok[:, None], p - position, 0.0), axis=1)
        ok &= ctx.flight.leg_time(dist) <= budget_left_s
        lookup = np.full(len(p), -1, np.int64)
        lookup[ok] = np.arange(int(ok.sum()))
        return p[ok], cells[ok], lookup.reshape(i.shape), r

    def _neighbours(self, ctx, position, lattice, cells, lookup, r, level0):
        """Motion targets (M + 1, A) int64 (-1: not a motion) and their straight-line times
        (M + 1, A) seconds, from every lattice pose and (last row) from the vehicle."""
        from_cells = np.vstack([cells, [[0, 0, level0]]])
        from_pos = np.vstack([lattice, position[None]])
        tgt = from_cells[:, None, :] + self.motions[None]
        inside = (
            (np.abs(tgt[..., 0]) <= r)
            & (np.abs(tgt[..., 1]) <= r)
            & (tgt[..., 2] >= 0)
            & (tgt[..., 2] < len(self.levels))
        )
        t_idx = np.where(inside[..., None], tgt + [r, r, 0], 0)
        nbr = np.where(inside, lookup[t_idx[..., 0], t_idx[..., 1], t_idx[..., 2]], -1)
        d = np.linalg.norm(lattice[np.maximum(nbr, 0)] - from_pos[:, None], axis=2)
        nbr[d < MIN_MOVE_M] = -1
        return nbr, ctx.flight.leg_time(np.where(nbr >= 0, d, 0.0))

    # --- search ---------------------------------------------------------------------------
    def search(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> tuple[SearchTree, np.ndarray]:
        """Run the search -> (tree, lattice positions (M, 3))."""
        cfg = self.config
        lattice, cells, lookup, r = self._lattice(ctx, position, budget_left_s)
        tree = SearchTree(cfg.max_nodes)
        level0 = int(np.argmin(np.abs(self.levels - position[2])))
        root_row = len(lattice)
        tree.add(-1, -1, -1, (0, 0, level0), 0, 0.0)
        if not len(lattice):
            return tree, lattice
        nbr, nbr_t = self._neighbours(ctx, position, lattice, cells, lookup, r, level0)
        views = self.model.views(ctx.map, lattice)
        if self.model.config.form == "ratio":
            table = self.model.pose_table(views, self.memory)

            def values(poses: list[int]) -> np.ndarray:
                return table.path_values(np.array([poses], np.int64))[0]
        else:

            def values(poses: list[int]) -> np.ndarray:
                sub = views.take(np.array(poses, np.int64))
                return self.model.score_paths(sub, (1, len(poses)), self.memory)[0]

        single = self.model.score(views, self.memory)
        t_min = float(nbr_t[nbr >= 0].min()) if (nbr >= 0).any() else 1.0
        scale = max(float(single.max()), 1e-12) / max(t_min, 1e-9)

        def feasible(node: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            """Feasible motions from a node -> (motion indices, target poses, path times)."""
            row = root_row if tree.pose[node] < 0 else int(tree.pose[node])
            t = tree.time[node] + nbr_t[row]
            m = np.flatnonzero((nbr[row] >= 0) & (t <= budget_left_s))
            return m, nbr[row, m], t[m]

        def rollout_feasible(pose: int, time_used: float):
            t = time_used + nbr_t[pose]
            m = np.flatnonzero((nbr[pose] >= 0) & (t <= budget_left_s))
            return nbr[pose, m], t[m]

        def open_node(node: int) -> None:
            if tree.depth[node] < cfg.horizon:
                tree.untried[node] = [int(a) for a in rng.permutation(feasible(node)[0])]

        open_node(0)
        for _ in range(cfg.iterations):
            node = 0
            # selection (through nodes with untried motions too once the tree is full)
            while tree.children[node] and (tree.full or not tree.untried[node]):
                kids = tree.children[node]
                ln = math.log(max(tree.visits[node], 1))
                best, best_u = -1, -np.inf
                for a in sorted(kids):
                    c = kids[a]
                    n = tree.visits[c]
                    u = (
                        np.inf
                        if n == 0
                        else tree.value[c] / n + cfg.exploration * math.sqrt(ln / n)
                    )
                    if u > best_u:
                        best, best_u = c, u
                node = best
            # expansion
            if tree.untried[node] and not tree.full:
                a = tree.untried[node].pop()
                row = root_row if tree.pose[node] < 0 else int(tree.pose[node])
                pose = int(nbr[row, a])
                t = float(tree.time[node] + nbr_t[row, a])
                cell = tree.cell[node] + self.motions[a]
                node = tree.add(node, a, pose, cell, int(tree.depth[node]) + 1, t)
                open_node(node)
            # the path from the root to the node, then a uniformly random rollout
            poses, k = [], node
            while k > 0:
                poses.append(int(tree.pose[k]))
                k = int(tree.parent[k])
            poses.reverse()
            time_used = float(tree.time[node])
            while len(poses) < cfg.horizon:
                pose_row = poses[-1] if poses else root_row
                nxt, t = rollout_feasible(pose_row, time_used)
                if not len(nxt):
                    break
                q = int(rng.integers(len(nxt)))
                poses.append(int(nxt[q]))
                time_used = float(t[q])
            ret = float(values(poses).sum()) / time_used / scale if poses else 0.0
            # backpropagation
            k = node
            while k >= 0:
                tree.visits[k] += 1
                tree.value[k] += ret
                k = int(tree.parent[k])
        return tree, lattice

    def ranked_children(self, tree: SearchTree) -> list[int]:
        """Root children by visits, then mean return, then motion index (best first)."""
        kids = list(tree.children[0].values()) if tree.size else []

        def key(c: int) -> tuple:
            return (-tree.visits[c], -tree.value[c] / max(tree.visits[c], 1), tree.motion[c])

        return sorted(kids, key=key)

    def goals(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """The poses of the root's children, best first (:meth:`ranked_children`)."""
        self.record_view(ctx, position)
        self.model.refresh(ctx.map, self.memory)
        tree, lattice = self.search(ctx, position, budget_left_s, rng)
        self.tree = tree
        kids = self.ranked_children(tree)
        if not kids:
            return np.zeros((0, 3))
        return lattice[tree.pose[np.array(kids)]]
