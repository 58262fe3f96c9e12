"""VoxelMap: sparse semantic voxel map of a bounded 3D region, and the fusion of one frame.

Storage. Voxels are allocated only where depth pixels land, so memory follows the observed
surface, not the volume. A voxel's integer coordinates (ix, iy, iz) in the grid of
(nx, ny, nz) voxels become one int64 key ``(ix * ny + iy) * nz + iz``; an
open-addressing hash (:class:`~semial.mapping.index.VoxelIndex`) maps keys to dense int32
voxel ids 0..n-1 in order of first observation, and every layer is a plain numpy array
indexed by id (ids never change, so planners may keep them):

- ``log_probs`` (n, K) float32: class belief in log space, normalised across classes;
- ``uncertainty`` (n,) float32: maximum-likelihood (running mean) model uncertainty;
- ``hits`` (n,) uint32: depth pixels fused into the voxel; known <=> hits > 0;
- ``train_counts`` (n,) float32: how often the voxel appeared in human-labelled pixels;
- fixed human classes (n,) uint8 (``HUMAN_NONE`` = none): a human's answer for the voxel
  (one-click labels, :mod:`semial.labelling.clicks`); fusion and :meth:`VoxelMap.recompute`
  never change it (the belief stays the model's).

Sparse layers put the class axis last, like probabilities (H, W, K) everywhere else.
Per column (nx, ny) the map also keeps the top observed voxel (its z index and id): the
2.5D surface that :mod:`semial.mapping.surface` ray casts, and ``known_columns()``; and the
lowest observed z index, so that a ray hitting a wall below it needs no hash lookup.

What changed where. The columns are cut into square tiles of ``tile_columns``; per tile the
map keeps the number of the last fusion that raised a column top the tile's surface
involves (:attr:`VoxelMap.tile_versions`), so that the surface and the planners redo only
the tiles that changed since they last looked. It also keeps the number of observed voxels
and the exact (fixed-point) sum of their uncertainties, so their mean costs nothing.

Why not Open3D's ``core.HashMap`` or ``VoxelBlockGrid``: when this index was chosen,
HashMap's ``find`` and ``activate`` of a frame's keys took over ten times as long as this
compiled probing (numba) and about six times the memory per entry
(``benchmarks/bench_mapping.py`` times the index on the machine at hand). VoxelBlockGrid
allocates dense 8^3 (or 16^3) blocks, but an aerial surface fills about one z layer of a
block, so most of each block would be empty (about 8x the memory).

Fusion of one frame aggregates all pixels of one voxel before it touches the map, in two
compiled passes (:mod:`semial.mapping.kernels`): the first back-projects the valid pixels,
finds each one's voxel in a small per-frame hash (neighbouring pixels mostly share one)
and multiplies up per voxel the clipped class probabilities, pixel count, uncertainty and
training pixels, and checks the inputs; only then does the second insert the frame's
voxels into the map's index and update their layers, so a frame that fails a check
changes nothing. The belief update itself runs vectorised in torch. Every pixel counts
(the reference counted a voxel once per frame however many pixels hit it).

Belief update (multi-class occupancy-grid style; the belief is stored in log space):
measurement probabilities are clipped to [prob_min, prob_max]; log L_k += sum over the
voxel's pixels of log p_k; log L is normalised (so the probabilities sum to 1), floored at
log(belief_min) so the map can still change its mind, and normalised again. It is computed
as prior times the product of the pixels' probabilities, which is the same rule with one
exp and one log per voxel and class instead of a log per pixel and class.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np
import torch

from semial.mapping import kernels
from semial.mapping.index import VoxelIndex
from semial.mapping.threads import one_torch_thread
from sim3d.camera import Intrinsics, ray_directions
from sim3d.errors import UserError

__all__ = ["FuseStats", "MapError", "VoxelMap", "VoxelMapConfig", "backproject"]

_NO_MASK = np.zeros(0, bool)
"""Stands for "no training mask" in the fusion kernel (one compiled signature)."""


class MapError(UserError, ValueError):
    """Inputs to a voxel map are not usable; the message says what to change."""


def backproject(
    depth: np.ndarray, pose: np.ndarray, intrinsics: Intrinsics
) -> tuple[np.ndarray, np.ndarray]:
    """Valid depth pixels -> world points.

    depth (H, W) float32 z-depth metres (NaN, inf or <= 0 = invalid pixel), pose (4, 4)
    T_world_cam -> (points (n, 3) float32 scene metres, pixel indices (n,) int64 into the
    flattened image).
    """
    flat = depth.reshape(-1)
    with np.errstate(invalid="ignore"):
        pix = np.flatnonzero(np.isfinite(flat) & (flat > 0))
    d = ray_directions(intrinsics).reshape(-1, 3)[pix]
    z = flat[pix].astype(np.float32, copy=False)
    r = np.asarray(pose, np.float64)
    rot, t = r[:3, :3].astype(np.float32), r[:3, 3]
    u, v = d[:, 0] * z, d[:, 1] * z
    points = np.empty((len(pix), 3), np.float32)
    for a in range(3):
        points[:, a] = rot[a, 0] * u + rot[a, 1] * v + rot[a, 2] * z + np.float32(t[a])
    return points, pix


@dataclass(frozen=True)
class FuseStats:
    """What one :meth:`VoxelMap.fuse` call did."""

    pixels: int
    """Valid depth pixels fused."""
    outside: int
    """Valid depth pixels dropped because they fell outside the map's bounds."""
    voxels: int
    """Distinct voxels updated."""
    new_voxels: int
    """Voxels allocated by this frame."""


