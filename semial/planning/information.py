"""The information criterion of candidate poses, and the bookkeeping of views along paths
and missions (what the informative planners in :mod:`semial.planning.map_based` read).

Criterion. A candidate pose ``p`` is scored over R rays of a reduced camera
(``InformationConfig.rays`` per image side, all candidates in one ``map.visible`` call).
A ray ending in an observed voxel v carries the voxel's mapped model uncertainty ``u_v`` and
training-data count ``n_v``; a ray ending in unknown space carries the exploration bonus
``c_u``; a ray leaving the map carries nothing. With the sums over the candidate's rays:

* ``form="ratio"`` (default, the reference's form):
  ``I(p) = (sum_r u_r + c_u N_unknown) / (sum_r n_r + 1) / R``;
* ``form="discounted"``: ``I(p) = (sum_r u_r / (n_r + 1) + c_u N_unknown) / R`` (each voxel's
  training data discounts only that voxel, so a few heavily labelled voxels do not suppress
  a whole view).

The division by R makes I the mean per-ray value, in uncertainty units, whatever the ray
count (without training data).

Per ray, not per voxel (``count="ray"``, the default): the training value of an image lies
in its pixels, and each ray samples an equal share of them, so a ray sum estimates the
image's pixel sum. Counting each voxel once per candidate (``count="voxel"``, by sorting
(candidate, voxel) pairs) makes the weight of a surface patch depend on how many voxels the
ray grid resolves at that height, a hidden altitude weighting.

Altitude is left to the criterion, with no extra resolution penalty: a higher view covers
more ground with the same number of pixels, so it scores higher only when the content it
adds is on average more uncertain (or less trained) than the content of the lower view;
uniform uncertainty scores the same at every height, and a small uncertain patch is worth
more seen up close, where it fills more pixels.

``c_u`` is relative: ``unknown_bonus`` times the mean uncertainty of the map's observed
voxels (1 when nothing is observed), so an unknown ray is worth an average observed one
whether the model reports entropy or mutual information, and content more uncertain than
average beats exploration.

What was learnt before (:mod:`semial.planning.prior`, from the planning context): with an
``unknown_prior``, a ray ending in unknown space counts the prior's relative value at its
end point instead of 1 (``N_unknown`` becomes a weighted sum), so the first mission over a
new world already heads where the carried model expects to be unsure; with
``class_counts``, ``n_v`` of an observed voxel includes the training images' worth of its
mapped class in the replay buffer, so what the buffer covers is worth less.

Sequences. Along a path of H waypoints (CMA-ES, MCTS rollouts) the training counts are
forward-simulated: every ray of waypoint j adds ``simulated_count`` to the count of the
voxel it ends in for the later waypoints of the same path (once per voxel in ``count="voxel"``
mode), so a path that looks at the same voxels twice gains less. Unknown space has no
voxel ids; its rays at waypoint k are discounted by the largest share of k's nadir
footprint that an earlier waypoint's footprint covers (an approximation). The planners keep
the same bookkeeping over the mission flown so far in :class:`MissionMemory`, so they do
not hover over the most uncertain spot while the model (retrained only between missions)
keeps reporting it uncertain.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import sparse

from semial.planning.base import PlanningContext
from semial.planning.paths import PathPlanningError
from sim3d.camera import Intrinsics

__all__ = [
    "InformationConfig",
    "InformationModel",
    "MissionMemory",
    "PoseTable",
    "Views",
    "footprint_overlap",
    "nadir_poses",
    "sequence_information",
]

_R_NADIR = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def nadir_poses(positions: np.ndarray, yaw_deg: np.ndarray | float = 0.0) -> np.ndarray:
    """positions (P, 3) metres, yaw (P,) or scalar degrees -> T_world_cam (P, 4, 4) of nadir
    cameras (as :func:`sim3d.camera.camera_pose` with pitch 0), vectorised."""
    p = np.asarray(positions, np.float64).reshape(-1, 3)
    yaw = np.radians(np.broadcast_to(np.asarray(yaw_deg, np.float64), p.shape[:1]))
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.zeros((len(p), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    poses = np.zeros((len(p), 4, 4))
    poses[:, :3, :3] = np.einsum("pij,jk->pik", rz, _R_NADIR)
    poses[:, :3, 3] = p
    poses[:, 3, 3] = 1.0
    return poses


def footprint_overlap(
    a: np.ndarray, b: np.ndarray, half_width_per_m: float, ground_z_m: float
) -> np.ndarray:
    """Share of each nadir footprint of positions ``a`` (..., 3) covered by the footprint
    of ``b`` (..., 3) (broadcast), in [0, 1]. Footprints are squares of half width
    ``half_width_per_m * (z - ground_z_m)`` metres (a square-pixel camera's larger side)."""
    ha = half_width_per_m * np.maximum(a[..., 2] - ground_z_m, 1e-6)
    hb = half_width_per_m * np.maximum(b[..., 2] - ground_z_m, 1e-6)
    share = np.ones(np.broadcast_shapes(ha.shape, hb.shape))
    for axis in (0, 1):
        lo = np.maximum(a[..., axis] - ha, b[..., axis] - hb)
        hi = np.minimum(a[..., axis] + ha, b[..., axis] + hb)
        share = share * np.clip(hi - lo, 0.0, None) / (2.0 * ha)
    return share


@dataclass(frozen=True, eq=False)
class Views:
    """Ray casts of P candidate poses: voxel_ids (P, R) int64 (-1 = unknown or miss) and
    unknown (P,) float64 rays ending in unknown space; positions (P, 3) metres."""

    positions: np.ndarray
    voxel_ids: np.ndarray
    unknown: np.ndarray

    def take(self, index: np.ndarray) -> Views:
        return Views(self.positions[index], self.voxel_ids[index], self.unknown[index])


def sequence_information(
    voxel_ids: np.ndarray,
    unknown: np.ndarray,
    uncertainty: np.ndarray,
    train_counts: np.ndarray,
    c_u: float,
    form: Literal["ratio", "discounted"] = "ratio",
    count: Literal["ray", "voxel"] = "ray",
    simulated_count: float = 1.0,
) -> np.ndarray:
    """Information of every waypoint of B paths with forward-simulated training counts.

    voxel_ids (B, H, R) int64, -1 = no voxel; unknown (B, H) unknown rays (already
    discounted for footprint overlap); uncertainty, train_counts (N,) per voxel id;
    c_u the bonus per unknown ray -> (B, H) float64, the module docstring's I of waypoint
    h given that waypoints 0..h-1 of the same path were imaged before it. H = 1 scores
    single poses. Vectorised: one lexsort of the (path, voxel, waypoint) triples.
    """

    def layers(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return uncertainty[v].astype(np.float64), train_counts[v].astype(np.float64)

    return _information(voxel_ids, unknown, layers, c_u, form, count, simulated_count)


def _information(voxel_ids, unknown, layers, c_u, form, count, simulated_count) -> np.ndarray:
    """:func:`sequence_information` with the voxels' layers read by ``layers(ids (n,)) ->
    (uncertainty (n,), training counts (n,)) float64``, only for the voxels seen."""
    ids = np.asarray(voxel_ids, np.int64)
    if ids.ndim != 3:
        raise PathPlanningError(f"voxel_ids must be (B, H, R), got shape {ids.shape}")
    b_n, h_n, r_n = ids.shape
    flat = ids.reshape(-1)
    sel = np.flatnonzero(flat >= 0)
    v = flat[sel]
    bh = sel // r_n  # path * H + waypoint
    u, n = layers(v)
    needs_sort = count == "voxel" or (h_n > 1 and simulated_count > 0)
    if needs_sort and sel.size:
        h = bh % h_n
        g = (bh // h_n) * (int(v.max()) + 1) + v  # (path, voxel) group key
        order = np.lexsort((h, g))
        gs, hs = g[order], h[order]
        k = np.arange(len(order))
        new_g = np.r_[True, gs[1:] != gs[:-1]]
        new_gh = new_g | np.r_[True, hs[1:] != hs[:-1]]
        if count == "voxel":
            # One entry per (path, voxel, waypoint); earlier = distinct earlier waypoints.
            rank = np.cumsum(new_gh)
            g_first = np.maximum.accumulate(np.where(new_g, rank, 0))
            keep = order[new_gh]
            earlier = (rank - g_first)[new_gh].astype(np.float64)
            u, n, bh = u[keep], n[keep], bh[keep]
        else:
            # Rays of earlier waypoints of the same path ending in the same voxel.
            g_start = np.maximum.accumulate(np.where(new_g, k, 0))
            gh_start = np.maximum.accumulate(np.where(new_gh, k, 0))
            earlier = np.empty(len(order), np.float64)
            earlier[order] = gh_start - g_start
        if h_n > 1:
            n = n + simulated_count * earlier
    size = b_n * h_n
    bonus = c_u * np.asarray(unknown, np.float64).reshape(-1)
    if form == "ratio":
        num = np.bincount(bh, weights=u, minlength=size) + bonus
        den = np.bincount(bh, weights=n, minlength=size) + 1.0
        value = num / den
    elif form == "discounted":
        value = np.bincount(bh, weights=u / (n + 1.0), minlength=size) + bonus
    else:
        raise PathPlanningError(f"unknown information form {form!r}; use 'ratio' or 'discounted'")
    return (value / r_n).reshape(b_n, h_n)


@dataclass(frozen=True)
class InformationConfig:
    """How candidate poses are scored (see the module docstring)."""

    form: Literal["ratio", "discounted"] = "ratio"
    """"ratio": (sum u + c_u N_unknown) / (sum n + 1) (the reference's); "discounted":
    sum u / (n + 1) + c_u N_unknown."""
    unknown_bonus: float = 1.0
    """c_u in units of the mean uncertainty of the observed voxels (> 0)."""
    rays: int = 32
    """Rays per image side of the reduced camera (32: 32 x 32 rays per candidate)."""
    count: Literal["ray", "voxel"] = "ray"
    """Sum over rays ("ray") or over the distinct voxels a candidate sees ("voxel")."""
    simulated_count: float = 1.0
    """Training count a ray (or voxel) adds in forward simulation, per image taken."""

    def __post_init__(self) -> None:
        if self.form not in ("ratio", "discounted"):
            raise PathPlanningError(f"form must be 'ratio' or 'discounted', got {self.form!r}")
        if self.count not in ("ray", "voxel"):
            raise PathPlanningError(f"count must be 'ray' or 'voxel', got {self.count!r}")
        if not (math.isfinite(self.unknown_bonus) and self.unknown_bonus > 0):
            raise PathPlanningError(f"unknown_bonus must be > 0, got {self.unknown_bonus}")
        if not 2 <= self.rays <= 400:
            raise PathPlanningError(f"rays must lie in 2..400 per image side, got {self.rays}")
        if not (math.isfinite(self.simulated_count) and self.simulated_count >= 0):
            raise PathPlanningError(f"simulated_count must be >= 0, got {self.simulated_count}")

    def build(self, ctx: PlanningContext) -> InformationModel:
        return InformationModel(self, ctx)


class InformationModel:
    """Scores poses of one mission's context; built by :meth:`InformationConfig.build`.

    Call :meth:`refresh` once per replanning step (it takes the map, a snapshot of the
    mission's simulated counts and c_u), then :meth:`views` and :meth:`score` /
    :meth:`score_paths` as often as needed. Scoring reads the layers of only the voxels
    the views see, from the map itself, so a step's cost does not grow with the map.
    """

    def __init__(self, config: InformationConfig, ctx: PlanningContext) -> None:
        self.config = config
        k = ctx.intrinsics
        self.intrinsics: Intrinsics = k.scaled(config.rays / max(k.width, k.height))
        self.rays = self.intrinsics.width * self.intrinsics.height
        self.half_width_per_m = 0.5 * max(k.width / k.fx, k.height / k.fy)
        self.ground_z_m = ctx.ground_z_m
        self.map = None
        self._simulated = MissionMemory()
        self.c_u = config.unknown_bonus
        self.prior = ctx.unknown_prior
        self.class_counts = (
            None if ctx.class_counts is None else np.asarray(ctx.class_counts, np.float64)
        )

    def refresh(self, vmap, memory: MissionMemory | None = None) -> None:
        """Take the map (its layers are read when scoring), a copy of the mission's
        simulated counts, and set c_u from the map's mean observed uncertainty (O(1))."""
        self.map = vmap
        self._simulated = memory.copy() if memory is not None else MissionMemory()
        mean_u = vmap.mean_observed_uncertainty()
        self.c_u = self.config.unknown_bonus * (mean_u if mean_u > 0 else 1.0)

    def layers(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ids (n,) observed voxel ids -> (uncertainty (n,), training counts (n,) with the
        counts a replay buffer lends to the voxel's class and the mission's simulated
        counts) float64."""
        vmap = self.map
        u = vmap.uncertainty_of(ids).astype(np.float64)
        n = vmap.train_count_of(ids).astype(np.float64)
        if self.class_counts is not None:
            n = n + self.class_counts[vmap.classes_of(ids)]
        if len(self._simulated):
            n = n + self._simulated.count_of(ids)
        return u, n

    def views(
        self,
        vmap,
        positions: np.ndarray,
        yaw_deg: np.ndarray | float = 0.0,
        intrinsics: Intrinsics | None = None,
    ) -> Views:
        """Cast the reduced camera (or ``intrinsics``) from nadir poses at positions (P, 3)
        with yaw (P,) or scalar degrees, in one call."""
        k = intrinsics or self.intrinsics
        p = np.asarray(positions, np.float64).reshape(-1, 3)
        if not len(p):
            return Views(p, np.zeros((0, k.width * k.height), np.int64), np.zeros(0))
        weight = None if self.prior is None else self.prior.relative
        vis = vmap.visible(nadir_poses(p, yaw_deg), k, weight)
        return Views(p, np.asarray(vis.voxel_ids, np.int64), np.asarray(vis.unknown, np.float64))

    def unknown_after(
        self, positions: np.ndarray, unknown: np.ndarray, memory: MissionMemory | None
    ) -> np.ndarray:
        """Unknown rays (B, H) of paths through positions (B, H, 3), discounted by the
        largest footprint share an earlier waypoint (or a pose in ``memory``) covers."""
        pos = np.asarray(positions, np.float64)
        seen = np.zeros(pos.shape[:2])
        h_n = pos.shape[1]
        if h_n > 1:
            pair = footprint_overlap(
                pos[:, :, None], pos[:, None, :], self.half_width_per_m, self.ground_z_m
            )  # (B, H, H): share of k covered by j
            earlier = np.tril(np.ones((h_n, h_n), bool), -1)
            seen = np.max(np.where(earlier, pair, 0.0), axis=2)
        if memory is not None and memory.positions:
            past = np.asarray(memory.positions)[None, None]
            cover = footprint_overlap(pos[:, :, None], past, self.half_width_per_m, self.ground_z_m)
            seen = np.maximum(seen, cover.max(axis=2))
        return np.asarray(unknown, np.float64) * (1.0 - seen)

    def score_paths(self, views: Views, shape: tuple[int, int], memory=None) -> np.ndarray:
        """Information (B, H) of the waypoints of B paths; ``views`` holds the B * H
        waypoints path by path (views.positions reshapes to (B, H, 3))."""
        b_n, h_n = shape
        pos = views.positions.reshape(b_n, h_n, 3)
        unknown = self.unknown_after(pos, views.unknown.reshape(b_n, h_n), memory)
        cfg = self.config
        return _information(
            views.voxel_ids.reshape(b_n, h_n, -1),
            unknown,
            self.layers,
            self.c_u,
            cfg.form,
            cfg.count,
            cfg.simulated_count,
        )

    def pose_table(self, views: Views, memory: MissionMemory | None = None) -> PoseTable:
        """The :class:`PoseTable` of the poses in ``views`` (ratio form only)."""
        if self.config.form != "ratio":
            raise PathPlanningError(
                f"pose tables need form='ratio', this model uses {self.config.form!r}; "
                "score paths with score_paths instead"
            )
        ids = views.voxel_ids
        m_n, r_n = ids.shape
        rows = np.repeat(np.arange(m_n), r_n)
        flat = ids.reshape(-1)
        ok = flat >= 0
        # Columns: the distinct voxels seen (ascending, as voxel ids would be), so the
        # table's cost follows the views, not the map.
        voxels, col = np.unique(flat[ok], return_inverse=True)
        a = sparse.csr_matrix(
            (np.ones(len(col)), (rows[ok], col)), shape=(m_n, max(len(voxels), 1))
        )
        a.sum_duplicates()
        if self.config.count == "voxel":
            a.data[:] = 1.0
        u, n = self.layers(voxels) if len(voxels) else (np.zeros(1), np.zeros(1))
        pos = views.positions
        seen = 1.0 - self.unknown_after(pos[:, None], np.ones((m_n, 1)), memory)[:, 0]
        overlap = footprint_overlap(
            pos[:, None], pos[None, :], self.half_width_per_m, self.ground_z_m
        )
        return PoseTable(
            sum_u=a @ u,
            sum_n=a @ n,
            unknown=np.asarray(views.unknown, np.float64),
            seen=seen,
            pair_counts=(a @ a.T).toarray(),
            overlap=overlap,
            c_u=self.c_u,
            rays=r_n,
            simulated_count=self.config.simulated_count,
        )

    def score(self, views: Views, memory=None) -> np.ndarray:
        """Information (P,) of single poses."""
        return self.score_paths(views, (len(views.positions), 1), memory)[:, 0]


@dataclass(frozen=True, eq=False)
class PoseTable:
    """Fast path values over a fixed set of M poses, for the ratio form.

    In the ratio form the simulated counts enter only the denominator's sum, which is
    linear in them: with A (M, N) the rays (``count="ray"``) or distinct voxels
    (``count="voxel"``) of each pose per voxel, the counts that pose j adds to the rays of
    pose k sum to ``simulated_count * C[k, j]``, ``C = A A^T``. So a path's values need only
    per-pose sums and the pair tables, and equal :meth:`InformationModel.score_paths` of the
    same poses exactly.

    sum_u, sum_n (M,) per-pose sums; unknown (M,) unknown rays; seen (M,) the largest share
    of each pose's footprint covered by the mission's earlier images; pair_counts (M, M) C;
    overlap (M, M) share of pose k's footprint covered by pose j's; c_u, rays (R),
    simulated_count as in the model.
    """

    sum_u: np.ndarray
    sum_n: np.ndarray
    unknown: np.ndarray
    seen: np.ndarray
    pair_counts: np.ndarray
    overlap: np.ndarray
    c_u: float
    rays: int
    simulated_count: float

    def path_values(self, poses: np.ndarray) -> np.ndarray:
        """poses (B, H) int indices -> information (B, H) of each waypoint given the earlier
        ones (the module docstring's sequences)."""
        p = np.asarray(poses, np.int64)
        if p.ndim != 2:
            raise PathPlanningError(f"poses must be (B, H) indices, got shape {p.shape}")
        h_n = p.shape[1]
        den = self.sum_n[p] + 1.0
        seen = self.seen[p].copy()
        for k in range(1, h_n):
            earlier = p[:, :k]
            den[:, k] += self.simulated_count * self.pair_counts[p[:, k, None], earlier].sum(1)
            seen[:, k] = np.maximum(seen[:, k], self.overlap[p[:, k, None], earlier].max(1))
        unknown = self.unknown[p] * (1.0 - seen)
        return (self.sum_u[p] + self.c_u * unknown) / den / self.rays


class MissionMemory:
    """The images a mission has taken so far: simulated training counts of the voxels they
    saw (sparse: sorted voxel ids and their counts, so recording and looking up cost what
    the images saw, not what the map holds) and the positions (for the footprint discount
    of unknown space)."""

    def __init__(self) -> None:
        self.ids = np.zeros(0, np.int64)
        """Voxel ids (k,) with simulated counts, ascending."""
        self.counts = np.zeros(0, np.float64)
        """Their simulated counts (k,)."""
        self.positions: list[np.ndarray] = []

    def __len__(self) -> int:
        return len(self.ids)

    def copy(self) -> MissionMemory:
        out = MissionMemory()
        out.ids, out.counts, out.positions = self.ids, self.counts.copy(), list(self.positions)
        return out

    def count_of(self, ids: np.ndarray) -> np.ndarray:
        """Simulated counts (n,) float64 of voxel ids (n,); 0 for voxels never recorded."""
        ids = np.asarray(ids, np.int64)
        if not len(self.ids):
            return np.zeros(ids.shape)
        at = np.minimum(np.searchsorted(self.ids, ids), len(self.ids) - 1)
        return np.where(self.ids[at] == ids, self.counts[at], 0.0)

    def record(self, views: Views, simulated_count: float, per_voxel: bool) -> None:
        """Remember the image of the single pose in ``views`` (1 pose): each ray (or each
        distinct voxel, ``per_voxel``) adds ``simulated_count`` to its voxel's count."""
        ids = views.voxel_ids.reshape(-1)
        seen, times = np.unique(ids[ids >= 0], return_counts=True)
        if per_voxel:
            times = np.ones_like(times)
        if seen.size:
            merged = np.union1d(self.ids, seen)
            counts = np.zeros(len(merged))
            counts[np.searchsorted(merged, self.ids)] = self.counts
            counts[np.searchsorted(merged, seen)] += simulated_count * times
            self.ids, self.counts = merged, counts
        self.positions.append(np.array(views.positions[0], np.float64))
