"""The reference's three findings, measured on a set of runs, each with a 95 % interval and
a verdict of three words (issue 45).

Input: per group (``planner / strategy``), per seed, the curves of mIoU against the number
of human-labelled images and pixels after each mission (``curves`` below). A seed is a
start: every arm of a study flies from the same starts, so two arms are compared paired by
seed (:mod:`semial.analysis.power`). Output: for each finding the paper's claim, the
measured numbers with their intervals, and a verdict by rules stated here so that a reader
can check them.

The rules were last set on 2026-12-25, before the study's first trial that they judge
(:data:`RULES_SET`). Every interval is Student's t over the paired differences (or the
per-seed values) at 95 %; a claim "the effect is at least ``c``" is **reproduced** when the
interval's lower bound is above 0, **not reproduced** when its upper bound is below ``c``
(the claimed effect is excluded), and **inconclusive** otherwise
(:func:`semial.analysis.power.claim_verdict`); too few seeds for an interval is
inconclusive.

1. *Map-based planners reach coverage's performance with about a third of the
   human-labelled images (about 200 vs 600).* First: coverage's own gain, its final minus
   its first mission's mean mIoU; below twice the re-training noise
   (:data:`RETRAINING_NOISE`) the finding is *not testable* (coverage's curve is flat and
   any planner "reaches" its level with its first images). Else, for each map-based planner
   P with strategy ``full`` (``uses_map``), per seed: the **equal-images gap**, P's mIoU
   minus coverage's at the same seed read linearly at P's human images, averaged over P's
   missions inside coverage's range (:func:`against_coverage`; no extrapolation). The
   claimed effect is :data:`CLAIMED_GAP` = 0.03 mIoU: on the places world's learning curve a
   saving of two thirds of the images is a gap of about 0.035 at equal images, and the study
   is designed to detect 0.03. With k map-based planners the intervals are at 1 - 0.05 / k
   (Bonferroni), so that "some planner" is not a k-fold chance. The finding is reproduced
   when some planner's verdict is, not reproduced when every planner's is, else
   inconclusive. Reported beside it, not judged: the human images each planner needs to
   first reach coverage's final mean mIoU (linear between missions), as a share of
   coverage's final image count and of the images coverage itself first needs to reach
   that level, each with its interval over the seeds that reached it.
2. *Semi-supervised labels come close to fully supervised with about 0.5 % of the
   human-labelled pixels.* For the first planner of ``frontier``, ``optimisation``,
   ``sampling`` (then any other) with both ``P / semi`` and ``P / full``: per seed, the
   final mIoU ratio semi / full. "Close" is a ratio of at least :data:`CLOSE_RATIO` = 0.9:
   reproduced when the ratio's interval lies above 0.9 and semi used at most 2 % of full's
   human pixels, validation labels counted (``validation = "dense"``: its dense views are
   added; ``"held_out"``: part of the human pixels already); not reproduced when the
   interval lies below 0.9; else inconclusive. The pixel share is shown with and without
   the validation labels.
3. *Purely self-supervised training stops improving after about four missions.* Paired by
   seed, the mIoU gain from the fourth mission to the last of ``frontier / semi`` minus
   that of ``frontier / self``: the claim is that semi keeps learning where self has
   stalled, by at least twice the re-training noise (0.04). Reproduced when that
   difference's interval lies above 0 and self's own gain's interval lies below 0.04 (it
   stalls); not reproduced when the difference's interval lies below 0.04 or self's gain's
   interval lies above 0.04 (self keeps improving); else inconclusive.

Read beside the first finding, the curves at equal images (:func:`against_coverage`): for
each other ``... / full`` group, per seed, coverage's mIoU at the same seed (the same start)
interpolated linearly at the group's human images after each of its missions, and the
group's own mIoU minus it; missions whose image count lies outside coverage's range at that
seed are not compared (no extrapolation). Positive: the group's curve lies above
coverage's, which is how the reference's figure shows the planners' advantage.

Beyond the reference, one-click labels (:func:`clicks_to_reach`): for each ``P / clicks``
group with a ``P / semi`` group of the same planner, the clicks and the human seconds at
which its mIoU first reaches ``P / semi``'s final mean mIoU (linear between missions, per
seed), beside the seconds ``semi`` spent to get there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from semial.analysis.power import (
    INCONCLUSIVE,
    LEVEL,
    NOT_REPRODUCED,
    REPRODUCED,
    Interval,
    claim_verdict,
    paired_interval,
)

__all__ = [
    "CLAIMED_GAP",
    "CLOSE_RATIO",
    "Curves",
    "EffortToReach",
    "EqualImages",
    "Finding",
    "PIXEL_SHARE",
    "RETRAINING_NOISE",
    "RULES_SET",
    "STALL",
    "against_coverage",
    "clicks_to_reach",
    "findings",
    "images_to_reach",
    "mean_spread",
    "miou_at_images",
    "sample_std",
]

RULES_SET = "2026-12-25"
"""When the verdict rules below were last changed (before the runs they judge)."""

RETRAINING_NOISE = 0.02
"""Test-mIoU noise of one re-training: the standard deviation over training seeds of one
training set and schedule (0.015-0.023 at the study's scale in
``docs/results/retrain-speed/``), rounded up. The findings and the world gate
(``scripts/world_gate.py``) count a difference only beyond about twice this."""

CLAIMED_GAP = 0.03
"""Finding 1's claimed effect: the equal-images gap, mIoU, of a planner that needs a third
of coverage's images (see the module docstring)."""
CLOSE_RATIO = 0.9
"""Finding 2: the least semi / full mIoU ratio that is "close"."""
PIXEL_SHARE = 0.02
"""Finding 2: the most share of full's human pixels that semi may use."""
STALL = 2 * RETRAINING_NOISE
"""Finding 3: the gain (mIoU) below which a curve has stalled, and semi's claimed lead."""


