"""Frontier planner: global; flies to the candidate pose of highest information on the
frontier between known and unknown space, optionally weighed by travel time.

Frontier. The map's observed columns (``known_columns()``, (nx, ny)) are cut into square
cells of ``spacing_m``; a cell holding both an observed column and an unobserved column that
is 4-adjacent to an observed one is a frontier cell, and its candidate xy is the mean of
those frontier columns (so candidates sit on the frontier itself, half their view unknown).
Each candidate xy is tried at every height of ``altitudes_m`` (clipped to the altitude
limits, raised where the surface requires). When there are fewer than ``min_candidates``
frontier candidate poses (an empty map, a fully explored map) the cell centres of the whole
scene are added, so the planner also goes back to uncertain known regions.

Choice. Every candidate is scored by the information criterion (one ``map.visible`` call)
with the training counts and footprints of the images this mission has taken; the utility
is ``I / (1 + t / travel_time_scale_s)`` with t the straight-line flight time from the
vehicle (``travel_time_scale_s = None``: ``I`` alone). Candidates whose straight-line time
(a lower bound of any leg's) exceeds the budget are pruned; OMPL legs are planned for the
best ones in order until one fits.

Cost of a step. The frontier is kept per map tile (:class:`FrontierTiles`) and redone only
where the map changed since the last step; scoring casts at most ``max_candidates`` poses
and reads the layers of the voxels they see. So a step costs what the last step mapped,
plus O(number of cells) (the scene's area over ``spacing_m`` squared, a few thousand), plus
the casts; only a mission's first step goes over the whole map.
"""

from __future__ import annotations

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
from semial.planning.map_based import InformativePlanner, lift_at_heights
from semial.planning.paths import PathPlanningError

__all__ = [
    "FrontierConfig",
    "FrontierPlanner",
    "FrontierTiles",
    "frontier_candidates",
    "frontier_cell_sums",
]


