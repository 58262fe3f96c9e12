"""Map segments: connected groups of observed voxels that share the map's most likely class,
the units a human labels with one click (:mod:`semial.labelling.clicks`).

Neighbours. Two observed voxels are neighbours when their grid cells touch (the
26-neighbourhood: a face, an edge or a corner), so that a surface sloping by one voxel per
column stays connected while a roof and the ground below it, a wall apart, do not touch
unless the wall between them was observed. Unobserved cells link nothing: a segment never
crosses unobserved space.

Edges. A neighbour pair is linked when both voxels have the same most likely class, their
probabilities of that class differ by at most ``belief_step`` and their model uncertainties
by at most ``uncertainty_step`` times the map's high uncertainty (the 95th percentile over
its observed voxels: mutual information and entropy, of a weak or a strong model, differ in
scale by orders of magnitude): segments split where the belief or the uncertainty changes
sharply. Voxels that carry a fixed human class (answered before) are not segmented.

Size. Segments are grown breadth-first from seeds taken in key order (x, then y, then z),
each until it holds ``max_voxels``; what a large component has left is grown from the next
seed. So a segment is connected, compact (a breadth-first ball on the surface) and never
holds more than ``max_voxels`` voxels. Same map, same segments.

Scores (:func:`segment_scores`), for choosing which segments to show: ``uncertainty`` (the
mean model uncertainty of its voxels), ``impurity`` (the mean region impurity of its border
voxels: the entropy of the most-likely-class histogram of each voxel and its observed
neighbours, the 3D counterpart of :func:`semial.labelling.selection.region_impurity`), ``size`` (its
voxels) and ``random`` (the baselines).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import scipy.sparse

from semial.mapping.kernels import _probe

__all__ = ["SEGMENT_SCORES", "SegmentConfig", "Segments", "map_segments", "segment_scores"]

SEGMENT_SCORES = ("uncertainty", "impurity", "size", "random")
"""Segment scores: higher is shown first."""


@dataclass(frozen=True)
class SegmentConfig:
    """How the map is cut into segments (see the module docstring)."""

    max_voxels: int = 2000
    """Most voxels of one segment (at 0.3 m voxels, 2000 surface voxels are ~180 m^2, a large
    roof); larger connected regions are split into several segments."""
    belief_step: float = 0.3
    """Largest difference of two neighbours' probabilities of their shared most likely class
    that still links them, in [0, 1]."""
    uncertainty_step: float = 0.25
    """Largest difference of two neighbours' model uncertainties that still links them, as a
    fraction of the map's high uncertainty (95th percentile over the observed voxels), >= 0."""

    def __post_init__(self) -> None:
        if isinstance(self.max_voxels, bool) or not isinstance(self.max_voxels, int):
            raise ValueError(f"max_voxels must be an integer, got {self.max_voxels!r}")
        if self.max_voxels < 1:
            raise ValueError(f"max_voxels must be at least 1, got {self.max_voxels}")
        if not 0.0 <= self.belief_step <= 1.0:
            raise ValueError(f"belief_step must lie in [0, 1], got {self.belief_step}")
        if not self.uncertainty_step >= 0.0:
            raise ValueError(f"uncertainty_step must be >= 0, got {self.uncertainty_step}")


@dataclass(frozen=True, eq=False)
class Segments:
    """Segments of a map; segment ``s`` holds ``voxel_ids[offsets[s]:offsets[s + 1]]``.

    voxel_ids (n,) int64 map voxel ids grouped by segment (ascending within a segment);
    offsets (S + 1,) int64; labels (S,) uint8 the segment's most likely class; uncertainty
    (S,) float32 mean model uncertainty of its voxels; impurity (S,) float32 mean region
    impurity (nats) of its border voxels (0 when it has no observed neighbour outside it).
    """

    voxel_ids: np.ndarray
    offsets: np.ndarray
    labels: np.ndarray
    uncertainty: np.ndarray
    impurity: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def sizes(self) -> np.ndarray:
        """(S,) int64 voxels per segment."""
        return np.diff(self.offsets)

    def voxels(self, s: int) -> np.ndarray:
        """Voxel ids (n_s,) int64 of segment ``s``."""
        return self.voxel_ids[self.offsets[s] : self.offsets[s + 1]]

    def segment_of(self, num_voxels: int) -> np.ndarray:
        """(num_voxels,) int32 segment of every map voxel id, -1 where none."""
        out = np.full(num_voxels, -1, np.int32)
        out[self.voxel_ids] = np.repeat(np.arange(len(self), dtype=np.int32), self.sizes)
        return out