@dataclass(frozen=True)
class VoxelMapConfig:
    """Resolution and update rules of a :class:`VoxelMap`; bounds and classes go to build()."""

    resolution_xy: float = 0.3
    """Horizontal voxel edge, metres."""
    resolution_z: float = 0.3
    """Vertical voxel edge, metres."""
    prob_min: float = 0.05
    """Measurement probabilities are clipped to at least this before the log update."""
    prob_max: float = 0.95
    """... and to at most this, bounding the evidence of one pixel."""
    belief_min: float = 1e-3
    """Floor of a voxel's class probability, so that the belief can still change; >= 1e-12."""
    sum_tolerance: float = 1e-3
    """Largest accepted |sum_k p_k - 1| of a valid pixel's class probabilities."""
    prior_ground_z: float = 0.0
    """Height (metres, scene frame) of the prior surface assumed in unobserved columns."""
    tile_columns: int = 64
    """Edge of the surface tiles, in columns: one ray-casting scene each, rebuilt only when
    fusion changed it (see :mod:`semial.mapping.surface`)."""
    initial_capacity: int = 1 << 16
    """Voxels allocated up front; storage doubles when full."""

    def __post_init__(self) -> None:
        if not (self.resolution_xy > 0 and self.resolution_z > 0):
            raise MapError(
                f"resolutions must be positive metres, got xy={self.resolution_xy}, "
                f"z={self.resolution_z}"
            )
        if not 0 < self.prob_min < self.prob_max <= 1:
            raise MapError(
                f"need 0 < prob_min < prob_max <= 1, got {self.prob_min}, {self.prob_max}"
            )
        if not 1e-12 <= self.belief_min < 1:
            raise MapError(
                f"belief_min must lie in [1e-12, 1), got {self.belief_min} (the fusion's float32 "
                "likelihoods resolve class probabilities down to about 1e-24 = 1e-12 squared)"
            )
        if self.tile_columns < 4:
            raise MapError(f"tile_columns must be at least 4, got {self.tile_columns}")

    def build(self, bounds_min: np.ndarray, bounds_max: np.ndarray, num_classes: int) -> VoxelMap:
        """An empty map over [bounds_min, bounds_max] (3,) metres with ``num_classes``."""
        return VoxelMap(self, bounds_min, bounds_max, num_classes)

    def to_dict(self) -> dict:
        return asdict(self)