def frontier_cell_sums(
    known: np.ndarray, corner: tuple[int, int], per: int, cells_y: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Frontier columns of a window of a known-columns grid, summed per frontier cell.

    known (a + 2, b + 2) bool: the window's columns with a border of one column on every
    side (False beyond the map); corner (ix, iy) the grid index of the window's first inner
    column; cells of ``per`` x ``per`` columns, ``cells_y`` of them along y -> (cell ids
    (k,), frontier columns (k,), sums of their ix (k,), sums of their iy (k,)) int64, one
    entry per cell holding frontier columns of the window. A frontier column is an
    unobserved column with an observed 4-neighbour. Integer sums: windows add up exactly.
    """
    inner = known[1:-1, 1:-1]
    grown = known[:-2, 1:-1] | known[2:, 1:-1] | known[1:-1, :-2] | known[1:-1, 2:]
    ix, iy = np.nonzero(grown & ~inner)
    ix += corner[0]
    iy += corner[1]
    cell = (ix // per) * cells_y + iy // per
    cells, inverse, count = np.unique(cell, return_inverse=True, return_counts=True)
    sums = [np.bincount(inverse, weights=i, minlength=len(cells)) for i in (ix, iy)]
    return cells, count, *(np.rint(v).astype(np.int64) for v in sums)


def _cell_grid(shape: tuple[int, int], res: float, spacing_m: float) -> tuple[int, int, int]:
    """(columns per cell, cells along x, cells along y) of a (nx, ny) column grid."""
    per = max(1, int(round(spacing_m / res)))
    return per, -(-shape[0] // per), -(-shape[1] // per)


def _frontier_xy(sums, origin_xy, res, n_cells) -> np.ndarray:
    """Per-window cell sums (a list of :func:`frontier_cell_sums` results) -> frontier xy
    (F, 2) metres, the mean of each cell's frontier columns, cells ascending."""
    cells, count, sx, sy = (np.concatenate(part) for part in zip(*sums, strict=True))
    total = np.bincount(cells, weights=count, minlength=n_cells)
    has = np.flatnonzero(total)
    mean = [np.bincount(cells, weights=v, minlength=n_cells)[has] / total[has] for v in (sx, sy)]
    return np.asarray(origin_xy, np.float64) + (np.column_stack(mean) + 0.5) * res


def _cell_centres(origin_xy, res, per, cx, cy) -> np.ndarray:
    gx, gy = np.meshgrid(np.arange(cx), np.arange(cy), indexing="ij")
    cells = np.column_stack([gx.ravel(), gy.ravel()])
    return np.asarray(origin_xy, np.float64) + (cells + 0.5) * (per * res)


def frontier_candidates(known: np.ndarray, origin_xy: np.ndarray, res: float, spacing_m: float):
    """Frontier cells of a known-columns grid.

    known (nx, ny) bool (x east, y north), origin_xy (2,) metres of column (0, 0)'s corner,
    res column edge metres, spacing_m cell edge metres -> (frontier xy (F, 2) metres, one
    per frontier cell, the mean of its frontier columns; all cell centres (C, 2) metres).
    A frontier column is an unobserved column with an observed 4-neighbour.
    """
    known = np.asarray(known, bool)
    per, cx, cy = _cell_grid(known.shape, res, spacing_m)
    sums = frontier_cell_sums(np.pad(known, 1), (0, 0), per, cy)
    front = _frontier_xy([sums], origin_xy, res, cx * cy)
    return front, _cell_centres(origin_xy, res, per, cx, cy)


class FrontierTiles:
    """The frontier of a map kept per map tile (``tile_columns``): :meth:`update` redoes
    only the tiles whose columns, or whose neighbours' columns, changed since the last call
    (:attr:`VoxelMap.tile_versions`), so a replanning step costs what the last step mapped;
    the first call goes over the whole map once."""

    def __init__(self, vmap, spacing_m: float) -> None:
        self.map = vmap
        self.res = float(vmap.resolution[0])
        self.per, self.cx, self.cy = _cell_grid(vmap.shape[:2], self.res, spacing_m)
        self._seen = np.full(vmap.tile_versions.shape, -1, np.int64)
        self._sums: dict[int, tuple] = {}

    def update(self) -> tuple[np.ndarray, np.ndarray]:
        """-> (frontier xy (F, 2) metres, cell centres (C, 2) metres), as
        :func:`frontier_candidates` of the map's known columns."""
        vmap = self.map
        versions = vmap.tile_versions
        changed = versions != self._seen
        near = changed.copy()  # a tile's frontier reads one column of each neighbour
        near[1:] |= changed[:-1]
        near[:-1] |= changed[1:]
        near[:, 1:] |= changed[:, :-1]
        near[:, :-1] |= changed[:, 1:]
        t = vmap.config.tile_columns
        nx, ny = vmap.shape[:2]
        for tx, ty in zip(*np.nonzero(near), strict=True):
            xa, ya = tx * t, ty * t
            xb, yb = min(xa + t, nx), min(ya + t, ny)
            # The tile with a one-column border, False beyond the map's edges.
            x0, y0 = max(xa - 1, 0), max(ya - 1, 0)
            part = vmap.known_columns(slice(x0, min(xb + 1, nx)), slice(y0, min(yb + 1, ny)))
            window = np.zeros((xb - xa + 2, yb - ya + 2), bool)
            wx, wy = x0 - xa + 1, y0 - ya + 1
            window[wx : wx + part.shape[0], wy : wy + part.shape[1]] = part
            self._sums[int(tx) * versions.shape[1] + int(ty)] = frontier_cell_sums(
                window, (xa, ya), self.per, self.cy
            )
        self._seen = versions
        lo, _ = vmap.bounds
        sums = [self._sums[k] for k in sorted(self._sums)]
        front = _frontier_xy(sums, lo[:2], self.res, self.cx * self.cy)
        return front, _cell_centres(lo[:2], self.res, self.per, self.cx, self.cy)


@register_planner
@dataclass(frozen=True)
class FrontierConfig(PlannerConfig):
    """Best-information frontier pose, weighed by travel time."""

    name: ClassVar[str] = "frontier"
    uses_map: ClassVar[bool] = True

    @classmethod
    def with_altitude(cls, altitude_m: float) -> dict:
        """The options that make this planner fly at ``altitude_m`` only (metres above the
        datum): the campaign protocol's hook (:mod:`semial.campaign.protocol`)."""
        return {"altitudes_m": (altitude_m,)}

    spacing_m: float = 15.0
    """Edge of the frontier cells (one candidate xy per cell), metres."""
    altitudes_m: tuple[float, ...] = (20.0, 30.0, 45.0)
    """Candidate flight heights above the datum, metres (clipped to the limits)."""
    travel_time_scale_s: float | None = None
    """Utility I / (1 + t / this); None: information alone (the reference's objective)."""
    min_candidates: int = 8
    """With fewer frontier candidate poses, the scene's cell centres are added."""
    max_candidates: int = 600
    """Most candidate poses scored per step (a seeded random subset beyond)."""
    max_attempts: int = 5
    """OMPL legs planned per step before the mission ends."""
    information: InformationConfig = field(default_factory=InformationConfig)
    """The information criterion."""

    def __post_init__(self) -> None:
        check_positive("spacing_m", self.spacing_m)
        check_altitudes(self.altitudes_m)
        if self.travel_time_scale_s is not None and not self.travel_time_scale_s > 0:
            raise PathPlanningError(
                f"travel_time_scale_s must be > 0 or None, got {self.travel_time_scale_s}"
            )
        if self.max_candidates < 1 or self.max_attempts < 1 or self.min_candidates < 0:
            raise PathPlanningError(
                "max_candidates and max_attempts must be >= 1 and min_candidates >= 0, got "
                f"{self.max_candidates}, {self.max_attempts}, {self.min_candidates}"
            )

    def build(self, ctx: PlanningContext) -> FrontierPlanner:
        return FrontierPlanner(self, ctx)


class FrontierPlanner(InformativePlanner):
    """Global frontier planner (see the module docstring); one per mission."""

    def __init__(self, config: FrontierConfig, ctx: PlanningContext) -> None:
        super().__init__(config, ctx)
        self._frontier: FrontierTiles | None = None

    def candidates(self, ctx: PlanningContext, rng: np.random.Generator) -> np.ndarray:
        """Candidate positions (M, 3) metres, frontier first."""
        cfg, vmap = self.config, ctx.map
        if self._frontier is None or self._frontier.map is not vmap:
            self._frontier = FrontierTiles(vmap, cfg.spacing_m)
        front, centres = self._frontier.update()
        w, h = ctx.size_m
        inside = (front[:, 0] >= 0) & (front[:, 0] <= w) & (front[:, 1] >= 0) & (front[:, 1] <= h)
        alts = np.array(sorted(set(cfg.altitudes_m)))
        xyz = lift_at_heights(ctx, front[inside], alts)
        if len(xyz) < cfg.min_candidates:
            c_in = (centres[:, 0] <= w) & (centres[:, 1] <= h)
            xyz = np.concatenate([xyz, lift_at_heights(ctx, centres[c_in], alts)])
        if len(xyz) > cfg.max_candidates:
            xyz = xyz[np.sort(rng.choice(len(xyz), cfg.max_candidates, replace=False))]
        return xyz

    def goals(
        self,
        ctx: PlanningContext,
        position: np.ndarray,
        budget_left_s: float,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """The candidates within the budget's straight-line reach, best utility first."""
        cfg, vmap = self.config, ctx.map
        self.record_view(ctx, position)
        self.model.refresh(vmap, self.memory)
        xyz = self.candidates(ctx, rng)
        dist = np.linalg.norm(xyz - position, axis=1)
        t = ctx.flight.leg_time(dist)
        xyz, t = xyz[t <= budget_left_s], t[t <= budget_left_s]
        if not len(xyz):
            return xyz
        score = self.model.score(self.model.views(vmap, xyz), self.memory)
        utility = score
        if cfg.travel_time_scale_s is not None:
            utility = score / (1.0 + t / cfg.travel_time_scale_s)
        order = np.argsort(-utility, kind="stable")
        return xyz[order]