def _forward_offsets() -> np.ndarray:
    """The 13 offsets (dx, dy, dz) of the 26-neighbourhood that come after (0, 0, 0) in key
    order; with their opposites they are all 26."""
    grid = np.stack(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return np.ascontiguousarray(grid[14:])  # (0, 0, 0) is entry 13 of the 27


@numba.njit(cache=True, nogil=True)
def _pairs(keys, where, shape, offsets, table, bits, store, out):  # pragma: no cover - compiled
    """Neighbour pairs of the voxels with ``keys`` (n,) (positions 0..n-1; ``where`` maps a
    voxel id to its position or -1) along ``offsets`` (13, 3), probed in the map's index
    (table, bits, store). Writes pairs into ``out`` (e, 2) when it is long enough; returns
    the number of pairs e either way."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    e = 0
    for i in range(len(keys)):
        col, iz = divmod(keys[i], nz)
        ix, iy = divmod(col, ny)
        for o in range(len(offsets)):
            x, y, z = ix + offsets[o, 0], iy + offsets[o, 1], iz + offsets[o, 2]
            if x < 0 or y < 0 or z < 0 or x >= nx or y >= ny or z >= nz:
                continue
            vid = _probe(table, bits, store, (x * ny + y) * nz + z)[0]
            if vid < 0 or where[vid] < 0:
                continue
            if e < len(out):
                out[e, 0] = i
                out[e, 1] = where[vid]
            e += 1
    return e


def _neighbour_pairs(vmap, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Observed voxels ``ids`` (n,) -> every neighbouring pair among them once, as positions
    (a, b) into ``ids`` (each (e,) int64)."""
    where = np.full(vmap.num_voxels, -1, np.int64)
    where[ids] = np.arange(len(ids))
    index = vmap.index
    args = (
        np.ascontiguousarray(index.keys[ids]),
        where,
        np.asarray(vmap.shape, np.int64),
        _forward_offsets(),
        index.table,
        index.bits,
        index.keys,
    )
    count = _pairs(*args, np.empty((0, 2), np.int64))  # first pass counts, second writes
    out = np.empty((count, 2), np.int64)
    _pairs(*args, out)
    return out[:, 0], out[:, 1]


@numba.njit(cache=True, nogil=True)
def _grow(indptr, indices, order, max_voxels, out):  # pragma: no cover - compiled
    """Breadth-first segments of at most ``max_voxels`` over the CSR graph (indptr,
    indices), seeded in ``order``; writes segment numbers into ``out`` (all -1 on entry)
    and returns the number of segments."""
    queue = np.empty(len(out), np.int64)
    segment = 0
    for seed in order:
        if out[seed] >= 0:
            continue
        out[seed] = segment
        queue[0] = seed
        head, tail, size = 0, 1, 1
        while head < tail and size < max_voxels:
            v = queue[head]
            head += 1
            for e in range(indptr[v], indptr[v + 1]):
                w = indices[e]
                if out[w] < 0:
                    out[w] = segment
                    queue[tail] = w
                    tail += 1
                    size += 1
                    if size >= max_voxels:
                        break
        segment += 1
    return segment


def _entropy(counts: np.ndarray) -> np.ndarray:
    """counts (n, K) -> (n,) float32 entropy (nats) of each row's histogram."""
    p = counts / np.maximum(counts.sum(1, keepdims=True), 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.where(p > 0, p * np.log(p), 0.0).sum(1).astype(np.float32)


def map_segments(vmap, config: SegmentConfig | None = None) -> Segments:
    """The segments of ``vmap`` (a :class:`~semial.mapping.VoxelMap`): its observed voxels
    without a fixed human class, cut as the module docstring says."""
    config = config or SegmentConfig()
    n_all = vmap.num_voxels
    all_ids = np.arange(n_all, dtype=np.int64)
    observed = all_ids[vmap.known_of(all_ids)]
    observed = observed[np.argsort(vmap.index.keys[observed], kind="stable")]  # key order
    k = vmap.num_classes
    probs = vmap.probs_of(observed)
    labels = np.argmax(probs, axis=1).astype(np.uint8)
    p_top = probs[np.arange(len(observed)), labels]
    unc = vmap.uncertainty_of(observed)
    free = vmap.human_class_of(observed) == vmap.HUMAN_NONE
    a, b = _neighbour_pairs(vmap, observed)
    high = float(np.percentile(unc, 95)) if len(unc) else 0.0

    # Region impurity of each observed voxel: its class and its observed neighbours'.
    n = len(observed)
    hist = np.bincount(
        np.concatenate([np.arange(n), a, b]) * k + np.concatenate([labels, labels[b], labels[a]]),
        minlength=n * k,
    ).reshape(n, k)
    impurity = _entropy(hist)

    linked = (
        free[a]
        & free[b]
        & (labels[a] == labels[b])
        & (np.abs(p_top[a] - p_top[b]) <= config.belief_step)
        & (np.abs(unc[a] - unc[b]) <= config.uncertainty_step * high)
    )
    la, lb = a[linked], b[linked]
    graph = scipy.sparse.csr_matrix(
        (np.ones(2 * len(la), np.int8), (np.concatenate([la, lb]), np.concatenate([lb, la]))),
        shape=(n, n),
    )
    out = np.full(n, -1, np.int64)
    order = np.flatnonzero(free)  # already in key order
    count = _grow(
        graph.indptr.astype(np.int64), graph.indices.astype(np.int64), order, config.max_voxels, out
    )

    # Grouped by segment, ascending voxel id inside a segment (a plain, checkable order).
    members = np.flatnonzero(out >= 0)
    grouped = members[np.lexsort((observed[members], out[members]))]
    seg = out[grouped]
    sizes = np.bincount(seg, minlength=count)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    seg_labels = labels[grouped[offsets[:-1]]] if count else np.zeros(0, np.uint8)
    mean_unc = np.bincount(seg, weights=unc[grouped], minlength=count) / np.maximum(sizes, 1)

    # Border voxels: an observed neighbour outside their segment.
    border = np.zeros(n, bool)
    cut = out[a] != out[b]
    border[a[cut]] = True
    border[b[cut]] = True
    in_seg = out >= 0
    bsel = border & in_seg
    b_count = np.bincount(out[bsel], minlength=count)
    b_sum = np.bincount(out[bsel], weights=impurity[bsel], minlength=count)
    seg_impurity = np.where(b_count > 0, b_sum / np.maximum(b_count, 1), 0.0)
    return Segments(
        voxel_ids=observed[grouped].astype(np.int64),
        offsets=offsets,
        labels=seg_labels.astype(np.uint8),
        uncertainty=mean_unc.astype(np.float32),
        impurity=seg_impurity.astype(np.float32),
    )


def segment_scores(segments: Segments, score: str, rng: np.random.Generator) -> np.ndarray:
    """(S,) float64 score of every segment by ``score`` (one of :data:`SEGMENT_SCORES`); ``rng`` is
    drawn from for ``random`` only."""
    if score == "uncertainty":
        return segments.uncertainty.astype(np.float64)
    if score == "impurity":
        return segments.impurity.astype(np.float64)
    if score == "size":
        return segments.sizes.astype(np.float64)
    if score == "random":
        return rng.random(len(segments))
    raise ValueError(f"segment score must be one of {', '.join(SEGMENT_SCORES)}, got {score!r}")
