"""Labelling strategies as objects: what differs between ``full``, ``semi``, ``self`` and
``clicks`` lives in one class each, and the campaign asks its strategy instead of branching
on a name.

A strategy decides, after each mission:

* which waypoint images a human labels and how (:meth:`Strategy.label_frame`; ``semi``'s
  pixels by :meth:`Strategy.pixel_scores`, region impurity);
* whether the human also answers questions on the map (:meth:`Strategy.answer_segments`,
  ``clicks``);
* for each stored image of the training set, its human labels (:meth:`Strategy.human_of`)
  and whether, and where, it gets sparse pseudo labels from the map
  (:meth:`Strategy.wants_pseudo`, :meth:`Strategy.pseudo_candidates`);
* what the human's work counted (:meth:`Strategy.labelled_pixels`) and cost in seconds
  (:meth:`Strategy.seconds`);
* and before the first mission whether the model warms up on a few dense in-domain images
  (:attr:`Strategy.warms_up`, ``self``).

Adding a strategy is one class in a module of its own, named in a config as
``"module:Class"`` or declared as a ``semial.strategies`` entry point; semial's own are
registered with :func:`register_strategy` (:mod:`semial.registry`, docs/how-to/extend.md).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from semial.labelling.clicks import Answers, answer_segments, click_labels
from semial.labelling.config import LabelCostConfig, LabellingConfig
from semial.labelling.selection import (
    LabelSelection,
    human_labels,
    region_impurity,
    scaled_alpha,
)
from semial.mapping import MapRender, VoxelMap
from semial.metrics import IGNORE_INDEX
from semial.registry import Registry
from semial.storage.frames import FrameStore, StoredFrame
from semial.training import SOURCE_HUMAN, LabelledSet
from sim3d.camera import Intrinsics

__all__ = [
    "STRATEGIES",
    "Clicks",
    "Full",
    "Self",
    "Semi",
    "Strategy",
    "register_strategy",
    "strategy_for",
]


class Strategy:
    """The default answers are ``semi``'s where strategies agree; see the module docstring."""

    name: ClassVar[str] = ""
    """The ``labelling.strategy`` value that selects the strategy."""
    description: ClassVar[str] = ""
    """One line for ``semial list strategies``."""
    warms_up: ClassVar[bool] = False
    """Whether the model adapts on ``labelling.self_warmup_images`` dense human-labelled
    images of the flown area before the first mission, and re-trains from that model."""
    labels_waypoints: ClassVar[bool] = True
    """Whether the human labels waypoint images (:meth:`label_frame`) at all."""
    needs_map_view: ClassVar[bool] = False
    """Whether :meth:`human_of` reads the image's rendered map view."""

    def __init__(self, config: LabellingConfig) -> None:
        self.config = config

    def label_frame(
        self, frame: StoredFrame, num_classes: int, rng: np.random.Generator
    ) -> np.ndarray | None:
        """Human labels (H, W) uint8 (IGNORE_INDEX: unlabelled) of one waypoint frame;
        None: the human labels none of its pixels."""
        return None

    def pixel_scores(
        self, frame: StoredFrame, num_classes: int, rng: np.random.Generator
    ) -> np.ndarray:
        """(H, W) float: how much a human label is worth at each pixel of a waypoint frame,
        highest first (``semi`` draws its sparse labels among the ``human_beta`` best):
        the region impurity of the flight's prediction, as the reference."""
        return region_impurity(frame.pred, num_classes)

    def answer_segments(
        self,
        vmap: VoxelMap,
        store: FrameStore,
        intrinsics: Intrinsics,
        rng: np.random.Generator,
    ) -> Answers | None:
        """Questions the human answers on the map after the mission (None: none)."""
        return None

    def human_of(
        self, key: str, human: dict[str, np.ndarray], view: MapRender | None, vmap: VoxelMap
    ) -> np.ndarray | None:
        """The human labels of stored image ``key`` in the training set, or None."""
        return human.get(key)

    def wants_pseudo(self, kind: str, has_human: bool) -> bool:
        """Whether a stored image of this kind ("waypoint", "stream") gets pseudo labels."""
        return self.config.pseudo_images == "all" or (kind == "stream" and not has_human)

    def pseudo_candidates(self, view: MapRender, human: np.ndarray | None) -> np.ndarray:
        """(H, W) bool: the pixels pseudo labels may be drawn among."""
        return view.observed

    def pseudo_selection(self, pixels: int) -> LabelSelection:
        """How many of an image's ``pixels`` pseudo labels are drawn, and among which share
        of the lowest map uncertainty (``pseudo_alpha`` scaled to the image area,
        ``pseudo_beta``)."""
        alpha = scaled_alpha(self.config.pseudo_alpha, pixels)
        return LabelSelection(alpha=alpha, beta=self.config.pseudo_beta)

    def labelled_pixels(self, train_data: LabelledSet, human: dict[str, np.ndarray]) -> list[int]:
        """Human-labelled pixels per human-labelled image so far."""
        return [int((v != IGNORE_INDEX).sum()) for v in human.values()]

    def seconds(self, cost: LabelCostConfig, images: int, pixels: int, clicks: int) -> float:
        """Seconds of human work so far: by default the sparse pixels labelled."""
        return cost.seconds(0, pixels, 0)