def sample_std(values: np.ndarray, axis: int | None = None) -> np.ndarray | float:
    """Sample standard deviation (ddof = 1) of the values along ``axis``; 0 where only one
    value exists (one seed: no spread is measured)."""
    values = np.asarray(values, float)
    n = values.size if axis is None else values.shape[axis]
    if n < 2:
        return np.zeros_like(values.mean(axis=axis)) if axis is not None else 0.0
    return values.std(axis=axis, ddof=1)


@dataclass(frozen=True)
class Curves:
    """One group's runs: per seed (S), per mission (M) arrays (S, M)."""

    seeds: np.ndarray
    human_images: np.ndarray
    human_pixels: np.ndarray
    miou: np.ndarray
    human_clicks: np.ndarray | None = None
    """Answered segments (strategy ``clicks``); NaN in runs written before they were kept."""
    human_seconds: np.ndarray | None = None
    """Human labelling effort by the run's cost model; NaN likewise."""
    validation_pixels: np.ndarray | None = None
    """Labelled pixels of the validation set that chose each mission's weights."""
    validation: str = "dense"
    """The runs' ``validation`` setting: ``dense`` views not in ``human_pixels``, or
    ``held_out`` human labels that are."""

    @property
    def counts_validation(self) -> bool:
        """Whether the runs recorded their validation labels (runs before issue 44 did
        not)."""
        extra = self.validation_pixels
        return extra is not None and bool(np.isfinite(extra).any())

    def pixels(self, with_validation: bool) -> np.ndarray:
        """(S, M) human pixels with or without the validation labels (as recorded: without
        a record, the human pixels alone)."""
        extra = self.validation_pixels
        if not self.counts_validation:
            return self.human_pixels
        extra = np.nan_to_num(extra)
        if self.validation == "held_out":
            return self.human_pixels if with_validation else self.human_pixels - extra
        return self.human_pixels + extra if with_validation else self.human_pixels


@dataclass(frozen=True)
class Finding:
    claim: str
    measured: str
    verdict: str
    """"reproduced", "not reproduced", "inconclusive", "not testable" or "not
    measured"."""


def images_to_reach(images: np.ndarray, miou: np.ndarray, level: float) -> float:
    """Human images (linear between missions) at which the curve miou (M,) over images
    (M,) first reaches ``level``; NaN when it never does. Any cumulative effort (clicks,
    seconds) may stand for the images."""
    above = np.flatnonzero(miou >= level)
    if not above.size:
        return float("nan")
    i = int(above[0])
    if i == 0:
        return float(images[0])
    x0, x1, y0, y1 = images[i - 1], images[i], miou[i - 1], miou[i]
    return float(x0 + (level - y0) / (y1 - y0) * (x1 - x0)) if y1 > y0 else float(x1)


