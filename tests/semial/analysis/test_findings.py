from dataclasses import replace

import numpy as np
import pytest

from semial.analysis.findings import (
    Curves,
    against_coverage,
    clicks_to_reach,
    findings,
    images_to_reach,
    miou_at_images,
    sample_std,
)


def curves(images, miou, pixels=None):
    images = np.asarray(images, float)
    return Curves(
        seeds=np.arange(len(images)),
        human_images=images,
        human_pixels=np.asarray(pixels if pixels is not None else images * 40_000, float),
        miou=np.asarray(miou, float),
    )


def test_images_to_reach_interpolates_between_missions():
    images, miou = np.array([10.0, 20.0, 40.0]), np.array([0.2, 0.4, 0.5])
    assert images_to_reach(images, miou, 0.3) == pytest.approx(15.0)
    assert images_to_reach(images, miou, 0.45) == pytest.approx(30.0)
    assert images_to_reach(images, miou, 0.1) == 10.0
    assert np.isnan(images_to_reach(images, miou, 0.6))


def _cov_and(frontier_miou, images=((30, 60, 90),)):
    """coverage at 30 / 60 / 90 images, 0.30 / 0.40 / 0.50 at every seed, and frontier at the
    same images with ``frontier_miou`` (S, 3): its equal-images gap per seed is the mean of
    its row minus 0.40."""
    s = len(frontier_miou)
    cov = curves([images[0]] * s, [[0.3, 0.4, 0.5]] * s)
    return {"coverage / full": cov, "frontier / full": curves([images[0]] * s, frontier_miou)}


def test_first_finding_is_reproduced_when_the_gap_interval_lies_above_zero():
    # gaps +0.05, +0.06, +0.04, +0.05 at four seeds: mean +0.05, interval about +/- 0.013
    rows = [[0.35, 0.45, 0.55], [0.36, 0.46, 0.56], [0.34, 0.44, 0.54], [0.35, 0.45, 0.55]]
    (first, *_), needed = findings(_cov_and(rows))
    assert first.verdict == "reproduced"
    assert "frontier / full: equal-images gap +0.050 [+0.037, +0.063] (4 seeds)" in first.measured
    assert "at 95.0 % (reproduced)" in first.measured  # one map-based planner: no correction
    # frontier first reaches coverage's final 0.5 at 75, 72, 78, 75 images: a share 0.83 of
    # coverage's 90 (its final and its first reach alike here)
    assert needed["frontier / full"] == pytest.approx([75.0, 72.0, 78.0, 75.0])
    assert "/ coverage's final images 0.83 [" in first.measured


def test_first_finding_is_not_reproduced_when_the_interval_excludes_the_claimed_gap():
    # gaps -0.01, +0.00, +0.01, -0.005: the interval lies below the claimed 0.03
    rows = [[0.29, 0.39, 0.49], [0.3, 0.4, 0.5], [0.31, 0.41, 0.51], [0.295, 0.395, 0.495]]
    (first, *_), _ = findings(_cov_and(rows))
    assert first.verdict == "not reproduced"
    assert "claimed gap 0.03" in first.measured


def test_first_finding_is_inconclusive_when_the_interval_holds_zero_and_the_claim():
    # gaps +0.07, -0.04, +0.05: mean +0.027, interval about [-0.12, +0.17]
    rows = [[0.37, 0.47, 0.57], [0.26, 0.36, 0.46], [0.35, 0.45, 0.55]]
    (first, *_), _ = findings(_cov_and(rows))
    assert first.verdict == "inconclusive"
    (first, *_), _ = findings(_cov_and(rows[:1]))  # one seed: no interval
    assert first.verdict == "inconclusive" and "(1 seeds, no interval)" in first.measured


def test_first_finding_corrects_its_intervals_for_several_planners():
    rows = [[0.35, 0.45, 0.55], [0.36, 0.46, 0.56], [0.34, 0.44, 0.54], [0.35, 0.45, 0.55]]
    groups = _cov_and(rows)
    groups["optimisation / full"] = groups["frontier / full"]
    (first, *_), _ = findings(groups)
    # two map-based planners: 97.5 % intervals, wider than the 95 % ones above
    assert "at 97.5 % (reproduced)" in first.measured
    assert "equal-images gap +0.050 [+0.033, +0.067]" in first.measured


