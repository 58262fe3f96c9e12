"""Tests of semial.analysis.power: intervals, power and verdicts on cases whose answers are
known by hand or from the t distribution's tables."""

import math

import numpy as np
import pytest

from semial.analysis.power import (
    INCONCLUSIVE,
    NOT_REPRODUCED,
    REPRODUCED,
    Interval,
    claim_verdict,
    paired_interval,
    pooled_spread,
    power,
    seeds_needed,
)


def test_the_interval_is_the_t_interval_by_hand():
    # differences 1, 2, 3: mean 2, s = 1, t(0.975, 2) = 4.303 -> half width 4.303 / sqrt(3)
    i = paired_interval(np.array([1.0, 2.0, 3.0]))
    assert (i.mean, i.spread, i.n) == (2.0, 1.0, 3)
    assert i.high - i.mean == pytest.approx(4.3027 / math.sqrt(3), rel=1e-4)
    assert i.low == pytest.approx(2 * i.mean - i.high)
    # a start one arm lacks (NaN) is dropped; one difference has no interval
    assert paired_interval(np.array([1.0, np.nan, 3.0])).n == 2
    one = paired_interval(np.array([0.5]))
    assert one.mean == 0.5 and math.isnan(one.low) and "no interval" in str(one)
    assert paired_interval(np.array([])).n == 0


def test_power_matches_the_tables_and_grows_with_the_seeds():
    # a paired t-test with effect = spread (d = 1): power at n = 10 is 0.803 (Cohen's
    # tables), at n = 8 0.687; at n = 3 with d = 0.5 about 0.10
    assert power(1.0, 1.0, 10) == pytest.approx(0.803, abs=0.005)
    assert power(1.0, 1.0, 8) == pytest.approx(0.687, abs=0.01)
    assert power(0.5, 1.0, 3) == pytest.approx(0.10, abs=0.02)
    assert power(0.0, 1.0, 20) == pytest.approx(0.05, abs=1e-6)  # the test's level
    assert power(0.03, 0.03, 9) < power(0.03, 0.03, 10) and seeds_needed(0.03, 0.03) == 10
    # the study issue's numbers: a 0.02 gap with a paired spread of 0.025 at 3 seeds
    assert power(0.02, 0.025, 3) < 0.2
    assert seeds_needed(0.03, 0.2, most=50) is None
    assert power(0.03, 0.03, 1) == 0.0


def test_three_verdicts_on_hand_made_intervals():
    claimed = 0.035
    # the places study's equal-images gap: -0.002 [-0.046, +0.042] holds 0 and the claim
    assert claim_verdict(Interval(-0.002, -0.046, 0.042, 3, 0.018), claimed) == INCONCLUSIVE
    assert claim_verdict(Interval(0.05, 0.02, 0.08, 8, 0.03), claimed) == REPRODUCED
    assert claim_verdict(Interval(0.0, -0.01, 0.01, 8, 0.01), claimed) == NOT_REPRODUCED
    # a real but smaller effect than claimed: the claim is not reproduced
    assert claim_verdict(Interval(0.015, 0.005, 0.025, 8, 0.01), claimed) == NOT_REPRODUCED
    assert claim_verdict(paired_interval(np.array([0.1])), claimed) == INCONCLUSIVE
    with pytest.raises(ValueError, match="> 0"):
        claim_verdict(Interval(0.0, -1.0, 1.0, 3, 1.0), 0.0)


def test_pooled_spread_weighs_each_group_by_its_degrees_of_freedom():
    # groups (1, 3): s^2 = 2, df 1; (2, 4, 6): s^2 = 4, df 2 -> sqrt((2 + 8) / 3)
    groups = [np.array([1.0, 3.0]), np.array([2.0, 4.0, 6.0]), np.array([9.0])]
    assert pooled_spread(groups) == pytest.approx(math.sqrt(10 / 3))
    assert math.isnan(pooled_spread([np.array([1.0])]))


def test_the_report_prints_the_paired_gap_with_its_interval_and_the_seeds_needed():
    from semial.analysis.findings import EqualImages
    from semial.analysis.report import _equal_images_table

    # the places study's three paired gaps at the final images: [-0.046, +0.042]
    gaps = np.array([-0.018, 0.018, -0.006])
    row = EqualImages(
        "frontier / full",
        np.array([0, 1, 2]),
        np.array([123.0, 112.0, 103.0]),
        gaps,
        gaps,
        np.array([5, 4, 5]),
    )
    line = _equal_images_table([row])[-1]
    interval = paired_interval(gaps)
    assert f"[{interval.low:+.3f}, {interval.high:+.3f}]" in line
    assert f"| {seeds_needed(0.03, interval.spread)} |" in line
    assert interval.low < 0 < interval.high  # this study cannot tell
