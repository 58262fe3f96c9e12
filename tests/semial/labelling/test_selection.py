import tracemalloc

import numpy as np
import pytest

from semial.labelling.selection import (
    IGNORE_INDEX,
    LabelSelection,
    human_labels,
    pseudo_labels,
    region_impurity,
    select_top_then_random,
)


def test_region_impurity_hand_computed():
    pred = np.zeros((4, 4), np.uint8)
    pred[:, 2:] = 1
    h = region_impurity(pred, 2)
    # Interior pixel (1, 1): window cols 0..2 -> 6 of class 0, 3 of class 1.
    expected = -(6 / 9 * np.log(6 / 9) + 3 / 9 * np.log(3 / 9))
    assert h[1, 1] == pytest.approx(expected, rel=1e-5)
    # Corner (0, 0): window of 4 pixels, all class 0 -> pure.
    assert h[0, 0] == 0
    # Border pixel (0, 1): 6 pixels, 4 of class 0 and 2 of class 1.
    assert h[0, 1] == pytest.approx(-(4 / 6 * np.log(4 / 6) + 2 / 6 * np.log(2 / 6)), rel=1e-5)
    # (1, 3): window cols 2..3, all class 1 -> pure.
    assert h[1, 3] == 0


def test_select_top_then_random_picks_from_the_top():
    rng = np.random.default_rng(0)
    scores = np.arange(100, dtype=np.float32).reshape(10, 10)
    mask = select_top_then_random(scores, LabelSelection(alpha=5, beta=0.1), rng)
    assert mask.sum() == 5
    assert scores[mask].min() >= 90
    low = select_top_then_random(scores, LabelSelection(alpha=5, beta=0.1), rng, highest=False)
    assert scores[low].max() <= 9


def test_selection_is_seeded_and_respects_candidates():
    scores = np.random.default_rng(1).random((50, 50))
    cand = np.zeros((50, 50), bool)
    cand[:10] = True
    sel = LabelSelection(alpha=20, beta=0.5)
    a = select_top_then_random(scores, sel, np.random.default_rng(3), cand)
    b = select_top_then_random(scores, sel, np.random.default_rng(3), cand)
    np.testing.assert_array_equal(a, b)
    assert a.sum() == 20 and not a[10:].any()
    dense = select_top_then_random(
        scores, LabelSelection(alpha=None), np.random.default_rng(0), cand
    )
    assert dense.sum() == 500


def test_human_labels_come_from_truth_on_class_borders():
    pred = np.zeros((40, 40), np.uint8)
    pred[:, 20:] = 1
    truth = pred.copy()
    truth[0, :] = IGNORE_INDEX
    scores = region_impurity(pred, 2)
    out = human_labels(scores, truth, LabelSelection(alpha=30, beta=0.05), np.random.default_rng(0))
    sel = out != IGNORE_INDEX
    assert sel.sum() == 30
    np.testing.assert_array_equal(out[sel], truth[sel])
    cols = np.nonzero(sel)[1]
    assert np.all((cols >= 19) & (cols <= 20))  # the impure border columns
    assert not sel[0].any()


def test_pseudo_labels_prefer_low_map_uncertainty():
    labels = np.full((20, 20), 3, np.uint8)
    unc = np.tile(np.linspace(0, 1, 20, dtype=np.float32), (20, 1))
    observed = np.ones((20, 20), bool)
    observed[:, :2] = False
    out = pseudo_labels(
        labels, unc, observed, LabelSelection(alpha=10, beta=0.1), np.random.default_rng(0)
    )
    sel = out != IGNORE_INDEX
    assert sel.sum() == 10 and np.all(out[sel] == 3)
    assert np.all(np.nonzero(sel)[1] <= 3) and not sel[:, :2].any()


def test_selection_memory_on_a_400px_image_is_a_few_mb():
    rng = np.random.default_rng(0)
    pred = rng.integers(0, 6, (400, 400)).astype(np.uint8)
    truth = pred.copy()
    tracemalloc.start()
    human_labels(region_impurity(pred, 6), truth, LabelSelection(), rng)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 8 * 2**20


def test_bad_selection_settings():
    with pytest.raises(ValueError, match="beta"):
        LabelSelection(beta=0)
    with pytest.raises(ValueError, match="alpha"):
        LabelSelection(alpha=0)
