"""Labelling settings: which strategy labels after each mission, how many sparse labels it
draws, what the simulated annotator of ``clicks`` does, and what a label costs.

The strategy name is checked against the registry (:mod:`semial.labelling.strategies`) by
the campaign config that holds these settings, so this module imports no strategy.
"""

from __future__ import annotations

from dataclasses import field
from typing import Annotated, Literal

from pydantic import Field
from pydantic.dataclasses import dataclass

from semial.config_io import STRICT
from semial.mapping import SEGMENT_SCORES, SegmentConfig

__all__ = ["ClickConfig", "LabelCostConfig", "LabellingConfig"]

Fraction = Annotated[float, Field(ge=0.0, le=1.0)]


@dataclass(frozen=True, config=STRICT)
class ClickConfig:
    """Strategy ``clicks``: after each mission the map is cut into segments
    (:mod:`semial.mapping.segments`), the best-scored ones are shown to the simulated
    annotator, and each answer (one click) fixes the class of a segment's voxels
    (:mod:`semial.labelling.clicks`)."""

    per_mission: Annotated[int, Field(ge=0)] = 25
    """Click budget of each mission: segments answered after it."""
    score: Literal[SEGMENT_SCORES] = "uncertainty"
    """Which segments are shown first: highest mean model uncertainty, highest region
    impurity at the border, largest, or at random (the last three are baselines)."""
    min_voxels: Annotated[int, Field(ge=1)] = 20
    """Segments with fewer voxels are not shown (slivers of a size split, noise)."""
    confusion_rate: Fraction = 0.0
    """Chance that the annotator answers a wrong class (uniform among the others), seeded."""
    segments: SegmentConfig = field(default_factory=SegmentConfig)
    """How the map is cut into segments."""


@dataclass(frozen=True, config=STRICT)
class LabelCostConfig:
    """Seconds of human work per label, applied to every strategy (reported as
    ``human_seconds``): ``full`` and ``self``'s warm-up pay ``dense_image_s`` per image,
    ``semi`` pays ``pixel_s`` per sparse pixel, ``clicks`` pays ``click_s`` per answer (the
    pixels an answer labels in every image that sees the segment come free).

    Defaults from published annotation studies: a dense Cityscapes image took "more than
    1.5 h on average" to annotate and check (Cordts et al., "The Cityscapes Dataset for
    Semantic Urban Scene Understanding", CVPR 2016), so 5400 s per image; pointing at an
    object of a named class took about 2.4 s per point (Bearman et al., "What's the Point:
    Semantic Segmentation with Point Supervision", ECCV 2016, against 239.7 s for a fully
    labelled PASCAL VOC image), taken both for a sparse pixel label (the annotator names the
    class of a shown pixel) and for a click (the annotator names the class of a shown
    segment). Cityscapes images are 2048 x 1024 px of street scenes; an aerial image of a
    few classes is quicker to label densely, so set ``dense_image_s`` for your data.
    """

    dense_image_s: Annotated[float, Field(ge=0.0)] = 5400.0
    """Seconds per densely labelled image (Cordts et al. 2016: > 1.5 h)."""
    pixel_s: Annotated[float, Field(ge=0.0)] = 2.4
    """Seconds per sparse human pixel label (Bearman et al. 2016: ~2.4 s per point)."""
    click_s: Annotated[float, Field(ge=0.0)] = 2.4
    """Seconds per click, one answered segment (as a point label)."""

    def seconds(self, dense_images: int, sparse_pixels: int, clicks: int) -> float:
        """Human seconds of ``dense_images`` dense images, ``sparse_pixels`` sparse pixel
        labels and ``clicks`` answered segments."""
        return (
            dense_images * self.dense_image_s + sparse_pixels * self.pixel_s + clicks * self.click_s
        )


@dataclass(frozen=True, config=STRICT)
class LabellingConfig:
    """Who labels what after each mission."""

    strategy: Annotated[str, Field(min_length=1)] = "semi"
    """A registered strategy (:mod:`semial.labelling.strategies`): ``full`` dense human
    labels; ``semi`` sparse human + sparse pseudo; ``self`` pseudo labels only, after an
    in-domain warm-up on a few dense human-labelled images; ``clicks`` one-click labels of
    map segments (``clicks``) + sparse pseudo as ``semi``."""
    human_alpha: Annotated[int, Field(ge=1)] = 1000
    """Sparse human labels: pixels drawn at random from the top human_beta, per 400 x 400 px
    image (the reference's 1000 = 0.625 %); scaled with the image area."""
    human_beta: Annotated[float, Field(gt=0.0, le=1.0)] = 0.05
    """Fraction of pixels with the highest region impurity to draw human labels from."""
    pseudo_alpha: Annotated[int, Field(ge=1)] = 1000
    """Sparse pseudo labels: pixels drawn from the lowest-uncertainty pseudo_beta, per
    400 x 400 px image; scaled with the image area."""
    pseudo_beta: Annotated[float, Field(gt=0.0, le=1.0)] = 0.05
    """Fraction of observed pixels with the lowest map uncertainty to draw pseudo labels from."""
    pseudo_images: Literal["in_between", "all"] = "in_between"
    """``semi`` and ``clicks``: which images get pseudo labels: the in-between (stream)
    images only (the reference), or also the waypoint images."""
    self_warmup_images: Annotated[int, Field(ge=1)] = 8
    """``self`` only: dense human-labelled images (random poses in the flown area) used to
    adapt the pre-trained model before the first mission; counted as label cost."""
    self_pseudo: Literal["sparse", "dense"] = "dense"
    """``self`` only: ``dense``, every observed pixel gets the map's label, as the
    reference's self-supervised baseline renders "pixel-wise" pseudo labels; ``sparse``
    (what ``self`` did before issue 44), pseudo labels as ``semi`` draws them
    (``pseudo_alpha`` of the ``pseudo_beta`` lowest map uncertainty), which on the places
    world are 90 % building and clutter and made ``self`` unlearn its warm-up
    (docs/results/retraining/)."""
    self_keep_warmup: bool = False
    """``self`` only: the warm-up's dense human images join every re-training (they are
    paid for already); False: re-trainings see pseudo labels only."""
    clicks: ClickConfig = field(default_factory=ClickConfig)
    """``clicks`` only: the click budget, which segments are shown, the annotator's errors."""
    cost: LabelCostConfig = field(default_factory=LabelCostConfig)
    """Seconds of human work per label, for the ``human_seconds`` of every strategy."""
