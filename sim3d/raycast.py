"""Ray casting split into blocks of the xy plane: Open3D ``RaycastingScene`` s over blocks
of triangles, each ray cast only against the blocks it passes through, nearest first.

Why. An Open3D scene cannot change its geometry: adding triangles rebuilds its whole BVH
(measured ~0.35-0.4 us per triangle on the 2-core machine, whatever the scene's size), and
a built scene holds ~80 B per triangle. Split into blocks, a change rebuilds only the
blocks it touches, a block is built when a ray first reaches it, and blocks no ray has
used for a while can be dropped again (``max_triangles``).

Exactness. A ray's hit distance is the smallest over the blocks it is cast against.
Embree tests a ray against a triangle the same way whatever else is in the scene, so as
long as the block holding the nearest triangle is among them, the answer is bit-identical
to that of one scene of all the triangles (the tests compare both). The one exception is a
ray running exactly along an edge two triangles share: the two distances differ in the
last bit and Embree returns whichever its traversal meets first, in one scene as in
blocks.

Routing. Blocks are the cells of a rectilinear xy grid (boundaries ``xb`` (nbx + 1,) and
``yb`` (nby + 1,) metres, ascending), each with a z range; the caller promises that every
triangle of a block lies within ``pad_m`` of its cell and z range (float32 vertices on
float64 boundaries do). A ray meets a block when it passes through the block's padded box
inside the grid's box; it enters that box at some distance, below which no triangle of the
block can be hit (:func:`sim3d.raycast_kernels.route`: short segments, most rays of a downward
view, take the at most 2 x 2 cells of their xy extent, longer ones walk the cells). Rays
of pinhole frames (``cast(rays, frame=(h, w))``) are first routed by 8 x 8 pixel blocks:
a block whose four corner rays' segments lie inside one cell has every ray's segment
there (:func:`sim3d.raycast_kernels.frame_cells`), so its rays skip the per-ray test (36-100 % of
a 400 x 400 nadir frame's rays on the 300 m town, measured with 77 m units of 4 x 4 tiles;
~3 ms of a ~25 ms cast).

Casting, nearest first. Each ray is first cast against the scene it enters first; a ray
whose hit lies no further than its next entry distance is done. The others are cast
against all their other scenes. Gathers and scatters are compiled; each scene and round
costs one Open3D call (~10 us).

Units: how many scenes. Every Open3D scene holds an Embree device, and each device takes
one of the process's ~1000 thread-local keys (a process with ~1000 scenes crashes in
Embree), and ~0.26 MB. So blocks are grouped into square units of ``unit`` x ``unit``
blocks. A unit is cast as one merged scene of its blocks until one of its blocks changes
(:meth:`BlockCaster.set_zrange`); from then on its changed blocks are cast on their own
(built when a ray reaches them), and so is every block of the unit that a ray meeting a
changed block crosses; rays that meet none of its changed blocks still use the old merged
scene while it exists, which is exact (they cannot reach the stale triangles). When more
than ``max_scenes`` scenes are held, the units changed longest ago are merged again
(rebuilt from their blocks when a ray next reaches them): where the vehicle works, tiles;
far behind it, merged units. (Merging a unit back after a fixed number of quiet updates
measured worse on the 900 m world: the lawnmower's next lane comes back to it.)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import open3d as o3d

from sim3d import raycast_kernels as kernels

__all__ = ["FRAME_STEP", "BlockCaster", "quad_triangles"]

FRAME_STEP = 8
"""Pixels per side of the blocks a frame's rays are routed in at once (see ``route``)."""

Loader = Callable[[int], tuple[np.ndarray, np.ndarray]]
"""block id -> (vertices (v, 3) float32 metres, triangles (m, 3) uint32) of that block."""


def quad_triangles(quads: int) -> np.ndarray:
    """Vertex indices (2 * quads, 3) uint32 of two triangles per quad of 4 vertices given
    corner by corner (0, 1, 2) and (0, 2, 3)."""
    base = (np.arange(quads, dtype=np.uint32) * 4)[:, None, None]
    return (base + np.array([[0, 1, 2], [0, 2, 3]], np.uint32)).reshape(-1, 3)