STRATEGIES: Registry[Strategy] = Registry("strategy", "semial.strategies", base=Strategy)
"""Strategies by name (:mod:`semial.registry`: ``"module:Class"`` names and the
``semial.strategies`` entry points work too)."""

register_strategy = STRATEGIES.register
"""Class decorator: make ``cls`` selectable as ``labelling.strategy = cls.name``."""


def strategy_for(config: LabellingConfig) -> Strategy:
    """The strategy object of ``config.strategy``."""
    return STRATEGIES.get(config.strategy)(config)


@register_strategy
class Full(Strategy):
    name = "full"
    description = "dense human labels of every waypoint image"

    def label_frame(self, frame, num_classes, rng):
        return frame.labels.copy()

    def wants_pseudo(self, kind, has_human):
        return False

    def seconds(self, cost, images, pixels, clicks):
        return cost.seconds(images, 0, 0)


@register_strategy
class Semi(Strategy):
    name = "semi"
    description = "sparse human labels (region impurity) plus sparse pseudo labels from the map"

    def label_frame(self, frame, num_classes, rng):
        alpha = scaled_alpha(self.config.human_alpha, frame.labels.size)
        selection = LabelSelection(alpha=alpha, beta=self.config.human_beta)
        scores = self.pixel_scores(frame, num_classes, rng)
        return human_labels(scores, frame.labels, selection, rng)


@register_strategy
class Self(Strategy):
    name = "self"
    description = "pseudo labels from the map only, after a small human warm-up set"
    warms_up = True
    labels_waypoints = False

    def wants_pseudo(self, kind, has_human):
        return True

    def pseudo_selection(self, pixels):
        if self.config.self_pseudo == "dense":  # every candidate pixel
            return LabelSelection(alpha=None, beta=1.0)
        return super().pseudo_selection(pixels)

    def seconds(self, cost, images, pixels, clicks):
        return cost.seconds(images, 0, 0)  # its human images: the dense warm-up set


@register_strategy
class Clicks(Strategy):
    name = "clicks"
    description = "one-click human labels of map segments plus sparse pseudo labels"
    labels_waypoints = False  # its human labels live in the map
    needs_map_view = True

    def answer_segments(self, vmap, store, intrinsics, rng):
        return answer_segments(vmap, store, intrinsics, self.config.clicks, rng)

    def human_of(self, key, human, view, vmap):
        return click_labels(view, vmap)  # the map's answered voxels, rendered

    def wants_pseudo(self, kind, has_human):
        return self.config.pseudo_images == "all" or kind == "stream"

    def pseudo_candidates(self, view, human):
        return view.observed & (human == IGNORE_INDEX)  # only where no answer labels

    def labelled_pixels(self, train_data, human):
        return [sample.count(SOURCE_HUMAN) for sample in train_data]

    def seconds(self, cost, images, pixels, clicks):
        return cost.seconds(0, 0, clicks)  # the pixels its answers label come free
