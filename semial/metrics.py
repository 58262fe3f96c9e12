"""Segmentation metrics: confusion matrix, IoU, pixel accuracy and calibration error.

All functions take ground-truth label ids (any shape, uint8 or int, ``IGNORE_INDEX`` = 255
for unlabelled pixels) and exclude ignored pixels everywhere. Two defects of the reference
code are avoided on purpose: mIoU averages only over the classes that occur in the ground
truth or the prediction (an absent class is not averaged in as IoU 0), and the expected
calibration error never counts ignored pixels.

Confusion matrices of several images add up, so a data set is scored by summing per-image
matrices and calling ``iou_per_class`` / ``mean_iou`` / ``pixel_accuracy`` once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "IGNORE_INDEX",
    "SegmentationScores",
    "confusion_matrix",
    "expected_calibration_error",
    "iou_per_class",
    "mean_iou",
    "pixel_accuracy",
    "score",
]

IGNORE_INDEX = 255
"""Label id of unlabelled pixels; losses and metrics skip them. The one definition in semial."""

ECE_BINS = 15
"""Default number of equal-width confidence bins of the expected calibration error."""


def _check_labels(labels: np.ndarray, num_classes: int, what: str) -> np.ndarray:
    labels = np.asarray(labels)
    if not np.issubdtype(labels.dtype, np.integer):
        raise TypeError(f"{what} must hold integer class ids, got dtype {labels.dtype}")
    bad = (labels != IGNORE_INDEX) & ((labels < 0) | (labels >= num_classes))
    if bad.any():
        raise ValueError(
            f"{what} has {int(bad.sum())} pixels with ids outside 0..{num_classes - 1} "
            f"(e.g. {int(labels[bad].flat[0])}); pass the right num_classes or map them to "
            f"{IGNORE_INDEX} (ignore)"
        )
    return labels


def confusion_matrix(labels: np.ndarray, pred: np.ndarray, num_classes: int) -> np.ndarray:
    """Confusion matrix of a prediction.

    labels (...) ground-truth ids, ``IGNORE_INDEX`` excluded; pred (...) predicted ids of the
    same shape, 0..K-1 -> (K, K) int64 counts, row = ground truth, column = prediction.
    """
    labels = _check_labels(labels, num_classes, "labels")
    pred = np.asarray(pred)
    if pred.shape != labels.shape:
        raise ValueError(f"pred has shape {pred.shape} but labels have shape {labels.shape}")
    keep = labels != IGNORE_INDEX
    gt = labels[keep].astype(np.int64)
    pr = pred[keep].astype(np.int64)
    if pr.size and (pr.min() < 0 or pr.max() >= num_classes):
        raise ValueError(f"pred has ids outside 0..{num_classes - 1}; pass the model's class count")
    counts = np.bincount(gt * num_classes + pr, minlength=num_classes * num_classes)
    return counts.reshape(num_classes, num_classes)


def iou_per_class(confusion: np.ndarray) -> np.ndarray:
    """confusion (K, K) -> (K,) float64 IoU = TP / (TP + FP + FN); NaN for a class that is
    absent from both ground truth and prediction."""
    confusion = np.asarray(confusion, np.float64)
    tp = np.diag(confusion)
    union = confusion.sum(axis=0) + confusion.sum(axis=1) - tp
    iou = np.full(tp.shape, np.nan)
    np.divide(tp, union, out=iou, where=union > 0)
    return iou


def mean_iou(confusion: np.ndarray) -> float:
    """confusion (K, K) -> mean IoU over the classes present in ground truth or prediction.

    NaN when the matrix is empty (no labelled pixel), so that an empty evaluation never
    looks like a score.
    """
    iou = iou_per_class(confusion)
    present = ~np.isnan(iou)
    return float(iou[present].mean()) if present.any() else float("nan")


def pixel_accuracy(confusion: np.ndarray) -> float:
    """confusion (K, K) -> fraction of labelled pixels predicted correctly; NaN if empty."""
    confusion = np.asarray(confusion)
    total = confusion.sum()
    return float(np.trace(confusion) / total) if total > 0 else float("nan")


def expected_calibration_error(
    probs: np.ndarray, labels: np.ndarray, num_bins: int = ECE_BINS
) -> float:
    """Expected calibration error of class probabilities.

    probs (..., K) float class probabilities; labels (...) ids with ``IGNORE_INDEX`` excluded
    -> ECE = sum_b (n_b / n) |accuracy_b - confidence_b| over ``num_bins`` equal-width bins
    of the confidence max_k p_k, bin b covering (b / B, (b + 1) / B]. NaN if no labelled pixel.
    """
    probs = np.asarray(probs)
    labels = _check_labels(labels, probs.shape[-1], "labels")
    if probs.shape[:-1] != labels.shape:
        raise ValueError(
            f"probs have shape {probs.shape}; expected labels shape + (K,), labels are "
            f"{labels.shape}"
        )
    keep = labels != IGNORE_INDEX
    p = probs[keep].astype(np.float64)
    gt = labels[keep]
    if gt.size == 0:
        return float("nan")
    confidence = p.max(axis=1)
    correct = (p.argmax(axis=1) == gt).astype(np.float64)
    bins = np.clip(np.ceil(confidence * num_bins).astype(np.int64) - 1, 0, num_bins - 1)
    conf_sum = np.bincount(bins, weights=confidence, minlength=num_bins)
    acc_sum = np.bincount(bins, weights=correct, minlength=num_bins)
    return float(np.abs(acc_sum - conf_sum).sum() / gt.size)


@dataclass(frozen=True)
class SegmentationScores:
    """Scores of a prediction against ground truth (see ``score``)."""

    miou: float
    """Mean IoU over classes present in ground truth or prediction."""
    accuracy: float
    """Pixel accuracy over labelled pixels."""
    iou: tuple[float, ...]
    """Per-class IoU, NaN for classes absent from both."""
    ece: float
    """Expected calibration error over labelled pixels."""
    confusion: np.ndarray
    """(K, K) int64 confusion matrix, row = ground truth."""

    def to_dict(self) -> dict:
        """Plain data (for TOML / metrics tables); the confusion matrix as nested lists."""
        return {
            "miou": self.miou,
            "accuracy": self.accuracy,
            "iou": list(self.iou),
            "ece": self.ece,
            "confusion": self.confusion.tolist(),
        }


def score(labels: np.ndarray, probs: np.ndarray, num_bins: int = ECE_BINS) -> SegmentationScores:
    """labels (...) ids, probs (..., K) probabilities -> all scores of the argmax prediction."""
    probs = np.asarray(probs)
    conf = confusion_matrix(labels, probs.argmax(axis=-1), probs.shape[-1])
    return SegmentationScores(
        miou=mean_iou(conf),
        accuracy=pixel_accuracy(conf),
        iou=tuple(float(v) for v in iou_per_class(conf)),
        ece=expected_calibration_error(probs, labels, num_bins),
        confusion=conf,
    )
