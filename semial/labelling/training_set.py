"""Labelling after a mission: who labels which pixels of which collected images.

Strategies (as the reference; each a class in :mod:`semial.labelling.strategies`):

* ``full``: dense human labels on every waypoint image; nothing else is trained on;
* ``semi``: sparse human labels (region impurity, alpha scaled with the image area) on the
  waypoint images, and sparse pseudo labels rendered from the map on the in-between
  (stream) images (``pseudo_images = "all"``: on the waypoint images too);
* ``self``: pseudo labels on every collected image, no human label;
* ``clicks``: human labels rendered from the map's answered segments
  (:mod:`semial.labelling.clicks`) on every image that sees one, and sparse pseudo labels on
  the in-between images as ``semi``, drawn among the pixels no answer labels.

The human is simulated by the ground truth stored with each frame. Pseudo labels are
re-rendered for every earlier image after each mission, from the newest map. The map's
training-count layer M_T counts, once per image, every voxel in the field of view of each
image that enters the training set (``clicks``: and every answered voxel once more, in the
mission it was answered).

Human effort in seconds (:func:`human_seconds`) charges each strategy for what its human
did, by the config's :class:`~semial.campaign.config.LabelCostConfig`.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from semial.labelling.config import LabellingConfig
from semial.labelling.selection import pseudo_labels
from semial.labelling.strategies import Strategy, strategy_for
from semial.mapping import VoxelMap
from semial.metrics import IGNORE_INDEX, confusion_matrix
from semial.storage.frames import FrameStore
from semial.training import SOURCE_PSEUDO, LabelledSet, Sample, merge_labels
from sim3d.camera import Intrinsics

__all__ = [
    "add_training_counts",
    "human_seconds",
    "label_by_human",
    "pseudo_confusion",
    "training_set",
]


def _strategy(strategy: Strategy | LabellingConfig) -> Strategy:
    return strategy if isinstance(strategy, Strategy) else strategy_for(strategy)


def label_by_human(
    store: FrameStore,
    keys: Iterable[str],
    strategy: Strategy | LabellingConfig,
    num_classes: int,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """Human labels (H, W) uint8 (IGNORE_INDEX = unlabelled) for the waypoint frames
    among ``keys``, by the strategy (none for ``self``, and for ``clicks``, whose labels
    live in the map)."""
    strategy = _strategy(strategy)
    out: dict[str, np.ndarray] = {}
    if not strategy.labels_waypoints:
        return out
    for key in keys:
        frame = store.load(key)
        if frame.kind != "waypoint":
            continue
        labels = strategy.label_frame(frame, num_classes, rng)
        if labels is not None:
            out[key] = labels
    return out


def add_training_counts(
    vmap: VoxelMap, store: FrameStore, keys: Iterable[str], intrinsics: Intrinsics
) -> int:
    """Add 1 to the training count of every observed voxel in the field of view of each
    stored frame ``keys`` (each voxel once per image); returns the voxels counted."""
    total = 0
    for key in keys:
        seen = vmap.render(store.load(key).pose, intrinsics)
        ids = np.unique(seen.voxel_ids[seen.observed])
        if ids.size:
            vmap.add_train_counts(ids, 1.0)
            total += int(ids.size)
    return total


def human_seconds(
    config: LabellingConfig, human_images: int, human_pixels: int, clicks: int
) -> float:
    """Seconds of human work so far under ``config.strategy``: dense images for ``full``
    (and ``self``, whose human images are its dense warm-up set), sparse pixels for
    ``semi``, answered segments for ``clicks`` (the pixels they label come free)."""
    return strategy_for(config).seconds(config.cost, human_images, human_pixels, clicks)


def training_set(
    store: FrameStore,
    human: dict[str, np.ndarray],
    vmap: VoxelMap,
    strategy: Strategy | LabellingConfig,
    intrinsics: Intrinsics,
    rng: np.random.Generator,
    exclude: set[str] = frozenset(),
) -> tuple[LabelledSet, list[str]]:
    """Samples of every stored image that gets labels under the strategy (see the module
    docstring), with their keys in the same order; the images ``exclude`` names (held out
    for validation) are never in it. ``clicks`` takes its human labels from the map's fixed
    human classes, not from ``human``."""
    strategy = _strategy(strategy)
    samples, keys = [], []
    for key in store.keys():
        if key in exclude:
            continue
        frame = store.load(key)
        view = vmap.render(frame.pose, intrinsics) if strategy.needs_map_view else None
        lab_h = strategy.human_of(key, human, view, vmap)
        if not strategy.wants_pseudo(frame.kind, lab_h is not None):
            if lab_h is not None and (lab_h != IGNORE_INDEX).any():
                samples.append(Sample.from_labels(frame.rgb, lab_h))
                keys.append(key)
            continue
        selection = strategy.pseudo_selection(frame.labels.size)
        if view is None:
            view = vmap.render(frame.pose, intrinsics)
        candidates = strategy.pseudo_candidates(view, lab_h)
        lab_p = pseudo_labels(view.labels, view.uncertainty, candidates, selection, rng)
        if lab_h is None:
            lab_h = np.full(frame.labels.shape, IGNORE_INDEX, np.uint8)
        labels, source = merge_labels(lab_h, lab_p)
        if (labels != IGNORE_INDEX).any():
            samples.append(Sample(frame.rgb, labels, source))
            keys.append(key)
    return LabelledSet(samples), keys


def pseudo_confusion(
    train_data: LabelledSet, keys: list[str], store: FrameStore, num_classes: int
) -> np.ndarray:
    """(K, K) int64 confusion of the pseudo labels in ``train_data`` (samples of the stored
    frames ``keys``, in order) against the frames' ground truth: rows the true class, columns
    the pseudo label. A measurement only (the simulator's truth never reaches training)."""
    conf = np.zeros((num_classes, num_classes), np.int64)
    for sample, key in zip(train_data, keys, strict=True):
        mine = sample.source == SOURCE_PSEUDO
        if mine.any():
            truth = np.where(mine, store.load(key).labels, IGNORE_INDEX)
            conf += confusion_matrix(truth, np.where(mine, sample.labels, 0), num_classes)
    return conf