class BlockCaster:
    """Ray casting against the blocks of a rectilinear xy grid (see the module docstring).

    xb (nbx + 1,), yb (nby + 1,) ascending cell boundaries in metres; ``load(block)`` gives
    the geometry of block ``bx * nby + by`` when a ray first reaches it; its z range must be
    set first (:meth:`set_zrange`; all blocks start empty). ``unit`` blocks per unit side;
    ``max_scenes`` scenes held at most (units are merged back beyond), and a unit unchanged
    for ``merge_after`` calls of :meth:`set_zrange` is merged back (None: only beyond
    ``max_scenes``); ``max_triangles``
    bounds the triangles held (least recently used scenes are dropped after a cast; None:
    keep all); ``pad_m`` pads the blocks' boxes against rounding.
    """

    def __init__(
        self,
        xb: np.ndarray,
        yb: np.ndarray,
        load: Loader,
        unit: int = 1,
        max_scenes: int = 300,
        merge_after: int | None = None,
        max_triangles: int | None = None,
        pad_m: float = 1e-3,
    ) -> None:
        self.xb = np.ascontiguousarray(xb, np.float64)
        self.yb = np.ascontiguousarray(yb, np.float64)
        if (
            self.xb.ndim != 1
            or self.yb.ndim != 1
            or min(len(self.xb), len(self.yb)) < 2
            or np.any(np.diff(self.xb) <= 0)
            or np.any(np.diff(self.yb) <= 0)
        ):
            raise ValueError("block boundaries xb and yb must be ascending with >= 2 values each")
        if max_triangles is not None and max_triangles < 1:
            raise ValueError(f"max_triangles must be >= 1 or None, got {max_triangles}")
        if unit < 1 or max_scenes < 1:
            raise ValueError(f"unit and max_scenes must be >= 1, got {unit}, {max_scenes}")
        self.shape = nbx, nby = (len(self.xb) - 1, len(self.yb) - 1)
        self.nb = nbx * nby
        self.load = load
        self.unit, self.max_scenes, self.merge_after = int(unit), int(max_scenes), merge_after
        self.max_triangles = max_triangles
        self.pad_m = float(pad_m)
        self.zlo = np.full(self.nb, np.inf)
        self.zhi = np.full(self.nb, -np.inf)
        bx, by = np.divmod(np.arange(self.nb), nby)
        nuy = -(-nby // self.unit)
        self.num_units = -(-nbx // self.unit) * nuy
        self.block_unit = (bx // self.unit) * nuy + by // self.unit
        order = np.argsort(self.block_unit, kind="stable")
        starts = np.searchsorted(self.block_unit[order], np.arange(self.num_units + 1))
        self._unit_blocks = [order[a:b] for a, b in zip(starts[:-1], starts[1:], strict=True)]
        # The unit grid: rays are routed to units first, then to the blocks of split units.
        self.ux = np.r_[self.xb[: -1 : self.unit], self.xb[-1]]
        self.uy = np.r_[self.yb[: -1 : self.unit], self.yb[-1]]
        self.uzlo = np.full(self.num_units, np.inf)
        self.uzhi = np.full(self.num_units, -np.inf)
        self.stale = np.zeros(self.nb, bool)
        """Blocks changed since their unit's merged scene was built (cast on their own)."""
        self._was_lo = np.full(self.nb, np.inf)  # a stale block's z range when it was merged
        self._was_hi = np.full(self.nb, -np.inf)
        self._split = np.zeros(self.num_units, bool)  # units with changed blocks
        self._changed = np.zeros(self.num_units, np.int64)  # update counter at last change
        self._updates = 0
        # Scenes by holder: a block id (its own scene) or nb + unit id (a merged unit).
        self._scenes: dict[int, o3d.t.geometry.RaycastingScene] = {}
        self._triangles: dict[int, int] = {}
        self._used: dict[int, int] = {}  # cast counter at last use
        self._casts = 0
        self.builds = 0
        """Scenes built so far (a counter)."""
        self.rays_cast = 0
        """Rays given to :meth:`cast` so far (a counter)."""
        self.scene_casts = 0
        """Rays cast against a scene so far (a counter): over :attr:`rays_cast`, how often a
        ray was cast, ~1 where routing sends each ray to the scene it hits first."""

    @property
    def num_triangles(self) -> int:
        """Triangles held in built scenes now."""
        return sum(self._triangles.values())

    @property
    def num_scenes(self) -> int:
        """Scenes built now."""
        return len(self._scenes)

    def set_zrange(self, blocks: np.ndarray, zlo: np.ndarray, zhi: np.ndarray) -> None:
        """New z ranges (metres; zlo > zhi: empty) of ``blocks`` (k,) ids, i.e. their
        geometry changed: their own scenes are dropped and rebuilt from ``load`` when a ray
        next reaches them; their units' merged scenes no longer serve rays meeting them
        (a unit whose merged scene is not built, or whose blocks all changed, is simply
        rebuilt merged)."""
        blocks = np.asarray(blocks, np.int64).reshape(-1)
        # A merged scene keeps a stale block's old triangles: rays meeting its old or new
        # box must not use it, so a stale block's box covers both until its unit merges.
        fresh = blocks[~self.stale[blocks]]
        self._was_lo[fresh], self._was_hi[fresh] = self.zlo[fresh], self.zhi[fresh]
        self.zlo[blocks] = zlo
        self.zhi[blocks] = zhi
        self._updates += 1
        for unit in np.unique(self.block_unit[blocks]).tolist():
            members = self._unit_blocks[unit]
            self.uzlo[unit] = self.zlo[members].min()
            self.uzhi[unit] = self.zhi[members].max()
            mine = blocks[self.block_unit[blocks] == unit]
            whole = np.isin(members[self.zlo[members] <= self.zhi[members]], mine).all()
            if self.unit == 1 or whole or not (self._split[unit] or self.nb + unit in self._scenes):
                self._merge(unit)
                continue
            self._drop(mine)
            self.stale[mine] = True
            self._split[unit] = True
            self._changed[unit] = self._updates
        if self.merge_after is not None:
            old = self._split & (self._changed <= self._updates - self.merge_after)
            for unit in np.flatnonzero(old).tolist():
                self._merge(unit)

    def _merge(self, unit: int) -> None:
        """Cast ``unit`` as one scene again (rebuilt from its blocks when a ray reaches it)."""
        blocks = self._unit_blocks[unit]
        self._drop(np.r_[blocks, self.nb + unit])
        self.stale[blocks] = False
        self._split[unit] = False

    def build(self, blocks: np.ndarray) -> None:
        """Build now the scenes that a ray meeting ``blocks`` (k,) ids would be cast
        against (merged units, or the blocks of split units)."""
        blocks = np.asarray(blocks, np.int64).reshape(-1)
        blocks = blocks[self.zlo[blocks] <= self.zhi[blocks]]
        units = self.block_unit[blocks]
        own = self._split[units]
        for h in np.unique(np.r_[blocks[own], self.nb + units[~own]]).tolist():
            if h not in self._scenes:
                self._build(h)

    def _blocks_of(self, holder: int) -> list[int]:
        if holder < self.nb:
            return [holder]
        blocks = self._unit_blocks[holder - self.nb]
        return blocks[self.zlo[blocks] <= self.zhi[blocks]].tolist()

    def _build(self, holder: int) -> o3d.t.geometry.RaycastingScene:
        scene = o3d.t.geometry.RaycastingScene()
        count = 0
        for b in self._blocks_of(holder):
            vertices, triangles = self.load(b)
            scene.add_triangles(
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(vertices, np.float32)),
                o3d.core.Tensor.from_numpy(np.ascontiguousarray(triangles, np.uint32)),
            )
            count += len(triangles)
        scene.cast_rays(o3d.core.Tensor(np.zeros((1, 6), np.float32)))  # builds the BVH now
        if holder >= self.nb:  # a fresh merged scene: nothing stale, no block scenes needed
            blocks = self._unit_blocks[holder - self.nb]
            self._drop(blocks)
            self.stale[blocks] = False
            self._split[holder - self.nb] = False
        self._scenes[holder] = scene
        self._triangles[holder] = count
        self._used[holder] = self._casts
        self.builds += 1
        return scene

    def _drop(self, holders: np.ndarray) -> None:
        for h in np.asarray(holders, np.int64).reshape(-1).tolist():
            if self._scenes.pop(h, None) is not None:
                del self._triangles[h], self._used[h]

    def route(
        self,
        rays: np.ndarray,
        units: bool = False,
        zlo=None,
        zhi=None,
        frame: tuple[int, int] | None = None,
    ):
        """rays (n, 6) float32 -> (ray_start (n + 1,) int64, ids (pairs,) int64, entry
        distances (pairs,) float64): ray i meets blocks (``units``: units) ids[ray_start[i]:
        ray_start[i + 1]]; ``zlo``, ``zhi`` replace the z ranges (e.g. to leave some out).
        ``frame`` (h, w): the rays are pinhole frames of h x w pixels, row-major; blocks of
        pixels inside one cell are then routed at once (:func:`sim3d.raycast_kernels.frame_cells`;
        a ray's only pair may get entry distance 0)."""
        rays = np.ascontiguousarray(rays, np.float32).reshape(-1, 6)
        xb, yb = (self.ux, self.uy) if units else (self.xb, self.yb)
        if zlo is None:
            zlo, zhi = (self.uzlo, self.uzhi) if units else (self.zlo, self.zhi)
        if frame is None:
            inside = np.full(len(rays), -1, np.int64)
        else:
            h, w = frame
            inside = kernels.frame_cells(rays, h, w, FRAME_STEP, xb, yb, zlo, zhi, self.pad_m)
        cap = 2 * len(rays) + 64
        while True:
            ids, entry = np.empty(cap, np.int64), np.empty(cap)
            ray_start = np.empty(len(rays) + 1, np.int64)
            m = kernels.route(rays, xb, yb, zlo, zhi, self.pad_m, inside, ids, entry, ray_start)
            if m >= 0:
                return ray_start, ids[:m], entry[:m]
            cap *= 4  # long oblique rays cross many blocks

    def cast(self, rays: np.ndarray, frame: tuple[int, int] | None = None) -> np.ndarray:
        """rays (n, 6) float32 (origin, direction) -> hit distances t (n,) float32 in
        direction units, inf where a ray meets nothing. ``frame`` (h, w): the rays are
        pinhole frames of h x w pixels, row-major (e.g. :func:`sim3d.render.pinhole_rays`),
        which makes routing cheaper; the hits are the same."""
        rays = np.ascontiguousarray(rays, np.float32).reshape(-1, 6)
        n = len(rays)
        self.rays_cast += n
        t = np.full(n, np.inf, np.float32)
        # Room for this cast's new scenes: merge the units changed longest ago first.
        while len(self._scenes) > 0.75 * self.max_scenes and self._split.any():
            units = np.flatnonzero(self._split)
            self._merge(int(units[np.argmin(self._changed[units])]))
        ray_start, units, entry = self.route(rays, units=True, frame=frame)
        # Rays meeting split units: which of their blocks, and the holders of those.
        sub = np.flatnonzero(kernels.meets(ray_start, units, self._split))
        sub_of_ray = np.full(n, -1, np.int64)
        sub_of_ray[sub] = np.arange(len(sub))
        in_split = self._split[self.block_unit]
        merged = np.zeros(self.num_units, bool)  # units whose merged scene is built
        merged[[h - self.nb for h in self._scenes if h >= self.nb]] = True
        old = self.stale & merged[self.block_unit]
        b_start, b_ids, b_entry = self.route(
            kernels.gather(rays, sub),
            zlo=np.where(
                in_split, np.where(old, np.minimum(self.zlo, self._was_lo), self.zlo), np.inf
            ),
            zhi=np.where(
                in_split, np.where(old, np.maximum(self.zhi, self._was_hi), self.zhi), -np.inf
            ),
        )
        ray_start, holder, entry, pair_ray, first, second = kernels.holders(
            ray_start,
            units,
            entry,
            self._split,
            sub_of_ray,
            b_start,
            b_ids,
            b_entry,
            self.block_unit,
            self.nb,
            merged,
            self.stale,
        )
        self._casts += 1
        self._cast_pairs(rays, t, first[first >= 0], holder, pair_ray)
        rest = kernels.rest(first, second, t, ray_start, entry)
        self._cast_pairs(rays, t, rest, holder, pair_ray)
        self._trim()
        return t

    def _cast_pairs(self, rays, t, pairs, holder, pair_ray) -> None:
        """Cast the rays of ``pairs`` (k,) against their holders' scenes, keeping the nearer
        hits in ``t``."""
        starts, order = kernels.group(holder[pairs], self.nb + self.num_units)
        sel = pair_ray[pairs][order]
        self.scene_casts += len(sel)
        whole = len(sel) == len(rays) and np.count_nonzero(np.diff(starts)) == 1
        sub = rays if whole else kernels.gather(rays, sel)  # one scene, every ray: no gather
        hit = np.empty(len(sel), np.float32)
        for h in np.flatnonzero(np.diff(starts)).tolist():
            scene = self._scenes.get(h)
            if scene is None:
                self._make_room()
                scene = self._build(h)
            self._used[h] = self._casts
            a, b = starts[h], starts[h + 1]
            part = o3d.core.Tensor.from_numpy(sub[a:b])
            hit[a:b] = scene.cast_rays(part)["t_hit"].numpy()
        if whole:
            np.minimum(t, hit, out=t)
        else:
            kernels.scatter_min(t, sel, hit)

    def _make_room(self) -> None:
        """Before a build: with ``max_scenes`` held, drop the least recently used scene
        (one a ray of this cast may need again is rebuilt then), so a process never holds
        more scenes than the callers' caps."""
        if len(self._scenes) >= self.max_scenes:
            self._drop([min(self._used, key=self._used.__getitem__)])

    def _trim(self) -> None:
        """Merge back the units changed longest ago while more than ``max_scenes`` scenes
        are held, then drop the least recently used scenes while more than ``max_scenes``
        or ``max_triangles`` are held. Scenes of the last cast stay."""
        while len(self._scenes) > self.max_scenes and self._split.any():
            units = np.flatnonzero(self._split)
            self._merge(int(units[np.argmin(self._changed[units])]))
        cap = np.inf if self.max_triangles is None else self.max_triangles
        for h in sorted(self._used, key=self._used.__getitem__):
            if len(self._scenes) <= self.max_scenes and self.num_triangles <= cap:
                break
            if self._used[h] == self._casts:
                break
            self._drop([h])