def test_first_finding_counts_the_images_coverage_itself_needs_to_reach_its_level():
    # coverage is at its final mIoU 0.6 after its first 40 images and stays there
    groups = {
        "coverage / full": curves([[40, 80, 120]], [[0.6, 0.58, 0.6]]),
        "frontier / full": curves([[25, 50, 75]], [[0.55, 0.6, 0.61]]),
    }
    (first, *_), needed = findings(groups)
    assert needed["coverage / full"] == pytest.approx([40.0])
    assert needed["frontier / full"] == pytest.approx([50.0])
    # coverage gains nothing from its first mission to its last: the claim cannot be tested
    assert first.verdict == "not testable"
    assert "coverage gains 0.000 (1 seed) mIoU" in first.measured  # one seed: no spread
    assert "below twice the re-training noise (0.04)" in first.measured


def _semi_full(semi_final, full_final=0.5, pixels=1500):
    """frontier / full and / semi over six missions at len(semi_final) seeds, ending at
    ``full_final`` and ``semi_final`` (S,); semi with ``pixels`` human pixels at the end."""
    s = len(semi_final)
    images = [[10, 20, 30, 40, 50, 60]] * s
    full = curves(images, [[0.3, 0.4, 0.45, 0.5, 0.5, full_final]] * s)
    semi = curves(
        images,
        [[0.3, 0.38, 0.42, 0.44, 0.47, v] for v in semi_final],
        pixels=[[250, 500, 750, 1000, 1250, pixels]] * s,
    )
    return {"frontier / full": full, "frontier / semi": semi}


def test_second_finding_judges_the_paired_ratio_against_close():
    (_, second, _), _ = findings(_semi_full([0.49, 0.50, 0.48, 0.495]))
    assert second.verdict == "reproduced"  # ratio 0.982 [0.955, 1.010] > 0.9, 0.06 % of pixels
    assert "paired ratio 0.982 [" in second.measured and "0.06 % of full's" in second.measured
    (_, second, _), _ = findings(_semi_full([0.40, 0.41, 0.39]))
    assert second.verdict == "not reproduced"  # ratio 0.80, interval below 0.9
    (_, second, _), _ = findings(_semi_full([0.50, 0.40, 0.47]))
    assert second.verdict == "inconclusive"  # ratio 0.91, interval about [0.78, 1.04]
    # close in mIoU, but 2.5 % of the pixels: not the claim, and not excluded either
    (_, second, _), _ = findings(_semi_full([0.49, 0.50, 0.48, 0.495], pixels=60_000))
    assert second.verdict == "inconclusive"


def test_second_finding_counts_the_validation_labels():
    groups = _semi_full([0.49, 0.50, 0.48, 0.495])
    semi, full = groups["frontier / semi"], groups["frontier / full"]
    dense = np.full_like(semi.human_pixels, 48_000)  # dense views, not in human_pixels
    groups["frontier / semi"] = replace(semi, validation_pixels=dense)
    groups["frontier / full"] = replace(full, validation_pixels=dense)
    (_, second, _), _ = findings(groups)
    # (1500 + 48000) / (2400000 + 48000) = 2.02 % counted, 0.06 % without: over 2 %
    assert "2.02 % of full's human pixels, validation labels counted (0.06 % without)" in (
        second.measured
    )
    assert second.verdict == "inconclusive"


def _self_semi(self_rows, semi_rows):
    images = [[10, 20, 30, 40, 50, 60]] * len(self_rows)
    return {
        "frontier / self": curves([[0] * 6] * len(self_rows), self_rows),
        "frontier / semi": curves(images, semi_rows),
    }


def test_third_finding_needs_semi_to_lead_and_self_to_stall():
    stalled = [[0.2, 0.25, 0.28, 0.30, 0.30, 0.30 + d] for d in (0.005, 0.0, 0.01, -0.005)]
    rising = [[0.3, 0.4, 0.45, 0.44 + d, 0.47, 0.52 + d] for d in (0.0, 0.01, -0.01, 0.0)]
    (_, _, third), _ = findings(_self_semi(stalled, rising))
    assert third.verdict == "reproduced"  # semi +0.08, self +0.003: lead [+0.06, +0.09]
    assert "semi - self +0.078 [" in third.measured
    # self keeps improving too, by more than 0.04 at every seed: not reproduced
    learning = [[0.2, 0.25, 0.28, 0.30, 0.33, 0.38 + d] for d in (0.005, 0.0, 0.01, -0.005)]
    (_, _, third), _ = findings(_self_semi(learning, rising))
    assert third.verdict == "not reproduced"
    # one seed each: no interval
    (_, _, third), _ = findings(_self_semi(stalled[:1], rising[:1]))
    assert third.verdict == "inconclusive"
    (_, _, third), _ = findings({"frontier / self": curves([[0] * 6], stalled[:1])})
    assert third.verdict == "not measured" and "same length" in third.measured


