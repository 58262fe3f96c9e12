"""Labelling after a mission: who labels which pixels of which collected images.

Strategies: ``full`` dense human labels on every waypoint image; ``semi`` sparse human
labels (region impurity) on waypoint images plus sparse pseudo labels rendered from the map
on every collected image; ``self`` pseudo labels only. The human is simulated by the ground
truth stored with each frame. Pseudo labels are re-rendered for every earlier image after
each mission, from the newest map.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from semial.campaign.config import LabellingConfig
from semial.campaign.frames import FrameStore
from semial.labelling import LabelSelection, human_labels, pseudo_labels
from semial.mapping import VoxelMap
from semial.training import IGNORE_INDEX, LabelledSet, Sample, merge_labels
from sim3d.camera import Intrinsics

__all__ = ["label_by_human", "add_training_counts", "training_set"]


def label_by_human(
    store: FrameStore,
    keys: Iterable[str],
    config: LabellingConfig,
    num_classes: int,
    rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """Human labels (H, W) uint8 (255 = unlabelled) for the waypoint frames among ``keys``."""
    out: dict[str, np.ndarray] = {}
    if config.strategy == "self":
        return out
    dense = config.strategy == "full"
    selection = LabelSelection(alpha=None if dense else config.human_alpha, beta=config.human_beta)
    for key in keys:
        frame = store.load(key)
        if frame.kind != "waypoint":
            continue
        if dense:
            out[key] = frame.labels.copy()
        else:
            out[key] = human_labels(frame.pred, frame.labels, num_classes, selection, rng)
    return out


def add_training_counts(
    vmap: VoxelMap, store: FrameStore, labels: dict[str, np.ndarray], intrinsics: Intrinsics
) -> None:
    """Count every human-labelled pixel into the voxel it shows (the map's M_T layer)."""
    for key, lab in labels.items():
        frame = store.load(key)
        seen = vmap.render(frame.pose, intrinsics)
        ids = seen.voxel_ids[(lab != IGNORE_INDEX) & seen.observed]
        if ids.size:
            vmap.add_train_counts(ids, 1.0)


def training_set(
    store: FrameStore,
    human: dict[str, np.ndarray],
    vmap: VoxelMap,
    config: LabellingConfig,
    intrinsics: Intrinsics,
    rng: np.random.Generator,
) -> LabelledSet:
    """Samples of every stored image with human and/or pseudo labels (``full``: only the
    human-labelled images)."""
    selection = LabelSelection(alpha=config.pseudo_alpha, beta=config.pseudo_beta)
    samples = []
    for key in store.keys():
        frame = store.load(key)
        lab_h = human.get(key)
        if config.strategy == "full":
            if lab_h is not None:
                samples.append(Sample.from_labels(frame.rgb, lab_h))
            continue
        view = vmap.render(frame.pose, intrinsics)
        lab_p = pseudo_labels(view.labels, view.uncertainty, view.observed, selection, rng)
        if lab_h is None:
            lab_h = np.full(frame.labels.shape, IGNORE_INDEX, np.uint8)
        labels, source = merge_labels(lab_h, lab_p)
        if (labels != IGNORE_INDEX).any():
            samples.append(Sample(frame.rgb, labels, source))
    return LabelledSet(samples)
