"""VoxelMap: sparse semantic voxel map of a bounded 3D region, and the fusion of one frame.

Storage. Voxels are allocated only where depth pixels land, so memory follows the observed
surface, not the volume. A voxel's integer coordinates (ix, iy, iz) in the grid of
(nx, ny, nz) voxels become one int64 key ``(ix * ny + iy) * nz + iz``; a numpy
open-addressing hash (:class:`~semial.mapping.index.VoxelIndex`) maps keys to dense int32
voxel ids 0..n-1 in order of first observation, and every layer is a plain numpy array
indexed by id (ids never change, so planners may keep them):

- ``log_probs`` (n, K) float32: class belief in log space, normalised across classes;
- ``uncertainty`` (n,) float32: maximum-likelihood (running mean) model uncertainty;
- ``hits`` (n,) uint32: depth pixels fused into the voxel; known <=> hits > 0;
- ``train_counts`` (n,) float32: how often the voxel appeared in human-labelled pixels.

Sparse layers put the class axis last, like probabilities (H, W, K) everywhere else.
Per column (nx, ny) the map also keeps the top observed voxel (its z index and id): the
2.5D surface that :mod:`semial.mapping.surface` ray casts, and ``known_columns()``; and the
lowest observed z index, so that a ray hitting a wall below it needs no hash lookup.

Why not Open3D's ``core.HashMap`` or ``VoxelBlockGrid``: measured on this 2-core machine,
HashMap ``find`` of 40k keys in a 10M-entry map took ~20 ms and ``activate`` of 40k new
keys ~48 ms, at ~125 B per entry; the numpy index does the same in ~4 ms at 12-20 B per
entry. VoxelBlockGrid allocates dense 8^3 (or 16^3) blocks, but an aerial surface fills
about one z layer of a block, so most of each block would be empty (about 8x the memory).

Fusion of one frame aggregates all pixels of one voxel in one vectorised step: pixels are
deduplicated with a dense "stamp" array over the frame's voxel bounding box (cut into x
slabs when the box is larger than the stamp); each voxel's sums of log-likelihoods come
from torch (its vectorised log, one ``scatter_add_`` per class over contiguous rows), its
pixel count, uncertainty sum and training-pixel count from ``np.bincount``, and only the
touched voxels are updated. Every pixel counts (the reference counted a voxel once per
frame however many pixels hit it).

Belief update (multi-class occupancy-grid style, in log space): measurement probabilities
are clipped to [prob_min, prob_max]; log L_k += sum over the voxel's pixels of log p_k;
log L is normalised (log-sum-exp over k, so the probabilities sum to 1), floored at
log(belief_min) so the map can still change its mind, and normalised again.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np
import torch

from semial.mapping.index import VoxelIndex
from semial.mapping.threads import one_torch_thread
from sim3d.camera import Intrinsics, ray_directions

__all__ = ["FuseStats", "MapError", "VoxelMap", "VoxelMapConfig", "backproject"]

_STAMP_LIMIT = 1 << 23
"""Largest frame bounding box (voxels) deduplicated with a dense stamp array (32 MiB)."""


class MapError(ValueError):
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
    """Floor of a voxel's class probability, so that the belief can still change."""
    sum_tolerance: float = 1e-3
    """Largest accepted |sum_k p_k - 1| of a valid pixel's class probabilities."""
    prior_ground_z: float = 0.0
    """Height (metres, scene frame) of the prior surface assumed in unobserved columns."""
    tile_columns: int = 64
    """Edge of the surface tiles, in columns; only tiles that changed are re-meshed."""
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
        if not 0 < self.belief_min < 1:
            raise MapError(f"belief_min must lie in (0, 1), got {self.belief_min}")
        if self.tile_columns < 4:
            raise MapError(f"tile_columns must be at least 4, got {self.tile_columns}")

    def build(self, bounds_min: np.ndarray, bounds_max: np.ndarray, num_classes: int) -> VoxelMap:
        """An empty map over [bounds_min, bounds_max] (3,) metres with ``num_classes``."""
        return VoxelMap(self, bounds_min, bounds_max, num_classes)

    def to_dict(self) -> dict:
        return asdict(self)


