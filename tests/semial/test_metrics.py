"""Tests of semial.metrics: every value below is worked out by hand in the comments."""

import math

import numpy as np
import pytest

from semial.metrics import (
    IGNORE_INDEX,
    confusion_matrix,
    expected_calibration_error,
    iou_per_class,
    mean_iou,
    pixel_accuracy,
    score,
)

# ground truth / prediction of a 2x2 image, K = 3, one ignored pixel
LABELS = np.array([[0, 1], [1, IGNORE_INDEX]], np.uint8)
PRED = np.array([[0, 0], [1, 1]], np.uint8)


def test_confusion_matrix_by_hand():
    # gt 0 -> pred 0; gt 1 -> pred 0 and pred 1; the ignored pixel (pred 1) is not counted
    conf = confusion_matrix(LABELS, PRED, 3)
    np.testing.assert_array_equal(conf, [[1, 0, 0], [1, 1, 0], [0, 0, 0]])
    assert conf.dtype == np.int64


def test_confusion_matrices_add_over_images():
    both = confusion_matrix(np.stack([LABELS, LABELS]), np.stack([PRED, PRED]), 3)
    np.testing.assert_array_equal(both, 2 * confusion_matrix(LABELS, PRED, 3))


def test_iou_miou_and_accuracy_by_hand():
    conf = confusion_matrix(LABELS, PRED, 3)
    # class 0: TP 1, FP 1 (a gt-1 pixel predicted 0), FN 0 -> 1/2
    # class 1: TP 1, FP 0, FN 1 -> 1/2; class 2 absent from both -> NaN
    iou = iou_per_class(conf)
    np.testing.assert_allclose(iou[:2], [0.5, 0.5])
    assert math.isnan(iou[2])
    # the absent class is not averaged in as 0 (which would give 1/3)
    assert mean_iou(conf) == pytest.approx(0.5)
    assert pixel_accuracy(conf) == pytest.approx(2 / 3)


def test_class_only_in_prediction_counts_with_iou_zero():
    # gt [0, 0], pred [0, 2]: class 0 TP 1, FN 1 -> 1/2; class 2 FP 1 -> 0; class 1 absent
    conf = confusion_matrix(np.array([0, 0], np.uint8), np.array([0, 2], np.uint8), 3)
    iou = iou_per_class(conf)
    assert iou[0] == pytest.approx(0.5) and iou[2] == 0.0 and math.isnan(iou[1])
    assert mean_iou(conf) == pytest.approx(0.25)


def test_empty_evaluation_is_nan_not_a_score():
    conf = confusion_matrix(np.full((2, 2), IGNORE_INDEX, np.uint8), PRED, 3)
    assert conf.sum() == 0
    assert math.isnan(mean_iou(conf)) and math.isnan(pixel_accuracy(conf))


def test_ids_out_of_range_are_errors():
    with pytest.raises(ValueError, match="outside 0..2"):
        confusion_matrix(np.array([3], np.uint8), np.array([0], np.uint8), 3)
    with pytest.raises(ValueError, match="pred has ids outside"):
        confusion_matrix(np.array([0], np.uint8), np.array([5], np.uint8), 3)


def test_ece_by_hand_excludes_ignored_pixels():
    probs = np.array([[0.9, 0.1], [0.9, 0.1], [0.6, 0.4], [0.2, 0.8]])
    labels = np.array([0, 1, 0, IGNORE_INDEX], np.uint8)
    # bin (0.867, 0.933]: 2 pixels, confidence 0.9, accuracy 1/2 -> |0.5 - 0.9| = 0.4
    # bin (0.533, 0.6]:  1 pixel, confidence 0.6, accuracy 1   -> |1 - 0.6|   = 0.4
    # ECE = 2/3 * 0.4 + 1/3 * 0.4 = 0.4 (counting the ignored pixel as wrong would give 0.5)
    assert expected_calibration_error(probs, labels) == pytest.approx(0.4)
    assert math.isnan(expected_calibration_error(probs[:0], labels[:0]))


def test_ece_of_a_perfectly_calibrated_bin_is_zero():
    # four pixels with confidence 0.75, three of them right
    probs = np.tile([0.75, 0.25], (4, 1))
    assert expected_calibration_error(probs, np.array([0, 0, 0, 1])) == pytest.approx(0.0)


def test_score_bundles_everything():
    probs = np.zeros((2, 2, 3))
    probs[..., 0] = [[0.8, 0.7], [0.1, 0.1]]
    probs[..., 1] = [[0.2, 0.3], [0.9, 0.9]]
    s = score(LABELS, probs)  # argmax = PRED
    assert s.miou == pytest.approx(0.5) and s.accuracy == pytest.approx(2 / 3)
    # bins: 0.8 right, 0.7 wrong, 0.9 right -> (1/3)(0.2) + (1/3)(0.7) + (1/3)(0.1)
    assert s.ece == pytest.approx((0.2 + 0.7 + 0.1) / 3)
    d = s.to_dict()
    assert d["confusion"] == [[1, 0, 0], [1, 1, 0], [0, 0, 0]] and len(d["iou"]) == 3
