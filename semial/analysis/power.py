"""Paired comparisons that can decide: 95 % intervals, power and seeds needed, and a verdict
with three words (issue 45).

A comparison of two arms is paired by start (the trial's seed picks it): per start, arm A's
score minus arm B's. With ``n`` such differences of sample spread ``s``:

- the **interval** is ``mean ± t(0.975, n - 1) * s / sqrt(n)`` (Student's t; the spread of
  a difference holds the re-training noise of both arms and the start's effect on each);
- the **power** to detect a true mean difference ``d`` is that of the two-sided paired
  t-test at level 0.05: ``P(|T| > t(0.975, n - 1))`` for ``T`` non-central t with ``n - 1``
  degrees of freedom and non-centrality ``d * sqrt(n) / s``;
- the **seeds needed** for a power are the least ``n >= 2`` that reach it.

A claim "A beats B by ``claimed``" (``claimed > 0``) is, on the interval ``[low, high]``:

- **not reproduced** when ``high < claimed``: the claimed effect is excluded (a smaller
  true effect may remain, the interval says how large);
- **reproduced** when ``low > 0`` and the claimed effect is not excluded;
- **inconclusive** otherwise: the interval holds 0 and the claimed effect alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = [
    "INCONCLUSIVE",
    "NOT_REPRODUCED",
    "REPRODUCED",
    "Interval",
    "claim_verdict",
    "paired_interval",
    "pooled_spread",
    "power",
    "seeds_needed",
]

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
INCONCLUSIVE = "inconclusive"
LEVEL = 0.95
"""Confidence level of every interval, and 1 - the tests' two-sided level."""


@dataclass(frozen=True)
class Interval:
    """A mean difference with its confidence interval."""

    mean: float
    low: float
    high: float
    n: int
    """Pairs (starts) it is computed from."""
    spread: float
    """Sample standard deviation of the differences (ddof = 1; NaN for one pair)."""

    def __str__(self) -> str:
        if not math.isfinite(self.low):
            return f"{self.mean:+.3f} (n = {self.n}, no interval)"
        return f"{self.mean:+.3f} [{self.low:+.3f}, {self.high:+.3f}] (n = {self.n})"


def paired_interval(differences: np.ndarray, level: float = LEVEL) -> Interval:
    """The mean of per-start ``differences`` (n,) with its two-sided t interval; NaN
    bounds for fewer than two differences. NaN entries (a start one arm lacks) are
    dropped."""
    d = np.asarray(differences, float)
    d = d[np.isfinite(d)]
    n = int(d.size)
    if n == 0:
        return Interval(math.nan, math.nan, math.nan, 0, math.nan)
    mean = float(d.mean())
    if n < 2:
        return Interval(mean, math.nan, math.nan, n, math.nan)
    spread = float(d.std(ddof=1))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * spread / math.sqrt(n)
    return Interval(mean, mean - half, mean + half, n, spread)


def power(effect: float, spread: float, n: int, level: float = LEVEL) -> float:
    """Power of the two-sided paired t-test at ``1 - level`` to detect a true mean
    difference ``effect`` with ``n`` pairs whose differences spread ``spread``."""
    if n < 2:
        return 0.0
    if spread <= 0:
        return 1.0 if effect != 0 else 1.0 - level
    df = n - 1
    crit = float(stats.t.ppf(0.5 + level / 2, df))
    ncp = effect * math.sqrt(n) / spread
    return float(stats.nct.sf(crit, df, ncp) + stats.nct.cdf(-crit, df, ncp))


def seeds_needed(
    effect: float, spread: float, target: float = 0.8, level: float = LEVEL, most: int = 1000
) -> int | None:
    """The least number of pairs (>= 2) whose power to detect ``effect`` reaches
    ``target``; None if ``most`` do not."""
    for n in range(2, most + 1):
        if power(effect, spread, n, level) >= target:
            return n
    return None


def claim_verdict(interval: Interval, claimed: float) -> str:
    """The verdict on "the effect is ``claimed`` (> 0)" from a difference's interval (see
    the module docstring); inconclusive without an interval."""
    if claimed <= 0:
        raise ValueError(f"a claimed effect is > 0, got {claimed}")
    if not (math.isfinite(interval.low) and math.isfinite(interval.high)):
        return INCONCLUSIVE
    if interval.high < claimed:
        return NOT_REPRODUCED
    if interval.low > 0:
        return REPRODUCED
    return INCONCLUSIVE


def pooled_spread(groups: list[np.ndarray]) -> float:
    """The pooled standard deviation of several groups of values (each of the same thing
    measured again: one re-training on identical data at several seeds), ``sqrt(sum((n_i -
    1) s_i^2) / sum(n_i - 1))``; groups of fewer than two values are left out; NaN if none
    is left."""
    kept = [np.asarray(g, float) for g in groups if len(g) >= 2]
    df = sum(len(g) - 1 for g in kept)
    if df == 0:
        return math.nan
    return math.sqrt(sum(float(((g - g.mean()) ** 2).sum()) for g in kept) / df)
