"""The map's own surface estimate, ray cast with Open3D: visibility and map rendering.

Surface. A 2.5D height field over the map's (nx, ny) columns: each observed column is a
flat top at the centre height of its top observed voxel, each unobserved column a flat
top at the prior ground height ``VoxelMapConfig.prior_ground_z``; vertical walls join
neighbouring columns of different heights, so the surface is watertight and a ray meets
the top face of exactly the column below it. Runs of equal height along x are merged into
one quad and equal runs of consecutive rows into one rectangle, walls along y (and x)
likewise, and a tile of equal heights is one quad: flat ground, roofs and unexplored space
cost a few triangles. For aerial views this is the cheapest correct choice: on the
benchmark's 300 m x 300 m town at 0.3 m, fully mapped, it has 0.29 M quads (0.1 M tops,
0.19 M walls; 0.59 M triangles) where a 2-triangles-per-column grid has 2 M triangles
(Open3D's BVH build costs ~0.35-0.7 us per triangle here).

Keeping it current. The columns are cut into square tiles (``tile_columns``), and the
tiles are ray cast in blocks (:class:`sim3d.raycast.BlockCaster`): a ray is cast only
against the tiles it passes through (their boxes: the tile's columns and the z range of
its heights and of its western and southern neighbours' edge columns), nearest first, and
its hit is bit-identical to that of one scene of all tiles (the tests and
``benchmarks/bench_scale.py`` compare both). Fusion bumps the versions of the tiles whose
columns' tops rose (:attr:`VoxelMap.tile_versions`, about 12 tiles for a 30 m frame of
new ground); the next query takes them in (:meth:`Surface.update`): each is re-meshed and
its own Open3D scene built when a ray next reaches it. Unchanged tiles are cast in merged
scenes of ``UNIT_TILES`` x ``UNIT_TILES`` tiles (a process can hold only ~1000 Open3D
scenes; a 900 m map has 2209 tiles), which rays meeting no changed tile keep using. So a
mission step pays for the tiles it changed, not for the map: one scene of all tiles,
rebuilt whole by Open3D whenever geometry is added, cost a rebuild of the whole map per
step (``benchmarks/bench_scale.py`` measures both on a 300 m town and a 900 m world).

Hits -> voxels. A hit point is pushed a hundredth of a voxel further along its ray, into
the solid below the surface. At or above the column's top voxel it is that voxel; on a
wall it is the voxel at the hit point if that voxel is observed (oblique views see walls),
otherwise unknown. A ray hitting an unobserved column or an unobserved wall voxel ends in
unknown space (planners give it the exploration bonus ``c_u``); a ray leaving the map's
bounds misses (id -1, not unknown). One compiled pass over the rays does this
(:func:`semial.mapping.kernels.hits_to_ids`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from semial.mapping import kernels
from semial.mapping.threads import one_torch_thread
from sim3d.camera import Intrinsics
from sim3d.raycast import BlockCaster, quad_triangles
from sim3d.render import pinhole_rays

__all__ = [
    "MAX_SCENES",
    "MERGE_AFTER",
    "UNIT_TILES",
    "MapRender",
    "Surface",
    "Visibility",
    "heightfield_quads",
]

UNIT_TILES = 8
"""Tiles per side of a merged scene (see :mod:`sim3d.raycast`): 8 x 8 tiles of 64 columns
at 0.3 m are 154 m squares, 36 of them over a 900 m map. Against 4 x 4 units (A/B runs of
``benchmarks/bench_mapping.py`` and ``bench_scale.py``, docs/results/scale/README.md) the
pseudo-label render is ~18 % faster on a 300 m town and the median update no slower,
since fewer rays cross a unit's edge; the price is a slower worst update, when a unit
that fusion changed is merged again (four times the triangles)."""
MERGE_AFTER = 2
"""Updates after which a unit that fusion no longer changes is cast merged again: tiles cast
on their own cost rays about twice as much as merged scenes, and a unit is rebuilt once."""
MAX_SCENES = 400
"""Scenes a map's surface holds at most (with the world renderer's 150, well under the
~1000 a process can hold)."""


@dataclass(frozen=True, eq=False)
class Visibility:
    """Ray casts of P poses.

    voxel_ids (P, h*w) int64: per ray the id of the observed voxel it ends in, -1 if it
    ended in unknown space or missed; unknown (P,) int64: rays ending in unknown space
    (float64, their summed weights, where :meth:`Surface.visible` was given weights);
    missed (P,) int64: rays leaving the map without hitting its surface.
    """

    voxel_ids: np.ndarray
    unknown: np.ndarray
    missed: np.ndarray

    def unique_ids(self, p: int) -> np.ndarray:
        """Distinct observed voxel ids seen from pose ``p``."""
        ids = self.voxel_ids[p]
        return np.unique(ids[ids >= 0])


@dataclass(frozen=True, eq=False)
class MapRender:
    """The map seen from one camera.

    labels (H, W) uint8 argmax class, 255 where unobserved; probs (H, W, K) float32 class
    probabilities, all 0 where unobserved; uncertainty (H, W) float32 running-mean model
    uncertainty, NaN where unobserved; observed (H, W) bool; depth (H, W) float32 z-depth of
    the map surface in metres, NaN where the ray missed; voxel_ids (H, W) int64, -1 where
    unobserved.
    """

    labels: np.ndarray
    probs: np.ndarray
    uncertainty: np.ndarray
    observed: np.ndarray
    depth: np.ndarray
    voxel_ids: np.ndarray


def heightfield_quads(
    heights: np.ndarray,
    west: np.ndarray | None,
    south: np.ndarray | None,
    corner: tuple[float, float],
    res: float,
) -> np.ndarray:
    """Mesh one tile of a column height field as quads.

    heights (a, b) float32 metres of columns (x index, y index); west (b,) heights of the
    columns just west of the tile and south (a,) just south (None at the map's edge: no
    wall there); corner (x, y) metres of the tile's south-west corner; res column edge in
    metres -> quads (q, 4, 3) float32 corner points, counter-clockwise or wall order.
    """
    a, b = heights.shape
    x0, y0 = corner
    parts = []
    if np.all(heights == heights.flat[0]):
        z = heights.flat[0]
        xa, xb, ya, yb = x0, x0 + a * res, y0, y0 + b * res
        parts.append(np.array([[[xa, ya, z], [xb, ya, z], [xb, yb, z], [xa, yb, z]]], np.float32))
    else:
        ht = np.ascontiguousarray(heights.T)  # (b, a): x fastest
        start = np.ones((b, a), bool)
        start[:, 1:] = ht[:, 1:] != ht[:, :-1]
        s = np.flatnonzero(start)
        e = np.r_[s[1:], a * b] - 1
        j0, j1, i0, i1, z = _stack_runs(s // a, s % a, e % a + 1, ht.ravel()[s])
        xa, xb = x0 + i0 * res, x0 + i1 * res
        ya, yb = y0 + j0 * res, y0 + j1 * res
        parts.append(_quads(xa, ya, z, xb, ya, z, xb, yb, z, xa, yb, z))
    # Walls on x edges (between column i-1 and i), runs along y.
    left = np.empty_like(heights)
    left[1:] = heights[:-1]
    left[0] = heights[0] if west is None else west
    parts.append(_walls(left, heights, x0, y0, res, along_y=True))
    below = np.empty_like(heights)
    below[:, 1:] = heights[:, :-1]
    below[:, 0] = heights[:, 0] if south is None else south
    parts.append(_walls(below.T, heights.T, y0, x0, res, along_y=False))
    return np.concatenate(parts)


def _stack_runs(j, i0, i1, z):
    """Runs of equal height along x (row j, columns i0..i1 - 1, height z; (r,) each) ->
    rectangles (j0, j1, i0, i1, z): runs with the same columns and height in consecutive
    rows merged. A roof or a flat road is then a few quads instead of one per row: ~40 %
    fewer top quads on a mapped town, and every triangle costs BVH build time."""
    order = np.lexsort((j, z, i1, i0))
    j, i0, i1, z = j[order], i0[order], i1[order], z[order]
    stacked = np.zeros(len(j), bool)
    stacked[1:] = (i0[1:] == i0[:-1]) & (i1[1:] == i1[:-1]) & (z[1:] == z[:-1])
    stacked[1:] &= j[1:] == j[:-1] + 1
    first = np.flatnonzero(~stacked)
    last = np.r_[first[1:], len(j)] - 1
    return j[first], j[last] + 1, i0[first], i1[first], z[first]


def _walls(lo_side, hi_side, e0, r0, res, along_y):
    """Walls between ``lo_side`` and ``hi_side`` (n_edges, n_run) heights; edge k lies at
    e0 + k * res, the run axis starts at r0."""
    diff = lo_side != hi_side
    if not np.any(diff):
        return np.empty((0, 4, 3), np.float32)
    n_run = diff.shape[1]
    start = diff.copy()
    start[:, 1:] &= (
        ~diff[:, :-1] | (lo_side[:, 1:] != lo_side[:, :-1]) | (hi_side[:, 1:] != hi_side[:, :-1])
    )
    pos = np.flatnonzero(diff)
    is_start = start.ravel()[pos]
    s = pos[is_start]
    e = pos[np.r_[np.flatnonzero(is_start)[1:] - 1, len(pos) - 1]]
    k, r_a, r_b = s // n_run, s % n_run, e % n_run + 1
    za = np.minimum(lo_side.ravel()[s], hi_side.ravel()[s])
    zb = np.maximum(lo_side.ravel()[s], hi_side.ravel()[s])
    edge = e0 + k * res
    ra, rb = r0 + r_a * res, r0 + r_b * res
    if along_y:
        return _quads(edge, ra, za, edge, rb, za, edge, rb, zb, edge, ra, zb)
    return _quads(ra, edge, za, rb, edge, za, rb, edge, zb, ra, edge, zb)


def _quads(*coords):
    q = np.empty((len(coords[2]), 4, 3), np.float32)
    for n, c in enumerate(coords):
        q[:, n // 3, n % 3] = c
    return q


class Surface:
    """The 2.5D surface of a :class:`VoxelMap`, one ray-casting scene per tile, kept
    current from the map's tile versions."""

    def __init__(self, vmap) -> None:
        self.map = vmap
        self.tile = int(vmap.config.tile_columns)
        nx, ny = vmap.shape[:2]
        t, res = self.tile, float(vmap.res[0])
        ox, oy = vmap.origin[:2]
        self.caster = BlockCaster(
            ox + np.r_[np.arange(0, nx, t), nx] * res,
            oy + np.r_[np.arange(0, ny, t), ny] * res,
            self.mesh_tile,
            unit=UNIT_TILES,
            max_scenes=MAX_SCENES,
            merge_after=MERGE_AFTER,
        )
        """The tiles' ray caster (built tiles, triangles held, builds so far)."""
        self.tiles_shape = self.caster.shape
        self._seen = np.full(self.tiles_shape, -1, np.int64)  # tile versions taken in
        self._quads: dict[int, np.ndarray] = {}  # meshes of tiles, kept for merged rebuilds
        self._tris = np.zeros((0, 3), np.uint32)

    @property
    def num_triangles(self) -> int:
        """Triangles in the tiles built now."""
        return self.caster.num_triangles

    def update(self, build: bool = False) -> int:
        """Take in the map's changes since the last call: tiles whose version moved get new
        z ranges and lose their scenes, rebuilt when a ray next reaches them (``build``:
        now) -> the number of tiles changed."""
        versions = self.map.tile_versions
        changed = np.flatnonzero(versions.ravel() != self._seen.ravel())
        if len(changed):
            for tile in changed.tolist():
                self._quads.pop(tile, None)
            self.caster.set_zrange(changed, *self._zranges(changed))
            self._seen.ravel()[changed] = versions.ravel()[changed]
            if build:
                self.caster.build(changed)
        return len(changed)

    def _window(self, tile: int) -> tuple[int, int, int, int]:
        """Column range (xa, xb, ya, yb) of the flat tile id ``tile``."""
        tx, ty = divmod(int(tile), self.tiles_shape[1])
        nx, ny = self.map.shape[:2]
        xa, ya = tx * self.tile, ty * self.tile
        return xa, min(xa + self.tile, nx), ya, min(ya + self.tile, ny)

    def _zranges(self, tiles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """z ranges (k,), (k,) float64 metres of the meshes of ``tiles`` (k,): their heights
        and those of the column west and the row south of them (the walls they hold)."""
        zlo = np.empty(len(tiles))
        zhi = np.empty(len(tiles))
        for k, tile in enumerate(tiles.tolist()):
            xa, xb, ya, yb = self._window(tile)
            h = self.map.surface_heights(slice(max(xa - 1, 0), xb), slice(max(ya - 1, 0), yb))
            zlo[k], zhi[k] = h.min(), h.max()
        return zlo, zhi

    def mesh_tile(self, tile: int) -> tuple[np.ndarray, np.ndarray]:
        """The mesh of the flat tile id ``tile``: (vertices (4 q, 3) float32, triangles
        (2 q, 3) uint32) of its q quads (:func:`heightfield_quads`)."""
        quads = self._quads.get(tile)
        if quads is None:
            vmap = self.map
            xa, xb, ya, yb = self._window(tile)
            res = float(vmap.res[0])
            ox, oy = vmap.origin[:2]
            h = vmap.surface_heights(slice(max(xa - 1, 0), xb), slice(max(ya - 1, 0), yb))
            hx, hy = int(xa > 0), int(ya > 0)
            west = h[0, hy:] if hx else None
            south = h[hx:, 0] if hy else None
            corner = (ox + xa * res, oy + ya * res)
            quads = heightfield_quads(h[hx:, hy:], west, south, corner, res)
            self._quads[tile] = quads
        return quads.reshape(-1, 3), self._triangles(len(quads))

    def _triangles(self, quads: int) -> np.ndarray:
        """Vertex indices (2 * quads, 3) uint32 of two triangles per quad of 4 vertices,
        from a table kept between builds (it only ever grows)."""
        if len(self._tris) < 2 * quads:
            self._tris = quad_triangles(max(quads, len(self._tris)))
        return self._tris[: 2 * quads]

    # --- casting --------------------------------------------------------------------------
    def cast(
        self, poses: np.ndarray, intrinsics: Intrinsics
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """poses (P, 4, 4) -> (voxel ids (P, n) int64, unknown (P, n) bool, z-depth (P, n)
        float32 with inf for misses), n = h * w rays of ``intrinsics``, one cast call."""
        return self._cast(poses, intrinsics)[1:]

    def _cast(self, poses: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, ...]:
        """:meth:`cast` with the rays (P, n, 6) float32 first."""
        poses = np.asarray(poses, np.float64)
        if poses.ndim == 2:
            poses = poses[None]
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or not np.all(np.isfinite(poses)):
            raise ValueError(
                f"poses must be finite (P, 4, 4) T_world_cam matrices, got shape {poses.shape}"
            )
        rays = pinhole_rays(poses, intrinsics)
        count, n = rays.shape[:2]
        self.update()
        frame = (intrinsics.height, intrinsics.width)
        t = self.caster.cast(rays.reshape(-1, 6), frame).reshape(count, n)
        ids = self._hits_to_ids(rays.reshape(-1, 6), t.reshape(-1)).reshape(count, n)
        unknown = (ids < 0) & np.isfinite(t)
        return rays, ids, unknown, t

    def _hits_to_ids(self, rays: np.ndarray, t: np.ndarray) -> np.ndarray:
        """rays (n, 6), hit distances t (n,) (inf = miss) -> voxel ids (n,) int64, -1 for
        misses and hits in unknown space."""
        vmap = self.map
        index = vmap.index
        return kernels.hits_to_ids(
            np.ascontiguousarray(rays, np.float32),
            np.ascontiguousarray(t, np.float32),
            vmap.origin.astype(np.float32),
            (1.0 / vmap.res).astype(np.float32),
            np.float32(0.01 * vmap.res.min()),
            np.asarray(vmap.shape, np.int64),
            vmap.layers.columns,
            index.table,
            index.bits,
            index.keys,
            vmap.layers.hits,
        )

    def visible(
        self,
        poses: np.ndarray,
        intrinsics: Intrinsics,
        unknown_weight: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> Visibility:
        """Voxels seen from P poses (P, 4, 4) at the rays of ``intrinsics``, one cast.

        ``unknown_weight``: xy (n, 2) metres -> (n,) weights; each ray ending in unknown
        space then counts its weight at its end point (``Visibility.unknown`` float64)
        instead of 1."""
        rays, ids, unknown, t = self._cast(poses, intrinsics)
        missed = (~np.isfinite(t)).sum(1)
        if unknown_weight is None:
            return Visibility(ids, unknown.sum(1), missed)
        p, r = np.nonzero(unknown)
        ends = rays[p, r, :2] + t[p, r, None] * rays[p, r, 3:5]
        weights = np.bincount(p, np.asarray(unknown_weight(ends), np.float64), len(ids))
        return Visibility(ids, weights, missed)

    def render(self, pose: np.ndarray, intrinsics: Intrinsics) -> MapRender:
        """The map from ``pose`` (4, 4) at the full resolution of ``intrinsics``."""
        ids, _, t = self.cast(pose, intrinsics)
        vmap = self.map
        hw = (intrinsics.height, intrinsics.width)
        ids = ids.reshape(-1)
        sel = np.maximum(ids, 0)
        with one_torch_thread():  # torch's vectorised exp: ~3x numpy's float32 exp here
            log_probs = torch.from_numpy(vmap.layers.log_probs)
            probs = log_probs.index_select(0, torch.from_numpy(sel)).exp_().numpy()
        labels, uncertainty, depth = kernels.render_layers(
            ids, t.reshape(-1), vmap.layers.labels, vmap.layers.uncertainty, probs
        )
        ids = ids.reshape(hw)
        labels, uncertainty, depth = (a.reshape(hw) for a in (labels, uncertainty, depth))
        probs = probs.reshape(*hw, -1)
        observed = ids >= 0
        return MapRender(labels, probs, uncertainty, observed, depth, ids)
