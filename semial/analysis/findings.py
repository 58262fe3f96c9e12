"""The reference's three findings, measured on a set of runs.

Input: per group (``planner / strategy``), per seed, the curves of mIoU against the number
of human-labelled images and pixels after each mission (``curves`` below). Output: for
each finding the paper's claim, the measured number with its spread over seeds, and a
verdict, computed by rules stated here so that a reader can check them:

The rules were last set on 2026-12-23, before the runs on the ``places`` world that they
judge (issue 29): spreads are sample standard deviations over seeds (ddof = 1; 0 for one
seed), and a difference counts only where it exceeds the re-training noise
(:data:`RETRAINING_NOISE`) or its own spread.

1. *Map-based planners reach coverage's performance with about a third of the
   human-labelled images (about 200 vs 600).* First: coverage's own gain, its final minus
   its first mission's mean mIoU. Below twice the re-training noise the finding is *not
   testable*: coverage's curve is flat, and any planner "reaches" its level with its first
   images. Else, for each map-based planner with strategy ``full``: the human images at
   which its mIoU first reaches the final mean mIoU of ``coverage / full`` (linear
   interpolation between missions, per seed), divided by the images coverage itself
   needs to first reach that level (mean over its seeds that reach it; in the reference
   coverage's curve still rises at its end, so this is its final count, but on a curve
   that flattens the final count would credit any planner with coverage's wasted
   images). Reproduced when some map-based planner's ratio (mean over seeds) is at most
   0.5, every seed reached the level and the ratio plus its spread is below 1; partly
   when the saving exceeds its spread (ratio + spread < 1); else not.
2. *Semi-supervised labels come close to fully supervised with about 0.5 % of the
   human-labelled pixels.* ``frontier / semi`` over ``frontier / full``: final mIoU ratio
   and human-pixel ratio. Reproduced when the mIoU ratio is at least 0.9 with at most 2 %
   of the pixels; partly when at least 0.8; else not.
3. *Purely self-supervised training stops improving after about four missions.* The mean
   mIoU gain of ``frontier / self`` from its fourth mission to its last, against the same
   gain of ``frontier / semi``. Self *stalls* when its gain is at most 0.01 or at most its
   seed spread; semi *keeps improving* when its gain exceeds both twice the re-training
   noise and its seed spread. Reproduced when self stalls while semi keeps improving (semi
   merely losing less than self is not enough); partly when semi keeps improving and gains
   more than self, though self does not stall, or when self stalls and no semi runs of
   the same length exist to show that the world still rewards more data; else not.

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

from dataclasses import dataclass

import numpy as np

__all__ = [
    "Curves",
    "EffortToReach",
    "EqualImages",
    "Finding",
    "RETRAINING_NOISE",
    "RULES_SET",
    "against_coverage",
    "clicks_to_reach",
    "findings",
    "images_to_reach",
    "mean_spread",
    "miou_at_images",
    "sample_std",
]

RULES_SET = "2026-12-23"
"""When the verdict rules below were last changed (before the runs they judge)."""

RETRAINING_NOISE = 0.02
"""Test-mIoU noise of one re-training: the standard deviation over training seeds of one
training set and schedule (0.015-0.023 at the study's scale in
``docs/results/retrain-speed/``), rounded up. The findings and the world gate
(``scripts/world_gate.py``) count a difference only beyond about twice this."""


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


@dataclass(frozen=True)
class Finding:
    claim: str
    measured: str
    verdict: str
    """"reproduced", "partly", "not reproduced", "not testable" or "not measured"."""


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
    # The seed with the highest final mIoU reaches the mean level, so this is finite.
    own = needed["coverage / full"]
    cov_images = float(own[np.isfinite(own)].mean())
    cov_final = float(coverage.human_images[:, -1].mean())
    parts, best, best_upper, all_reached = [], np.inf, np.inf, False
    for name, images in needed.items():
        if not PLANNERS.get(name.split(" / ")[0]).uses_map:  # map-based planners only
            continue
        ratio = images / cov_images
        reached = int(np.isfinite(images).sum())
        parts.append(
            f"{name}: {mean_spread(images, '.0f')} images ({mean_spread(ratio, '.2f')} of "
            f"coverage's {cov_images:.0f}; {reached}/{len(images)} seeds reached it)"
        )
        if reached:
            finite = ratio[np.isfinite(ratio)]
            mean_ratio = float(finite.mean())
            if mean_ratio < best:
                best, all_reached = mean_ratio, reached == len(images)
                best_upper = mean_ratio + float(sample_std(finite))
    if not parts:
        return Finding(claim, "no map-based planner with strategy full", "not measured"), needed
    measured = (
        f"coverage's final mIoU {level:.3f} (after {cov_final:.0f} images), first reached after "
        f"{cov_images:.0f}; " + "; ".join(parts)
    )
    saving = best_upper < 1  # the saving exceeds its spread
    verdict = (
        "reproduced"
        if best <= 0.5 and all_reached and saving
        else "partly"
        if saving
        else "not reproduced"
    )
    return Finding(claim, measured, verdict), needed


def _second_finding(groups: dict[str, Curves]) -> Finding:
    claim = "semi-supervised labels come close to full labels with about 0.5 % of the pixels"
    semi, full = groups.get("frontier / semi"), groups.get("frontier / full")
    if semi is None or full is None:
        return Finding(claim, "needs frontier / semi and frontier / full runs", "not measured")
    ratio = semi.miou[:, -1].mean() / full.miou[:, -1].mean()
    pixels = semi.human_pixels[:, -1].mean() / full.human_pixels[:, -1].mean()
    measured = (
        f"final mIoU semi {mean_spread(semi.miou[:, -1])} vs full {mean_spread(full.miou[:, -1])} "
        f"(ratio {ratio:.2f}) with {100 * pixels:.2f} % of the human pixels"
    )
    verdict = (
        "reproduced"
        if ratio >= 0.9 and pixels <= 0.02
        else "partly"
        if ratio >= 0.8
        else "not reproduced"
    )
    return Finding(claim, measured, verdict)


def _third_finding(groups: dict[str, Curves]) -> Finding:
    claim = "purely self-supervised training stops improving after about four missions"
    own, semi = groups.get("frontier / self"), groups.get("frontier / semi")
    if own is None or own.miou.shape[1] < 5:
        return Finding(claim, "needs frontier / self runs of at least 5 missions", "not measured")
    gain = own.miou[:, -1] - own.miou[:, 3]
    text = f"self gains {mean_spread(gain)} mIoU from mission 4 to {own.miou.shape[1]}"
    semi_gain = None
    if semi is not None and semi.miou.shape[1] == own.miou.shape[1]:
        semi_gain = semi.miou[:, -1] - semi.miou[:, 3]
        text += f", semi {mean_spread(semi_gain)}"
    stalls = gain.mean() <= max(0.01, sample_std(gain))
    if semi_gain is None:
        verdict = "partly" if stalls else "not reproduced"
        return Finding(claim, text + " (no semi runs of the same length)", verdict)
    improves = semi_gain.mean() > max(2 * RETRAINING_NOISE, sample_std(semi_gain))
    verdict = (
        "reproduced"
        if stalls and improves
        else "partly"
        if improves and semi_gain.mean() > gain.mean()
        else "not reproduced"
    )
    return Finding(claim, text, verdict)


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