class VoxelMap:
    """Sparse semantic voxel map; see the module docstring for layers and update rules."""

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
        self._top_iz = np.full(nx * ny, -1, np.int32)
        self._bottom_iz = np.full(nx * ny, np.iinfo(np.int32).max, np.int32)
        self._top_id = np.full(nx * ny, -1, np.int32)
        self._stamp: np.ndarray | None = None
        self._surface = None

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
        n = self.index.nbytes + self._top_iz.nbytes + self._top_id.nbytes
        n += self._bottom_iz.nbytes
        n += self._log_probs.nbytes + self._uncertainty.nbytes
        n += self._hits.nbytes + self._train.nbytes + self._labels.nbytes
        return n + (0 if self._stamp is None else self._stamp.nbytes)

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

    def known_columns(self) -> np.ndarray:
        """(nx, ny) bool: columns holding at least one observed voxel (x east, y north)."""
        return (self._top_iz >= 0).reshape(self.shape[:2])

    known_mask_xy = known_columns

    def top_ids(self) -> np.ndarray:
        """(nx, ny) int32 id of each column's top observed voxel, -1 where unobserved."""
        return self._top_id.reshape(self.shape[:2]).copy()

    def surface_heights(self) -> np.ndarray:
        """(nx, ny) float32 surface height (metres): top observed voxel centre, else prior."""
        top = self._top_iz.reshape(self.shape[:2])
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
        keys, q, pix, inside = self._frame_keys(depth, pose, intrinsics)
        outside = int(len(pix) - np.count_nonzero(inside))
        if len(pix) and outside == len(pix):
            points, _ = backproject(depth, pose, intrinsics)
            lo, hi = self.bounds
            raise MapError(
                f"all {len(pix)} valid pixels of the frame fall outside the map bounds "
                f"{lo.round(2).tolist()} .. {hi.round(2).tolist()} m (points span "
                f"{points.min(0).round(2).tolist()} .. {points.max(0).round(2).tolist()}); "
                "check the pose and depth units or build a larger map"
            )
        if outside:
            pix, keys, q = pix[inside], keys[inside], tuple(a[inside] for a in q)
        if not len(pix):
            return FuseStats(0, outside, 0, 0)
        k = self.num_classes
        everything = len(pix) == depth.size  # skip the gathers when all pixels are used
        p = probs.reshape(-1, k) if everything else probs.reshape(-1, k)[pix]
        # (K, n) float32, each class's pixels contiguous; a copy, so the caller's is kept.
        p = np.array(p.T, dtype=np.float32, order="C", copy=True)
        self._check_probs(p)
        u = uncertainty.reshape(-1) if everything else uncertainty.reshape(-1)[pix]
        u = u.astype(np.float32, copy=False)
        if not np.all(np.isfinite(u)):
            raise MapError(
                f"uncertainty has {np.count_nonzero(~np.isfinite(u))} non-finite values on "
                "valid depth pixels; set their depth to NaN to skip them"
            )
        tm = None if train_mask is None else train_mask.reshape(-1)[pix]
        return self._fuse_pixels(keys, q, p, u, tm, outside)

    def _fuse_pixels(
        self,
        keys: np.ndarray,
        q: np.ndarray,
        p: np.ndarray,
        u: np.ndarray,
        tm: np.ndarray | None,
        outside: int,
    ) -> FuseStats:
        """keys (n,) int64, q (3 x (n,) int32) voxel coordinates, p (K, n) probabilities,
        u (n,) uncertainty, tm (n,) bool or None."""
        last, local = self._dedupe(keys, q)
        m = len(last)
        ids, new = self.index.insert_or_find(keys[last])
        self._grow()
        if new:  # new voxels hold the last ids: initialise them as slices
            fresh = slice(self.num_voxels - new, self.num_voxels)
            self._log_probs[fresh] = -np.log(self.num_classes)
            self._uncertainty[fresh] = 0.0
            self._hits[fresh] = 0
            self._train[fresh] = 0.0
            self._labels[fresh] = 0
        belief = self._belief_update(ids, p, local, m)
        self._labels[ids] = _argmax_rows(belief)
        self._log_probs[ids] = belief.T
        count = np.bincount(local, minlength=m)
        sum_u = np.bincount(local, weights=u, minlength=m)
        old = self._hits[ids].astype(np.int64)
        total = old + count
        mean = self._uncertainty[ids].astype(np.float64)
        self._uncertainty[ids] = mean + (sum_u - count * mean) / total
        self._hits[ids] = total
        if tm is not None and np.any(tm):
            self._train[ids] += np.bincount(local[tm], minlength=m).astype(np.float32)
        self._update_columns(ids)
        return FuseStats(len(keys), outside, m, int(new))

    def _belief_update(
        self, ids: np.ndarray, p: np.ndarray, local: np.ndarray, m: int
    ) -> np.ndarray:
        """New normalised log beliefs (K, m) float32 of voxels ``ids`` (m,) from the pixel
        probabilities p (K, n) float32 (overwritten) of local voxel ``local`` (n,) int64.

        The per-pixel log and the per-voxel sums run in torch: its vectorised log is ~2.5x
        numpy's float32 log here, and ``scatter_add_`` sums one class of all pixels in one
        pass (the layers stay numpy; torch only borrows their memory). One torch thread:
        these ops are a few ms, and torch's thread pool waiting on a busy second core made
        them ~10x slower on this 2-core machine.
        """
        cfg = self.config
        with one_torch_thread():
            loglik = torch.from_numpy(p).clamp_(cfg.prob_min, cfg.prob_max).log_()
            index = torch.from_numpy(local)
            belief = torch.from_numpy(self._log_probs[ids].T.copy())  # (K, m)
            for c in range(self.num_classes):
                belief[c].scatter_add_(0, index, loglik[c])
            return _normalise(belief, float(np.log(cfg.belief_min))).numpy()

    def _dedupe(
        self, keys: np.ndarray, q: tuple[np.ndarray, np.ndarray, np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """keys (n,) int64 with voxel coordinates q (3 x (n,) int32) -> (last pixel of each
        distinct key (m,) ascending, local id per pixel (n,) int64).

        A dense stamp over the frame's voxel bounding box; a box larger than the stamp (tall
        buildings in a wide footprint) is cut into slabs along x, each deduplicated alone.
        """
        lo, ext = _voxel_box(q)
        n = len(keys)
        if ext[0] * ext[1] * ext[2] <= _STAMP_LIMIT:
            return self._dedupe_box(q, lo, ext)
        slab = _STAMP_LIMIT // (ext[1] * ext[2])
        if slab == 0:  # even one x slice is too large: hash the keys instead
            local_index = VoxelIndex(n)
            local, m = local_index.insert_or_find(keys)
            last = np.full(m, -1, np.int64)
            np.maximum.at(last, local, np.arange(n))
            return _in_pixel_order(last, local.astype(np.int64))
        which = (q[0] - np.int32(lo[0])) // np.int32(slab)
        lasts, local, offset = [], np.empty(n, np.int64), 0
        for c in range(int(which.max()) + 1):
            sel = np.flatnonzero(which == c)
            if not len(sel):
                continue
            part = tuple(a[sel] for a in q)
            f, loc = self._dedupe_box(part, *_voxel_box(part))
            lasts.append(sel[f])
            local[sel] = loc + offset
            offset += len(f)
        return _in_pixel_order(np.concatenate(lasts), local)

    def _dedupe_box(
        self, q: tuple[np.ndarray, np.ndarray, np.ndarray], lo: list[int], ext: list[int]
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_dedupe` of pixels whose voxel box (corner lo, extent ext) fits the stamp."""
        n = len(q[0])
        # Position in the bounding box; int32 is enough (box <= _STAMP_LIMIT).
        lin = q[0] - np.int32(lo[0])
        lin *= np.int32(ext[1])
        lin += q[1]
        lin -= np.int32(lo[1])
        lin *= np.int32(ext[2])
        lin += q[2]
        lin -= np.int32(lo[2])
        size = ext[0] * ext[1] * ext[2]
        if self._stamp is None or len(self._stamp) < size:
            size = min(1 << int(np.ceil(np.log2(max(size, 1 << 16)))), _STAMP_LIMIT)
            self._stamp = np.full(size, -1, np.int32)
        stamp = self._stamp
        order = np.arange(n, dtype=np.int32)
        stamp[lin] = order  # of repeated positions the last write wins
        last = np.flatnonzero(stamp[lin] == order)
        ul = lin[last]
        stamp[ul] = np.arange(len(last), dtype=np.int32)
        local = stamp[lin].astype(np.int64)
        stamp[ul] = -1
        return last, local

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
        nz = self.shape[2]
        col, iz = np.divmod(self.index.keys[ids], nz)
        iz = iz.astype(np.int32)
        low = iz < self._bottom_iz[col]
        if np.any(low):
            np.minimum.at(self._bottom_iz, col[low], iz[low])
        before = self._top_iz[col]
        raise_ = iz > before
        if not np.any(raise_):
            return
        col, iz, ids = col[raise_], iz[raise_], ids[raise_]
        np.maximum.at(self._top_iz, col, iz)
        top = self._top_iz[col] == iz
        self._top_id[col[top]] = ids[top]
        if self._surface is not None:
            self._surface.mark_dirty(col[top])

    def _keys(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """points (n, 3) metres -> (keys (n,) int64, inside (n,) bool)."""
        q = np.floor((points - self.origin) / self.res).astype(np.int64)
        shape = np.array(self.shape)
        inside = np.all((q >= 0) & (q < shape), axis=1)
        keys = (q[:, 0] * shape[1] + q[:, 1]) * shape[2] + q[:, 2]
        return keys, inside

    def _frame_keys(
        self, depth: np.ndarray, pose: np.ndarray, intrinsics: Intrinsics
    ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray, np.ndarray]:
        """Valid pixels of a frame -> (keys (n,) int64, voxel coordinates (3 x (n,) int32),
        pixel indices (n,), inside (n,) bool).

        The same geometry as :func:`backproject`, folded per axis into one affine map from
        (ray x, ray y, 1) * depth to voxel units, on contiguous 1-D arrays.
        """
        flat = depth.reshape(-1)
        with np.errstate(invalid="ignore"):
            pix = np.flatnonzero(flat > 0)
        everything = len(pix) == len(flat)
        z = flat if everything else flat[pix]
        z = z.astype(np.float32, copy=False)
        if not np.all(np.isfinite(z)):
            keep = np.isfinite(z)
            pix, z, everything = pix[keep], z[keep], False
        dx, dy = _ray_xy(intrinsics)
        if not everything:
            dx, dy = dx[pix], dy[pix]
        r = np.asarray(pose, np.float64)
        inside = np.ones(len(pix), bool)
        q = []
        c = np.empty(len(pix), np.float32)
        for a in range(3):
            s = 1.0 / self.res[a]
            np.multiply(dx, np.float32(r[a, 0] * s), out=c)
            c += np.float32(r[a, 1] * s) * dy
            c += np.float32(r[a, 2] * s)
            c *= z
            c += np.float32((r[a, 3] - self.origin[a]) * s)
            np.floor(c, out=c)
            np.clip(c, -1, self.shape[a], out=c)  # far-off points stay outside, in int32
            qa = c.astype(np.int32)
            # One unsigned comparison tests 0 <= q < shape (negatives wrap to large values).
            inside &= qa.view(np.uint32) < np.uint32(self.shape[a])
            q.append(qa)
        keys = q[0].astype(np.int64)
        keys *= self.shape[1]
        keys += q[1]
        keys *= self.shape[2]
        keys += q[2]
        return keys, tuple(q), pix, inside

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

    def _check_probs(self, p: np.ndarray) -> None:
        """p (K, n) class probabilities of the valid pixels."""
        s = p[0].copy()
        for k in range(1, len(p)):
            s += p[k]
        bad = ~(np.abs(s - 1) <= self.config.sum_tolerance)
        if np.any(bad):
            worst = s[bad][np.argmax(np.abs(np.nan_to_num(s[bad], nan=np.inf) - 1))]
            raise MapError(
                f"{np.count_nonzero(bad)} valid pixels have class probabilities that do not sum "
                f"to 1 within {self.config.sum_tolerance} (e.g. {worst}); pass softmax outputs, "
                "or set the depth of pixels without a prediction to NaN"
            )
        if p.min() < 0:
            raise MapError(f"class probabilities must be >= 0, got a minimum of {p.min()}")

    # --- re-computation -------------------------------------------------------------------
    def recompute(
        self,
        frames: Iterable[tuple[np.ndarray, np.ndarray, Intrinsics, np.ndarray, np.ndarray]],
    ) -> int:
        """Rebuild belief, uncertainty and hits from stored frames (depth, pose, intrinsics,
        probs, uncertainty), e.g. with a re-trained model's predictions; training counts and
        voxel ids are kept. Voxels no frame observes again become unknown. Returns the number
        of frames fused."""
        n = self.num_voxels
        self._log_probs[:n] = -np.log(self.num_classes)
        self._uncertainty[:n] = 0.0
        self._hits[:n] = 0
        self._labels[:n] = 0
        self._top_iz[:] = -1
        self._bottom_iz[:] = np.iinfo(np.int32).max
        self._top_id[:] = -1
        if self._surface is not None:
            self._surface.mark_all_dirty()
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

    # --- surface queries (see semial.mapping.surface) -------------------------------------
    @property
    def surface(self):
        """The map's ray-castable surface estimate (built on first use, kept current)."""
        if self._surface is None:
            from semial.mapping.surface import Surface

            self._surface = Surface(self)
        return self._surface

    def visible(self, poses: np.ndarray, intrinsics: Intrinsics):
        """Voxels seen from each of P poses (P, 4, 4) at the rays of ``intrinsics`` (pass a
        reduced camera, e.g. ``intrinsics.scaled(0.25)``) -> :class:`Visibility`."""
        return self.surface.visible(poses, intrinsics)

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
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the map to ``path`` (.npz, atomically); see :func:`semial.mapping.io.save_map`."""
        from semial.mapping.io import save_map

        save_map(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> VoxelMap:
        """Read a map written by :meth:`save`."""
        from semial.mapping.io import load_map

        return load_map(path)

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
        ids = np.flatnonzero(vmap._hits[:n] > 0).astype(np.int32)
        vmap._update_columns(ids)
        return vmap

    def export_pngs(self, folder: str | os.PathLike, classes=None) -> list:
        """Top-down PNGs of belief, uncertainty and counts; see :func:`semial.mapping.io`."""
        from semial.mapping.io import export_pngs

        return export_pngs(self, folder, classes)


def _voxel_box(q: tuple[np.ndarray, ...]) -> tuple[list[int], list[int]]:
    """Voxel coordinates q (3 x (n,)) -> (lowest corner, extent) of their bounding box."""
    lo = [int(a.min()) for a in q]
    return lo, [int(a.max()) - b + 1 for a, b in zip(q, lo, strict=True)]


def _in_pixel_order(last: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Renumber local voxel ids so that their last pixels ascend, as the single stamp
    gives them (voxel ids then do not depend on how the frame was deduplicated)."""
    order = np.argsort(last, kind="stable")
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    return last[order], rank[local]


def _ray_xy(intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Contiguous x and y components (H*W,) float32 of the camera's z = 1 rays."""
    d = ray_directions(intrinsics)
    return np.ascontiguousarray(d[..., 0]).reshape(-1), np.ascontiguousarray(d[..., 1]).reshape(-1)


def _normalise(log_p: torch.Tensor, floor: float) -> torch.Tensor:
    """log_p (K, m) -> normalised log probabilities (K, m), floored at ``floor``, in place."""
    log_p -= torch.logsumexp(log_p, 0)
    log_p.clamp_(min=floor)
    log_p -= torch.logsumexp(log_p, 0)
    return log_p


def _argmax_rows(x: np.ndarray) -> np.ndarray:
    """x (K, m) -> index of the largest row per column (m,) uint8 (first on ties); K
    passes over m values, much faster than ``argmax(axis=0)`` for a short axis."""
    best = x[0].copy()
    arg = np.zeros(x.shape[1], np.uint8)
    for c in range(1, len(x)):
        better = x[c] > best
        arg[better] = c
        np.maximum(best, x[c], out=best)
    return arg