def test_spreads_are_sample_standard_deviations():
    assert sample_std(np.array([0.2, 0.4])) == pytest.approx(0.1414, abs=1e-4)
    assert sample_std(np.array([0.5])) == 0.0
    per_mission = sample_std(np.array([[0.2, 1.0], [0.4, 1.0]]), axis=0)
    assert per_mission == pytest.approx([0.1414, 0.0], abs=1e-4)
    assert sample_std(np.array([[0.2, 0.3]]), axis=0) == pytest.approx([0.0, 0.0])


def test_missing_groups_are_not_measured():
    results, needed = findings({"frontier / semi": curves([[1]], [[0.1]])})
    assert [f.verdict for f in results] == ["not measured"] * 3 and needed == {}


def test_clicks_and_seconds_to_reach_semis_final_miou():
    semi = curves([[10, 20, 30], [10, 20, 30]], [[0.3, 0.4, 0.5], [0.3, 0.5, 0.5]])
    semi = Curves(**{**semi.__dict__, "human_seconds": np.array([[600.0, 1200, 1800]] * 2)})
    clicks = Curves(
        seeds=np.arange(2),
        human_images=np.array([[5.0, 9, 14]] * 2),
        human_pixels=np.array([[1e4, 2e4, 3e4]] * 2),
        miou=np.array([[0.4, 0.6, 0.6], [0.2, 0.3, 0.4]]),
        human_clicks=np.array([[25.0, 50, 75]] * 2),
        human_seconds=np.array([[60.0, 120, 180]] * 2),
    )
    (effort,) = clicks_to_reach({"frontier / semi": semi, "frontier / clicks": clicks})
    assert effort.target == "frontier / semi" and effort.level == pytest.approx(0.5)
    assert effort.target_seconds == pytest.approx(1800.0)
    # Seed 0 crosses 0.5 halfway between its first two missions; seed 1 never does.
    assert effort.clicks[0] == pytest.approx(37.5) and np.isnan(effort.clicks[1])
    assert effort.seconds[0] == pytest.approx(90.0) and np.isnan(effort.seconds[1])
    assert clicks_to_reach({"frontier / clicks": clicks}) == []  # no semi to compare with


def test_miou_at_images_reads_the_curve_inside_its_range_only():
    images, miou = np.array([10.0, 30.0, 50.0]), np.array([0.2, 0.4, 0.5])
    read = miou_at_images(images, miou, np.array([5.0, 10.0, 20.0, 40.0, 50.0, 60.0]))
    assert np.isnan(read[0]) and np.isnan(read[-1])
    assert read[1:5] == pytest.approx([0.2, 0.3, 0.45, 0.5])


def test_against_coverage_compares_at_equal_images_and_the_same_seed():
    coverage = Curves(
        seeds=np.array([0, 1]),
        human_images=np.array([[20.0, 40.0, 60.0], [20.0, 40.0, 60.0]]),
        human_pixels=np.zeros((2, 3)),
        miou=np.array([[0.3, 0.4, 0.5], [0.2, 0.3, 0.4]]),
    )
    frontier = Curves(
        seeds=np.array([1, 2]),  # seed 2 has no coverage run: not compared
        human_images=np.array([[10.0, 30.0, 50.0], [10.0, 30.0, 50.0]]),
        human_pixels=np.zeros((2, 3)),
        miou=np.array([[0.30, 0.35, 0.40], [0.9, 0.9, 0.9]]),
    )
    (row,) = against_coverage({"coverage / full": coverage, "frontier / full": frontier})
    assert row.group == "frontier / full"
    assert row.seeds.tolist() == [1]
    assert row.final_images.tolist() == [50.0]
    # seed 1's coverage at 30 images: 0.25, at 50: 0.35; 10 images lies before its range
    assert row.final_gap == pytest.approx([0.40 - 0.35])
    assert row.mean_gap == pytest.approx([((0.35 - 0.25) + (0.40 - 0.35)) / 2])
    assert row.compared.tolist() == [2]
    assert against_coverage({"frontier / full": frontier}) == []


def test_second_finding_says_when_runs_did_not_record_their_validation_labels():
    (_, second, _), _ = findings(_semi_full([0.49, 0.50, 0.48, 0.495]))
    assert "0.06 % of full's human pixels, validation labels not recorded" in second.measured