class MapLayers(NamedTuple):
    """The raw layer buffers of a :class:`VoxelMap` (see :attr:`VoxelMap.layers`); voxel
    ``i``'s values are row ``i``."""

    columns: np.ndarray
    """(nx * ny, 3) int32 per map column: top voxel, fields of :mod:`semial.mapping.kernels`."""
    hits: np.ndarray
    """(capacity,) uint32 observations of each voxel."""
    log_probs: np.ndarray
    """(capacity, K) float32 log class belief."""
    labels: np.ndarray
    """(capacity,) uint8 most likely class."""
    uncertainty: np.ndarray
    """(capacity,) float32 fused model uncertainty."""


class VoxelMap:
    """Sparse semantic voxel map; see the module docstring for layers and update rules."""

    HUMAN_NONE = 255
    """Fixed human class of a voxel that no human answered for."""

    def __init__(
        self,
        config: VoxelMapConfig,
        bounds_min: np.ndarray,
        bounds_max: np.ndarray,
        num_classes: int,
    ) -> None:
        lo = np.asarray(bounds_min, np.float64).reshape(-1)
        hi = np.asarray(bounds_max, np.float64).reshape(-1)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([lo, hi])):
            raise MapError(f"bounds must be finite (3,) metres, got {lo} and {hi}")
        if np.any(hi <= lo):
            raise MapError(f"bounds_max {hi} must exceed bounds_min {lo} on every axis")
        if not 1 <= int(num_classes) < 255:
            raise MapError(f"num_classes must lie in 1..254, got {num_classes}")
        self.config = config
        self.num_classes = int(num_classes)
        self.res = np.array(
            [config.resolution_xy, config.resolution_xy, config.resolution_z], np.float64
        )
        self.shape = tuple(int(n) for n in np.ceil((hi - lo) / self.res - 1e-9))
        self.origin = lo
        self._requested_max = hi
        nx, ny, _ = self.shape
        self.index = VoxelIndex(config.initial_capacity)
        cap = len(self.index.keys)
        self._log_probs = np.empty((cap, self.num_classes), np.float32)
        self._uncertainty = np.empty(cap, np.float32)
        self._hits = np.empty(cap, np.uint32)
        self._train = np.empty(cap, np.float32)
        self._labels = np.empty(cap, np.uint8)
        self._columns = np.empty((nx * ny, 3), np.int32)  # fields: kernels.TOP, ...
        self._top_iz = self._columns[:, kernels.TOP]
        self._bottom_iz = self._columns[:, kernels.BOTTOM]
        self._top_id = self._columns[:, kernels.TOP_ID]
        t = config.tile_columns
        self._tile_version = np.zeros((-(-nx // t), -(-ny // t)), np.int64)
        self._version = 0
        self._observed = np.zeros(2, np.int64)  # observed voxels, fixed-point sum of u
        self._clear_columns()
        self._table: np.ndarray | None = None  # fusion scratch, see _scratch
        self._slots: np.ndarray | None = None
        self._surface = None
        self._human = np.zeros(0, np.uint8)  # fixed human classes, see set_human_class

    # --- the layers, read-only, for the surface and the kernels ----------------------------
    @property
    def layers(self) -> MapLayers:
        """The map's raw layer buffers, shared, not copied: read them, never write them
        (fusion owns them). Rows past :attr:`num_voxels` are unused capacity."""
        return MapLayers(
            columns=self._columns,
            hits=self._hits,
            log_probs=self._log_probs,
            labels=self._labels,
            uncertainty=self._uncertainty,
        )

    @property
    def requested_max(self) -> np.ndarray:
        """(3,) the upper bounds the map was asked for, metres (:attr:`bounds` rounds them
        up to whole voxels); saved with the map so that a loaded map has the same grid."""
        return self._requested_max.copy()

    # --- geometry -------------------------------------------------------------------------
    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(bounds_min (3,), bounds_max (3,)) metres; max is rounded up to whole voxels."""
        return self.origin.copy(), self.origin + self.res * np.array(self.shape)

    @property
    def resolution(self) -> np.ndarray:
        """(3,) voxel edge lengths (x, y, z) in metres."""
        return self.res.copy()

    @property
    def num_voxels(self) -> int:
        """Voxels allocated (ids 0..num_voxels-1)."""
        return self.index.size

    @property
    def nbytes(self) -> int:
        """Bytes held by the map's arrays (index, layers, columns; not the surface)."""
        n = self.index.nbytes + self._columns.nbytes
        n += self._log_probs.nbytes + self._uncertainty.nbytes
        n += self._hits.nbytes + self._train.nbytes + self._labels.nbytes + self._human.nbytes
        return n + sum(0 if a is None else a.nbytes for a in (self._table, self._slots))

    def voxel_coords(self, ids: np.ndarray) -> np.ndarray:
        """ids (n,) -> integer voxel coordinates (n, 3) int64 (ix, iy, iz)."""
        keys = self.index.keys[np.asarray(ids, np.int64)]
        nz = self.shape[2]
        col, iz = np.divmod(keys, nz)
        ix, iy = np.divmod(col, self.shape[1])
        return np.stack([ix, iy, iz], -1)

    def voxel_centres(self, ids: np.ndarray) -> np.ndarray:
        """ids (n,) -> voxel centres (n, 3) float64 scene metres."""
        return self.origin + (self.voxel_coords(ids) + 0.5) * self.res

    # --- layers ---------------------------------------------------------------------------
    def _check_ids(self, ids: np.ndarray) -> np.ndarray:
        ids = np.asarray(ids).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.num_voxels):
            raise MapError(
                f"voxel ids must lie in 0..{self.num_voxels - 1}, got {ids.min()}..{ids.max()}; "
                "drop the -1 entries of Visibility.voxel_ids first"
            )
        return ids.astype(np.int64, copy=False)

    def uncertainty_of(self, ids: np.ndarray) -> np.ndarray:
        """ids (n,) -> running-mean model uncertainty (n,) float32."""
        return self._uncertainty[self._check_ids(ids)]

    def train_count_of(self, ids: np.ndarray) -> np.ndarray:
        """ids (n,) -> training-data counts (n,) float32."""
        return self._train[self._check_ids(ids)]

    def probs_of(self, ids: np.ndarray) -> np.ndarray:
        """ids (n,) -> class probabilities (n, K) float32 (rows sum to 1)."""
        return np.exp(self._log_probs[self._check_ids(ids)])

    def classes_of(self, ids: np.ndarray) -> np.ndarray:
        """ids (n,) -> most probable class (n,) uint8."""
        return self._labels[self._check_ids(ids)]

    def hits_of(self, ids: np.ndarray) -> np.ndarray:
        """ids (n,) -> fused pixel counts (n,) uint32."""
        return self._hits[self._check_ids(ids)]

    def known_of(self, ids: np.ndarray) -> np.ndarray:
        """ids (n,) -> whether each voxel has been observed (n,) bool."""
        return self._hits[self._check_ids(ids)] > 0

    def uncertainties(self) -> np.ndarray:
        """A copy of the uncertainty layer (num_voxels,) float32, indexed by voxel id."""
        return self._uncertainty[: self.num_voxels].copy()

    def train_counts(self) -> np.ndarray:
        """A copy of the training counts (num_voxels,) float32 (for simulated rollouts)."""
        return self._train[: self.num_voxels].copy()

    def add_train_counts(self, ids: np.ndarray, counts: np.ndarray | float = 1.0) -> None:
        """Add ``counts`` (scalar or (n,)) to the training counts of ``ids`` (repeats add up)."""
        ids = self._check_ids(ids)
        w = np.broadcast_to(np.asarray(counts, np.float64), ids.shape)
        n = self.num_voxels
        self._train[:n] += np.bincount(ids, weights=w, minlength=n).astype(np.float32)

    def known_columns(self, xs: slice = slice(None), ys: slice = slice(None)) -> np.ndarray:
        """(nx, ny) bool: columns holding at least one observed voxel (x east, y north); of
        the columns ``[xs, ys]`` only when given."""
        return self._top_iz.reshape(self.shape[:2])[xs, ys] >= 0

    def top_ids(self) -> np.ndarray:
        """(nx, ny) int32 id of each column's top observed voxel, -1 where unobserved."""
        return self._top_id.reshape(self.shape[:2]).copy()

    @property
    def tile_versions(self) -> np.ndarray:
        """(ntx, nty) int64 per tile of ``tile_columns`` x ``tile_columns`` columns (x east, y
        north): the number of the last change to the columns its surface involves (its own
        columns' tops, and those of the last column of its western and the last row of its
        southern neighbour, whose walls it holds). Grows with every change; a copy."""
        return self._tile_version.copy()

    def mean_observed_uncertainty(self) -> float:
        """Mean uncertainty of the observed voxels (0 when none is observed), exact to 1e-6
        and O(1): kept up to date by fusion."""
        n, total = self._observed
        return float(total / kernels.FIXED_ONE / n) if n else 0.0

    def surface_heights(self, xs: slice = slice(None), ys: slice = slice(None)) -> np.ndarray:
        """(nx, ny) float32 surface height (metres): top observed voxel centre, else prior;
        of the columns ``[xs, ys]`` only when given."""
        top = self._top_iz.reshape(self.shape[:2])[xs, ys]
        z = self.origin[2] + (top + 0.5) * self.res[2]
        return np.where(top >= 0, z, self.config.prior_ground_z).astype(np.float32)

    # --- fusion ---------------------------------------------------------------------------
    def fuse(
        self,
        depth: np.ndarray,
        pose: np.ndarray,
        intrinsics: Intrinsics,
        probs: np.ndarray,
        uncertainty: np.ndarray,
        train_mask: np.ndarray | None = None,
    ) -> FuseStats:
        """Fuse one frame.

        depth (H, W) z-depth metres, NaN/inf/<= 0 = invalid pixel (skipped); pose (4, 4)
        T_world_cam; probs (H, W, K) class probabilities summing to 1 on valid pixels;
        uncertainty (H, W) finite on valid pixels; train_mask (H, W) bool, pixels that a
        human labelled (counted into the training counts). Valid pixels outside the map's
        bounds are dropped and counted in the returned stats; a frame whose valid pixels all
        lie outside raises MapError.
        """
        self._check_frame(depth, pose, intrinsics, probs, uncertainty, train_mask)
        k = self.num_classes
        n = depth.size
        table, slots = self._scratch(n)
        ray_x, ray_y = _ray_xy(intrinsics)
        cfg = self.config
        keys, like, count, sum_u, trained, stats = kernels.frame_voxels(
            np.ascontiguousarray(depth, np.float32).reshape(-1),
            intrinsics.width,
            ray_x,
            ray_y,
            self._affine(pose),
            np.asarray(self.shape, np.int64),
            np.ascontiguousarray(probs, np.float32).reshape(n, k),
            np.ascontiguousarray(uncertainty, np.float32).reshape(-1),
            _NO_MASK if train_mask is None else np.ascontiguousarray(train_mask).reshape(-1),
            np.array([cfg.prob_min, cfg.prob_max, cfg.sum_tolerance], np.float64),
            table,
            slots,
        )
        valid, outside = int(stats[0]), int(stats[1])
        if valid and outside == valid:
            points, _ = backproject(depth, pose, intrinsics)
            lo, hi = self.bounds
            raise MapError(
                f"all {valid} valid pixels of the frame fall outside the map bounds "
                f"{lo.round(2).tolist()} .. {hi.round(2).tolist()} m (points span "
                f"{points.min(0).round(2).tolist()} .. {points.max(0).round(2).tolist()}); "
                "check the pose and depth units or build a larger map"
            )
        if stats[2]:
            raise MapError(
                f"{int(stats[2])} valid pixels have class probabilities that do not sum "
                f"to 1 within {cfg.sum_tolerance} (e.g. {stats[3]}); pass softmax outputs, "
                "or set the depth of pixels without a prediction to NaN"
            )
        if stats[4] < 0:
            raise MapError(f"class probabilities must be >= 0, got a minimum of {stats[4]}")
        if stats[5]:
            raise MapError(
                f"uncertainty has {int(stats[5])} non-finite values (or beyond "
                f"+-{kernels.MAX_UNCERTAINTY:g}) on valid depth pixels; set their depth to NaN "
                "to skip them"
            )
        m = len(keys)
        if not m:
            return FuseStats(0, outside, 0, 0)
        self.index.reserve(m)
        self._grow()
        index = self.index
        start = index.size
        index.size, ids, prior = kernels.update_voxels(
            index.table,
            index.bits,
            index.keys,
            index.size,
            keys,
            count,
            sum_u,
            trained,
            self._log_probs,
            self._uncertainty,
            self._hits,
            self._train,
            self._observed,
        )
        kernels.store_beliefs(ids, self._belief_update(prior, like), self._log_probs, self._labels)
        self._update_columns(ids)
        return FuseStats(valid - outside, outside, m, index.size - start)

    def _belief_update(self, prior: np.ndarray, like: np.ndarray) -> np.ndarray:
        """Prior log beliefs (K, m) float32 and the frame's likelihoods (K, m) float32 (any
        positive scale per voxel) -> new normalised, floored log beliefs (K, m) float32.

        In probability space (prior times likelihood, normalised, floored at belief_min,
        normalised again; one exp and one log per class), vectorised in torch on one thread:
        its exp and log run ~1.5 ns per value here, a compiled scalar loop ~10 ns.
        """
        with one_torch_thread():
            p = torch.from_numpy(prior).exp_()
            p *= torch.from_numpy(like)
            p /= p.sum(0)
            p.clamp_(min=self.config.belief_min)
            p /= p.sum(0)
            return p.log_().numpy()

    def _affine(self, pose: np.ndarray) -> np.ndarray:
        """pose (4, 4) T_world_cam -> (3, 4) float32 map from (ray x, ray y, 1) * depth to
        voxel units: row a gives (r_a0 s, r_a1 s, r_a2 s, (t_a - origin_a) s), s = 1 / res_a."""
        r = np.asarray(pose, np.float64)
        s = (1.0 / self.res)[:, None]
        return np.hstack([r[:3, :3] * s, (r[:3, 3] - self.origin)[:, None] * s]).astype(np.float32)

    def _scratch(self, pixels: int) -> tuple[np.ndarray, np.ndarray]:
        """Fusion scratch for a frame of ``pixels``, kept between frames: an empty (all -1)
        int32 hash table of at least 2 * ``pixels`` slots (the kernel leaves it empty again)
        and (pixels,) int64 slot positions."""
        size = 1 << max(int(np.ceil(np.log2(2 * max(pixels, 1)))), 4)
        if self._table is None or len(self._table) < size:
            self._table = np.full(size, -1, np.int32)
        if self._slots is None or len(self._slots) < pixels:
            self._slots = np.empty(pixels, np.int64)
        return self._table, self._slots

    def _grow(self) -> None:
        cap = len(self.index.keys)
        if cap == len(self._hits):
            return
        for name in ("_log_probs", "_uncertainty", "_hits", "_train", "_labels"):
            old = getattr(self, name)
            n = min(self.num_voxels, len(old))
            new = np.empty((cap, *old.shape[1:]), old.dtype)
            new[:n] = old[:n]
            setattr(self, name, new)

    def _update_columns(self, ids: np.ndarray) -> None:
        """Columns' lowest and top voxels after observing ``ids`` (n,), and the versions of
        the tiles whose surface involves a raised column top."""
        raised = kernels.raise_columns(
            self.index.keys, np.ascontiguousarray(ids, np.int64), self.shape[2], self._columns
        )
        if not len(raised):
            return
        self._version += 1
        ix, iy = np.divmod(raised, self.shape[1])
        t = self.config.tile_columns
        ntx, nty = self._tile_version.shape
        # A column's walls on its east and north edges belong to the neighbouring tiles.
        for dx, dy in ((0, 0), (1, 0), (0, 1)):
            tx = np.minimum((ix + dx) // t, ntx - 1)
            ty = np.minimum((iy + dy) // t, nty - 1)
            self._tile_version[tx, ty] = self._version

    def _clear_columns(self) -> None:
        self._top_iz[:] = -1
        self._bottom_iz[:] = np.iinfo(np.int32).max
        self._top_id[:] = -1
        self._version += 1
        self._tile_version[:] = self._version

    def _keys(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (n, 3) metres -> (keys (n,) int64, inside (n,) bool)."""
        q = np.floor((points - self.origin) / self.res).astype(np.int64)
        shape = np.array(self.shape)
        inside = np.all((q >= 0) & (q < shape), axis=1)
        keys = (q[:, 0] * shape[1] + q[:, 1]) * shape[2] + q[:, 2]
        return keys, inside

    def _check_frame(self, depth, pose, intrinsics, probs, uncertainty, train_mask) -> None:
        if not isinstance(intrinsics, Intrinsics):
            raise MapError(f"intrinsics must be sim3d.camera.Intrinsics, got {type(intrinsics)}")
        hw = (intrinsics.height, intrinsics.width)
        k = self.num_classes
        for name, arr, want in (
            ("depth", depth, hw),
            ("probs", probs, (*hw, k)),
            ("uncertainty", uncertainty, hw),
            ("train_mask", train_mask, hw),
        ):
            if arr is None:
                continue
            if not isinstance(arr, np.ndarray) or arr.shape != want:
                raise MapError(
                    f"{name} must be an array of shape {want} (intrinsics {hw[1]} x {hw[0]}, "
                    f"{k} classes), got {np.shape(arr)}"
                )
        if train_mask is not None and train_mask.dtype != bool:
            raise MapError(f"train_mask must be a bool array, got {train_mask.dtype}")
        pose = np.asarray(pose)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise MapError(f"pose must be a finite (4, 4) T_world_cam, got shape {pose.shape}")

    # --- re-computation -------------------------------------------------------------------
    def recompute(
        self,
        frames: Iterable[tuple[np.ndarray, np.ndarray, Intrinsics, np.ndarray, np.ndarray]],
    ) -> int:
        """Rebuild belief, uncertainty and hits from stored frames (depth, pose, intrinsics,
        probs, uncertainty), e.g. with a re-trained model's predictions; training counts,
        fixed human classes and voxel ids are kept. Voxels no frame observes again become
        unknown. Returns the number of frames fused."""
        n = self.num_voxels
        self._log_probs[:n] = -np.log(self.num_classes)
        self._uncertainty[:n] = 0.0
        self._hits[:n] = 0
        self._labels[:n] = 0
        self._observed[:] = 0
        self._clear_columns()
        count = 0
        for frame in frames:
            if len(frame) != 5:
                raise MapError(
                    "recompute expects (depth, pose, intrinsics, probs, uncertainty) tuples, "
                    f"got one of length {len(frame)}"
                )
            self.fuse(*frame)
            count += 1
        return count

    # --- fixed human classes (one-click labels) ------------------------------------------
    # Kept apart from the belief: fusion and recompute never read or write this layer, so a
    # human's answer survives every later frame and every re-fusion with a new model.
    def set_human_class(self, ids: np.ndarray, classes: np.ndarray | int) -> None:
        """Fix the class of voxels ``ids`` (n,) to ``classes`` (scalar or (n,), ids < K): a
        human's answer. A later answer for a voxel replaces the earlier one."""
        ids = self._check_ids(ids)
        classes = np.broadcast_to(np.asarray(classes), ids.shape)
        if classes.size and (
            not np.issubdtype(classes.dtype, np.integer)
            or classes.min() < 0
            or classes.max() >= self.num_classes
        ):
            raise MapError(
                f"human classes must be class ids 0..{self.num_classes - 1}, got "
                f"{np.unique(classes)[:8].tolist()}"
            )
        if len(self._human) < self.num_voxels:
            grown = np.full(self.num_voxels, self.HUMAN_NONE, np.uint8)
            grown[: len(self._human)] = self._human
            self._human = grown
        self._human[ids] = classes

    def human_class_of(self, ids: np.ndarray) -> np.ndarray:
        """ids (n,) -> fixed human class (n,) uint8, ``HUMAN_NONE`` where none."""
        ids = self._check_ids(ids)
        out = np.full(ids.shape, self.HUMAN_NONE, np.uint8)
        held = ids < len(self._human)
        out[held] = self._human[ids[held]]
        return out

    def human_classes(self) -> np.ndarray:
        """The fixed human classes (num_voxels,) uint8 by voxel id, ``HUMAN_NONE`` where none."""
        return self.human_class_of(np.arange(self.num_voxels))

    # --- surface queries (see semial.mapping.surface) -------------------------------------
    @property
    def surface(self):
        """The map's ray-castable surface estimate (built on first use, kept current)."""
        if self._surface is None:
            from semial.mapping.surface import Surface

            self._surface = Surface(self)
        return self._surface

    def visible(self, poses: np.ndarray, intrinsics: Intrinsics, unknown_weight=None):
        """Voxels seen from each of P poses (P, 4, 4) at the rays of ``intrinsics`` (pass a
        reduced camera, e.g. ``intrinsics.scaled(0.25)``) -> :class:`Visibility`;
        ``unknown_weight`` (xy (n, 2) metres -> (n,)) weighs the rays ending in unknown
        space (:meth:`~semial.mapping.surface.Surface.visible`)."""
        return self.surface.visible(poses, intrinsics, unknown_weight)

    def render(self, pose: np.ndarray, intrinsics: Intrinsics):
        """Render the map from ``pose`` -> :class:`MapRender` (labels, probs, uncertainty,
        observed); from a stored image's pose this gives its pseudo labels."""
        return self.surface.render(pose, intrinsics)

    # --- persistence ----------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """The map's layers as plain arrays (copies), indexed by voxel id."""
        n = self.num_voxels
        return {
            "keys": self.index.keys[:n].copy(),
            "log_probs": self._log_probs[:n].copy(),
            "uncertainty": self._uncertainty[:n].copy(),
            "hits": self._hits[:n].copy(),
            "train_counts": self._train[:n].copy(),
        } | self._human_state()

    def _human_state(self) -> dict[str, np.ndarray]:
        """``human_class`` (num_voxels,) uint8 when some voxel has a fixed human class; else
        nothing, so that maps without one keep the layers (and files) they always had."""
        human = self.human_classes()
        return {"human_class": human} if np.any(human != self.HUMAN_NONE) else {}

    @classmethod
    def from_state(
        cls,
        config: VoxelMapConfig,
        bounds_min: np.ndarray,
        bounds_max: np.ndarray,
        num_classes: int,
        state: dict[str, np.ndarray],
    ) -> VoxelMap:
        """A map with the layers of :meth:`state`."""
        vmap = cls(config, bounds_min, bounds_max, num_classes)
        keys = np.asarray(state["keys"], np.int64)
        n = len(keys)
        if n and (keys.min() < 0 or keys.max() >= int(np.prod(vmap.shape))):
            raise MapError("stored voxel keys do not fit the map's grid; the file is damaged")
        vmap.index = VoxelIndex.from_keys(keys)
        vmap._grow()
        vmap._log_probs[:n] = state["log_probs"]
        vmap._uncertainty[:n] = state["uncertainty"]
        vmap._hits[:n] = state["hits"]
        vmap._train[:n] = state["train_counts"]
        vmap._labels[:n] = np.argmax(vmap._log_probs[:n], axis=1)
        if "human_class" in state:
            human = np.asarray(state["human_class"])
            bad = (human >= vmap.num_classes) & (human != cls.HUMAN_NONE)
            if human.shape != (n,) or np.any(bad):
                raise MapError("stored human classes do not fit the map; the file is damaged")
            vmap._human = human.astype(np.uint8)
        ids = np.flatnonzero(vmap._hits[:n] > 0).astype(np.int32)
        vmap._update_columns(ids)
        u = vmap._uncertainty[ids].astype(np.float64)
        vmap._observed[:] = len(ids), np.rint(u * kernels.FIXED_ONE).astype(np.int64).sum()
        return vmap


def _ray_xy(intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous x and y components (H*W,) float32 of the camera's z = 1 rays."""
    d = ray_directions(intrinsics)
    return np.ascontiguousarray(d[..., 0]).reshape(-1), np.ascontiguousarray(d[..., 1]).reshape(-1)
