"""Sparse label selection: scoring pixels is separate from selecting them.

Human labels: region impurity of the predicted classes (entropy of the class histogram in a
3 x 3 window, Xie et al. 2022) scores each pixel; the top ``beta`` % are kept and ``alpha``
pixels drawn uniformly at random among them (Shin et al. 2021; the reference's alpha = 1000,
beta = 5 %). Pseudo labels: the map's uncertainty rendered at the image pose; the ``beta`` %
lowest among observed pixels, then ``alpha`` at random.

Memory stays at a few (H, W) arrays: the window histogram is built one class at a time.

``alpha`` is the reference's count for its 400 x 400 px images; :func:`scaled_alpha` scales it
with the image area, so that a sparse image gets the same share of labelled pixels
(1000 / 160000 = 0.625 %) at any image size.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from semial.metrics import IGNORE_INDEX

__all__ = [
    "IGNORE_INDEX",
    "LabelSelection",
    "region_impurity",
    "scaled_alpha",
    "select_top_then_random",
    "human_labels",
    "pseudo_labels",
]


REFERENCE_IMAGE_PIXELS = 400 * 400
"""Pixels of the reference's images, for which its alpha = 1000 was chosen."""


def scaled_alpha(alpha: int, image_pixels: int) -> int:
    """``alpha`` pixels per 400 x 400 image -> the same share for ``image_pixels``, >= 1."""
    return max(1, round(alpha * image_pixels / REFERENCE_IMAGE_PIXELS))


@dataclass(frozen=True)
class LabelSelection:
    """How many pixels to label per image: the top ``beta`` fraction, then ``alpha`` of them.

    ``alpha = None`` labels every pixel (dense labels, the ``full`` strategy).
    """

    alpha: int | None = 1000
    """Pixels drawn at random per image (None = all pixels, dense)."""
    beta: float = 0.05
    """Fraction of best-scored pixels to draw from (0 < beta <= 1)."""

    def __post_init__(self) -> None:
        if not 0 < self.beta <= 1:
            raise ValueError(f"beta is a fraction in (0, 1], got {self.beta}")
        if self.alpha is not None and self.alpha < 1:
            raise ValueError(f"alpha must be a positive pixel count or None, got {self.alpha}")


def region_impurity(pred: np.ndarray, num_classes: int, window: int = 3) -> np.ndarray:
    """pred (H, W) predicted class ids (IGNORE_INDEX or any id >= num_classes where the
    pixel is invalid) -> (H, W) float32 entropy (nats) of the class histogram of the valid
    pixels in a ``window`` x ``window`` neighbourhood (windows shrink at the border and
    around invalid pixels; a window without valid pixels scores 0)."""
    if pred.ndim != 2:
        raise ValueError(f"pred must be an (H, W) class-id image, got shape {pred.shape}")
    valid = (pred < num_classes).astype(np.float32)
    total = cv2.boxFilter(
        valid, -1, (window, window), normalize=False, borderType=cv2.BORDER_CONSTANT
    )
    total = np.maximum(total, 1.0)
    entropy = np.zeros(pred.shape, np.float32)
    for k in range(num_classes):
        counts = cv2.boxFilter(
            (pred == k).astype(np.float32),
            -1,
            (window, window),
            normalize=False,
            borderType=cv2.BORDER_CONSTANT,
        )
        p = counts / total
        with np.errstate(divide="ignore", invalid="ignore"):
            entropy -= np.where(p > 0, p * np.log(p), 0.0).astype(np.float32)
    return entropy


def select_top_then_random(
    scores: np.ndarray,
    selection: LabelSelection,
    rng: np.random.Generator,
    candidates: np.ndarray | None = None,
    highest: bool = True,
) -> np.ndarray:
    """scores (H, W) -> (H, W) bool mask of the selected pixels.

    Among ``candidates`` (default all), keep the ``beta`` fraction with the highest (or,
    with ``highest=False``, lowest) scores, then draw ``alpha`` of them uniformly at random.
    """
    flat = scores.ravel()
    idx = np.flatnonzero(candidates.ravel()) if candidates is not None else np.arange(flat.size)
    mask = np.zeros(flat.size, bool)
    if idx.size == 0:
        return mask.reshape(scores.shape)
    if selection.alpha is None:
        mask[idx] = True
        return mask.reshape(scores.shape)
    keep = max(1, int(np.ceil(selection.beta * idx.size)))
    values = flat[idx] if highest else -flat[idx]
    if keep < idx.size:
        # Ties broken at random so that flat score regions do not favour the image top.
        order = rng.permutation(idx.size)
        top = order[np.argpartition(-values[order], keep - 1)[:keep]]
    else:
        top = np.arange(idx.size)
    chosen = rng.choice(top, size=min(selection.alpha, top.size), replace=False)
    mask[idx[chosen]] = True
    return mask.reshape(scores.shape)


def human_labels(
    scores: np.ndarray,
    truth: np.ndarray,
    selection: LabelSelection,
    rng: np.random.Generator,
) -> np.ndarray:
    """Sparse human labels: (H, W) uint8, the annotator's (= ground truth) class where
    ``selection`` picks by the (H, W) ``scores`` (highest first; the reference scores by
    :func:`region_impurity` of the prediction), IGNORE_INDEX elsewhere. Pixels whose truth
    is IGNORE_INDEX are never selected. How pixels are scored and how they are selected
    are apart: a strategy of its own passes its own scores."""
    if scores.shape != truth.shape:
        raise ValueError(f"scores {scores.shape} and truth {truth.shape} differ in shape")
    mask = select_top_then_random(scores, selection, rng, candidates=truth != IGNORE_INDEX)
    return np.where(mask, truth, IGNORE_INDEX).astype(np.uint8)


def pseudo_labels(
    map_labels: np.ndarray,
    map_uncertainty: np.ndarray,
    observed: np.ndarray,
    selection: LabelSelection,
    rng: np.random.Generator,
) -> np.ndarray:
    """Sparse pseudo labels from a map rendering: (H, W) uint8 map class where selected
    (lowest map uncertainty among observed pixels), IGNORE_INDEX elsewhere."""
    candidates = observed & (map_labels != IGNORE_INDEX) & np.isfinite(map_uncertainty)
    mask = select_top_then_random(map_uncertainty, selection, rng, candidates, highest=False)
    return np.where(mask, map_labels, IGNORE_INDEX).astype(np.uint8)
