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


def test_first_finding_is_reproduced_when_frontier_needs_a_third():
    groups = {
        # coverage: final mIoU 0.5 after 90 images (both seeds)
        "coverage / full": curves([[30, 60, 90], [30, 60, 90]], [[0.3, 0.4, 0.5], [0.3, 0.4, 0.5]]),
        # frontier reaches 0.5 at 30 images in both seeds
        "frontier / full": curves(
            [[10, 20, 30], [10, 20, 30]], [[0.3, 0.45, 0.5], [0.4, 0.45, 0.5]]
        ),
        "local / full": curves([[10, 20, 30], [10, 20, 30]], [[0.2, 0.3, 0.4], [0.2, 0.3, 0.4]]),
    }
    (first, *_), needed = findings(groups)
    assert needed["frontier / full"] == pytest.approx([30.0, 30.0])
    assert np.isnan(needed["local / full"]).all()
    assert needed["coverage / full"] == pytest.approx([90.0, 90.0])
    assert first.verdict == "reproduced"
    assert "frontier / full: 30 ± 0 images (0.33 ± 0.00 of coverage's 90" in first.measured
    assert "local / full" in first.measured and "0/2 seeds" in first.measured


def test_first_finding_counts_the_images_coverage_itself_needs_to_reach_its_level():
    # coverage is at its final mIoU 0.6 after its first 40 images and stays there; frontier
    # reaches 0.6 after 50: it needs more images than coverage, not 50/120 of them.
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


def test_first_finding_counts_images_on_a_rising_coverage_curve():
    groups = {
        "coverage / full": curves([[40, 80, 120]], [[0.5, 0.58, 0.6]]),
        "frontier / full": curves([[25, 50, 75]], [[0.55, 0.6, 0.61]]),
    }
    (first, *_), needed = findings(groups)
    assert needed["coverage / full"] == pytest.approx([120.0])
    assert needed["frontier / full"] == pytest.approx([50.0])
    assert "(after 120 images), first reached after 120" in first.measured
    assert first.verdict == "reproduced"


def test_first_finding_is_partly_only_when_the_saving_exceeds_its_spread():
    coverage = curves([[50, 100], [50, 100]], [[0.4, 0.6], [0.4, 0.6]])
    # frontier reaches 0.6 after 80 and 110 images: ratios 0.8 and 1.1, mean 0.95 < 1 but
    # 0.95 + 0.21 (sample std) >= 1: no saving beyond the spread
    noisy = curves([[40, 80], [55, 110]], [[0.5, 0.6], [0.5, 0.6]])
    (first, *_), _ = findings({"coverage / full": coverage, "frontier / full": noisy})
    assert "0.95 ± 0.21 of coverage's 100" in first.measured
    assert first.verdict == "not reproduced"
    # ratios 0.8 and 0.9: 0.85 + 0.07 < 1
    steady = curves([[40, 80], [45, 90]], [[0.5, 0.6], [0.5, 0.6]])
    (first, *_), _ = findings({"coverage / full": coverage, "frontier / full": steady})
    assert first.verdict == "partly"


def test_first_finding_not_reproduced_when_no_planner_beats_coverage():
    groups = {
        "coverage / full": curves([[10, 20]], [[0.3, 0.5]]),
        "frontier / full": curves([[10, 20]], [[0.2, 0.4]]),
    }
    (first, *_), _ = findings(groups)
    assert first.verdict == "not reproduced"


def test_second_and_third_findings():
    full = curves([[10, 20, 30, 40, 50, 60]], [[0.3, 0.4, 0.45, 0.5, 0.5, 0.5]])
    semi = curves(
        [[10, 20, 30, 40, 50, 60]],
        [[0.3, 0.38, 0.42, 0.44, 0.47, 0.50]],
        pixels=[[250, 500, 750, 1000, 1250, 1500]],
    )
    own = curves([[0] * 6], [[0.2, 0.25, 0.28, 0.30, 0.30, 0.305]], pixels=[[0] * 6])
    results, _ = findings(
        {"frontier / full": full, "frontier / semi": semi, "frontier / self": own}
    )
    second, third = results[1], results[2]
    assert "(ratio 1.00)" in second.measured and "0.06 % of the human pixels" in second.measured
    assert second.verdict == "reproduced"
    assert "self gains 0.005 (1 seed)" in third.measured and "semi 0.060" in third.measured
    assert third.verdict == "reproduced"


def test_third_finding_needs_semi_to_keep_improving_not_merely_to_lose_less():
    semi = curves([[10, 20, 30, 40, 50, 60]], [[0.3, 0.4, 0.45, 0.50, 0.49, 0.48]])
    own = curves([[0] * 6], [[0.2, 0.25, 0.28, 0.30, 0.27, 0.25]])
    results, _ = findings({"frontier / semi": semi, "frontier / self": own})
    assert "self gains -0.050" in results[2].measured and "semi -0.020" in results[2].measured
    assert results[2].verdict == "not reproduced"
    # semi gains 0.03, within twice the re-training noise: it does not keep improving
    semi = curves([[10, 20, 30, 40, 50, 60]], [[0.3, 0.4, 0.45, 0.50, 0.52, 0.53]])
    results, _ = findings({"frontier / semi": semi, "frontier / self": own})
    assert results[2].verdict == "not reproduced"
    # without semi runs a stalled self is at most partly reproduced
    results, _ = findings({"frontier / self": own})
    assert results[2].verdict == "partly" and "no semi runs" in results[2].measured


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