def miou_at_images(images: np.ndarray, miou: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The curve miou (M,) over increasing human images (M,) read linearly at the image
    counts ``at`` (K,); NaN where a count lies outside the curve's first and last images."""
    at = np.asarray(at, float)
    values = np.interp(at, images, miou)
    return np.where((at >= images[0]) & (at <= images[-1]), values, np.nan)


def mean_spread(values: np.ndarray, fmt: str = ".3f") -> str:
    """Mean ± standard deviation over the finite values ("-" when there are none; the value
    alone, with "(1 seed)", when there is one: no spread was measured); a sign in ``fmt``
    ("+.3f") applies to the mean only."""
    values = np.asarray(values, float)
    values = values[np.isfinite(values)]
    if not values.size:
        return "-"
    if values.size == 1:
        return f"{values[0]:{fmt}} (1 seed)"
    return f"{values.mean():{fmt}} ± {sample_std(values):{fmt.lstrip('+')}}"


def _shown(interval: Interval, fmt: str = "+.3f") -> str:
    """A mean with its interval, and the seeds it is over."""
    if not math.isfinite(interval.low):
        return f"{interval.mean:{fmt}} ({interval.n} seeds, no interval)"
    return (
        f"{interval.mean:{fmt}} [{interval.low:{fmt}}, {interval.high:{fmt}}] ({interval.n} seeds)"
    )


def _values_interval(values: np.ndarray, level: float = LEVEL) -> Interval:
    """The mean of per-seed values with its t interval (NaN entries left out)."""
    return paired_interval(np.asarray(values, float), level)


def _overall(verdicts: list[str]) -> str:
    """Some reproduced: reproduced; every one not reproduced: not reproduced; else
    inconclusive."""
    if REPRODUCED in verdicts:
        return REPRODUCED
    if verdicts and all(v == NOT_REPRODUCED for v in verdicts):
        return NOT_REPRODUCED
    return INCONCLUSIVE


def _first_finding(groups: dict[str, Curves]) -> tuple[Finding, dict[str, np.ndarray]]:
    # here, not at module level: the planners pull in OMPL (0.7 s), which the other
    # readers of this module (the world gate, the sequence report) never need
    from semial.planning import PLANNERS

    claim = "map-based planners reach coverage's mIoU with about 1/3 of its human images"
    needed: dict[str, np.ndarray] = {}
    coverage = groups.get("coverage / full")
    if coverage is None:
        return Finding(claim, "no coverage / full runs", "not measured"), needed
    level = float(coverage.miou[:, -1].mean())
    for name, c in groups.items():
        if name.endswith("/ full"):
            needed[name] = np.array(
                [images_to_reach(c.human_images[s], c.miou[s], level) for s in range(len(c.seeds))]
            )
    cov_gain = coverage.miou[:, -1] - coverage.miou[:, 0]
    if float(cov_gain.mean()) < 2 * RETRAINING_NOISE:
        measured = (
            f"coverage gains {mean_spread(cov_gain)} mIoU from its first mission to its last, "
            f"below twice the re-training noise ({2 * RETRAINING_NOISE:.2f}): its curve is flat"
        )
        return Finding(claim, measured, "not testable"), needed
    mapped = [
        r
        for r in against_coverage(groups)
        if PLANNERS.get(r.group.split(" / ")[0]).uses_map  # map-based planners only
    ]
    if not mapped:
        return Finding(claim, "no map-based planner with strategy full", "not measured"), needed
    level_k = 1 - (1 - LEVEL) / len(mapped)  # Bonferroni over the planners
    row_of = {int(seed): i for i, seed in enumerate(coverage.seeds)}
    first_reach = needed["coverage / full"]
    parts, verdicts = [], []
    for r in mapped:
        gap = paired_interval(r.mean_gap, level_k)
        verdicts.append(claim_verdict(gap, CLAIMED_GAP))
        images = needed[r.group]
        rows = [row_of[int(seed)] for seed in r.seeds]
        own = np.array([images[list(groups[r.group].seeds).index(seed)] for seed in r.seeds])
        to_final = own / coverage.human_images[rows, -1]
        to_first = own / first_reach[rows]
        parts.append(
            f"{r.group}: equal-images gap {_shown(gap)} at {100 * level_k:.1f} % "
            f"({verdicts[-1]}); images to reach it / coverage's final images "
            f"{_shown(_values_interval(to_final), '.2f')}, / coverage's first reach "
            f"{_shown(_values_interval(to_first), '.2f')}; "
            f"{int(np.isfinite(own).sum())}/{len(own)} seeds reached it"
        )
    measured = (
        f"coverage's final mIoU {level:.3f} after {coverage.human_images[:, -1].mean():.0f} "
        f"images; claimed gap {CLAIMED_GAP}; " + "; ".join(parts)
    )
    return Finding(claim, measured, _overall(verdicts)), needed


def _second_finding(groups: dict[str, Curves]) -> Finding:
    claim = "semi-supervised labels come close to full labels with about 0.5 % of the pixels"
    planners = ["frontier", "optimisation", "sampling"]
    planners += sorted({n.split(" / ")[0] for n in groups} - set(planners))
    planner = next(
        (p for p in planners if f"{p} / semi" in groups and f"{p} / full" in groups), None
    )
    if planner is None:
        return Finding(claim, "needs P / semi and P / full runs of one planner", "not measured")
    semi, full = groups[f"{planner} / semi"], groups[f"{planner} / full"]
    shared = sorted(set(map(int, semi.seeds)) & set(map(int, full.seeds)))
    s_rows = [list(map(int, semi.seeds)).index(x) for x in shared]
    f_rows = [list(map(int, full.seeds)).index(x) for x in shared]
    ratio = _values_interval(semi.miou[s_rows, -1] / full.miou[f_rows, -1])
    shares = {
        counted: float(semi.pixels(counted)[s_rows, -1].mean())
        / float(full.pixels(counted)[f_rows, -1].mean())
        for counted in (True, False)
    }
    if not math.isfinite(ratio.low):
        verdict = INCONCLUSIVE
    elif ratio.high < CLOSE_RATIO:
        verdict = NOT_REPRODUCED
    elif ratio.low > CLOSE_RATIO and shares[True] <= PIXEL_SHARE:
        verdict = REPRODUCED
    else:
        verdict = INCONCLUSIVE
    measured = (
        f"{planner}: final mIoU semi {mean_spread(semi.miou[s_rows, -1])} vs full "
        f"{mean_spread(full.miou[f_rows, -1])}, paired ratio {_shown(ratio, '.3f')} "
        f"(close: >= {CLOSE_RATIO}), with {100 * shares[True]:.2f} % of full's human pixels, "
        + (
            f"validation labels counted ({100 * shares[False]:.2f} % without)"
            if semi.counts_validation and full.counts_validation
            else "validation labels not recorded by these runs"
        )
    )
    return Finding(claim, measured, verdict)


def _third_finding(groups: dict[str, Curves]) -> Finding:
    claim = "purely self-supervised training stops improving after about four missions"
    own, semi = groups.get("frontier / self"), groups.get("frontier / semi")
    if own is None or own.miou.shape[1] < 5:
        return Finding(claim, "needs frontier / self runs of at least 5 missions", "not measured")
    if semi is None or semi.miou.shape[1] != own.miou.shape[1]:
        return Finding(claim, "needs frontier / semi runs of the same length", "not measured")
    shared = sorted(set(map(int, own.seeds)) & set(map(int, semi.seeds)))
    o_rows = [list(map(int, own.seeds)).index(x) for x in shared]
    s_rows = [list(map(int, semi.seeds)).index(x) for x in shared]
    self_gain = own.miou[o_rows, -1] - own.miou[o_rows, 3]
    semi_gain = semi.miou[s_rows, -1] - semi.miou[s_rows, 3]
    lead = paired_interval(semi_gain - self_gain)
    stall = _values_interval(self_gain)
    if not (math.isfinite(lead.low) and math.isfinite(stall.low)):
        verdict = INCONCLUSIVE
    elif lead.high < STALL or stall.low > STALL:
        verdict = NOT_REPRODUCED
    elif lead.low > 0 and stall.high < STALL:
        verdict = REPRODUCED
    else:
        verdict = INCONCLUSIVE
    measured = (
        f"from mission 4 to {own.miou.shape[1]}: self gains {_shown(stall)}, semi "
        f"{_shown(_values_interval(semi_gain))}; semi - self {_shown(lead)} "
        f"(stalled: below {STALL:.2f})"
    )
    return Finding(claim, measured, verdict)


def findings(groups: dict[str, Curves]) -> tuple[list[Finding], dict[str, np.ndarray]]:
    """The three findings (see the module docstring) and, per ``... / full`` group, the
    human images (S,) each seed needed to reach coverage's final mIoU."""
    first, needed = _first_finding(groups)
    return [first, _second_finding(groups), _third_finding(groups)], needed


@dataclass(frozen=True)
class EqualImages:
    """One ``... / full`` group against ``coverage / full`` at the same human images."""

    group: str
    seeds: np.ndarray
    """(S,) seeds that both groups ran."""
    final_images: np.ndarray
    """(S,) the group's human images after its last mission."""
    final_gap: np.ndarray
    """(S,) its final mIoU minus coverage's at those images (NaN: outside coverage's range)."""
    mean_gap: np.ndarray
    """(S,) the same gap averaged over its missions inside coverage's range (NaN: none)."""
    compared: np.ndarray
    """(S,) how many of its missions were compared."""


def against_coverage(groups: dict[str, Curves]) -> list[EqualImages]:
    """Every ``... / full`` group's mIoU minus coverage's at equal human images, per shared
    seed (see the module docstring); empty without ``coverage / full``."""
    coverage = groups.get("coverage / full")
    if coverage is None:
        return []
    row_of = {int(seed): i for i, seed in enumerate(coverage.seeds)}
    out = []
    for name, c in groups.items():
        if not name.endswith("/ full") or name == "coverage / full":
            continue
        seeds, finals, final_gap, mean_gap, compared = [], [], [], [], []
        for s, seed in enumerate(c.seeds):
            if int(seed) not in row_of:
                continue
            r = row_of[int(seed)]
            reference = miou_at_images(
                coverage.human_images[r], coverage.miou[r], c.human_images[s]
            )
            gap = c.miou[s] - reference
            inside = np.isfinite(gap)
            seeds.append(int(seed))
            finals.append(float(c.human_images[s, -1]))
            final_gap.append(float(gap[-1]))
            mean_gap.append(float(gap[inside].mean()) if inside.any() else float("nan"))
            compared.append(int(inside.sum()))
        if seeds:
            out.append(
                EqualImages(
                    name,
                    np.array(seeds),
                    np.array(finals),
                    np.array(final_gap),
                    np.array(mean_gap),
                    np.array(compared),
                )
            )
    return out


@dataclass(frozen=True)
class EffortToReach:
    """What a ``clicks`` group needs to reach the final mIoU of ``semi`` (same planner)."""

    group: str
    target: str
    level: float
    """The target's final mean mIoU."""
    target_seconds: float
    """The target's final mean human seconds."""
    clicks: np.ndarray
    """(S,) clicks each seed needed (NaN: never reached)."""
    seconds: np.ndarray
    """(S,) human seconds each seed needed (NaN: never reached)."""


def clicks_to_reach(groups: dict[str, Curves]) -> list[EffortToReach]:
    """For every ``P / clicks`` group with a ``P / semi`` group: the clicks and seconds per
    seed at which it first reaches the semi group's final mean mIoU (see the module
    docstring)."""
    out = []
    for name, c in groups.items():
        planner, _, strategy = name.partition(" / ")
        target = groups.get(f"{planner} / semi")
        if strategy != "clicks" or target is None or c.human_clicks is None:
            continue
        level = float(target.miou[:, -1].mean())
        spent = target.human_seconds
        seeds = range(len(c.seeds))
        out.append(
            EffortToReach(
                group=name,
                target=f"{planner} / semi",
                level=level,
                target_seconds=float("nan") if spent is None else float(spent[:, -1].mean()),
                clicks=np.array(
                    [images_to_reach(c.human_clicks[s], c.miou[s], level) for s in seeds]
                ),
                seconds=np.array(
                    [images_to_reach(c.human_seconds[s], c.miou[s], level) for s in seeds]
                ),
            )
        )
    return out
