"""Intervals that mean their level, and paired comparisons (``mjfault report``).

* **A median's interval** (:func:`median_interval`): the order-statistic interval
  (X_(j), X_(n-j+1)) covers the median of any continuous distribution with probability
  1 - 2 BinomCDF(j - 1; n, 1/2), whatever the distribution. The widest one that still reaches the
  asked level is taken, and its *real* level is returned (and printed): at n = 3 even [min, max]
  has only 75 %, at n = 10 [X_(2), X_(9)] has 97.9 %. The percentile bootstrap of a median,
  which the report used before, undercovers at small n (``benchmarks/interval_coverage.py``
  measures both: ``docs/intervals.md``).
* **A proportion's interval** (:func:`proportion_interval`): Clopper-Pearson (exact: at least
  its level for every n and p; ``scipy.stats.binomtest``).
* **Paired comparisons** (:func:`paired`): two residuals scored on the same cells; the median of
  the paired differences with its order-statistic interval and the Wilcoxon signed-rank p-value
  (``scipy.stats.wilcoxon``); several at once are adjusted by Holm's step-down (:func:`holm`).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["LEVEL", "median_interval", "order_coverage", "proportion_interval", "paired", "holm",
           "bootstrap_median_interval"]

LEVEL = 0.95


def order_coverage(n: int, j: int) -> float:
    """P(X_(j) <= median <= X_(n-j+1)) for n draws of a continuous distribution."""
    from scipy.stats import binom

    return float(1.0 - 2.0 * binom.cdf(j - 1, n, 0.5))


def median_interval(values, level: float = LEVEL) -> dict:
    """{median, low, high, level, n} of the finite ``values``: the order-statistic interval with
    the smallest width whose coverage is at least ``level`` (else the widest, [min, max], and its
    lower real level); None entries with no value, no interval with one."""
    x = np.sort(np.asarray([float(v) for v in values if _finite(v)], dtype=float))
    n = int(x.size)
    if n == 0:
        return {"median": None, "low": None, "high": None, "level": None, "n": 0}
    median = float(np.median(x))
    if n == 1:
        return {"median": median, "low": None, "high": None, "level": None, "n": 1}
    j = 1
    for candidate in range(n // 2, 0, -1):  # the narrowest (largest j) that reaches the level
        if order_coverage(n, candidate) >= level:
            j = candidate
            break
    return {"median": median, "low": float(x[j - 1]), "high": float(x[n - j]), "level": order_coverage(n, j),
            "n": n}


def bootstrap_median_interval(values, level: float = LEVEL, seed: int = 0, resamples: int = 2000):
    """(low, high) of the percentile bootstrap of the median (``scipy.stats.bootstrap``): kept to
    measure how far its coverage falls short at small n, not to report."""
    from scipy.stats import bootstrap

    x = np.asarray(values, dtype=float)
    res = bootstrap((x,), np.median, n_resamples=resamples, confidence_level=level, method="percentile",
                    rng=np.random.default_rng(seed), axis=-1)
    return res.confidence_interval.low, res.confidence_interval.high


def proportion_interval(k: int, n: int, level: float = LEVEL) -> dict:
    """{p, low, high, level, k, n}: the Clopper-Pearson interval of a proportion k / n."""
    if n == 0:
        return {"p": None, "low": None, "high": None, "level": None, "k": 0, "n": 0}
    from scipy.stats import binomtest

    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=level, method="exact")
    return {"p": k / n, "low": float(ci.low), "high": float(ci.high), "level": level, "k": int(k), "n": int(n)}


def paired(a, b, level: float = LEVEL) -> dict:
    """A against B on the same cells (``a[i]``, ``b[i]`` of cell i; pairs with a missing value
    left out): the median of a - b with its order-statistic interval, the Wilcoxon signed-rank
    p-value (two-sided; None below 6 pairs with a difference) and the counts."""
    d = [float(x) - float(y) for x, y in zip(a, b) if _finite(x) and _finite(y)]
    out = median_interval(d, level)
    out["pairs"] = len(d)
    nonzero = [v for v in d if v != 0.0]
    out["a_lower"] = sum(1 for v in d if v < 0)
    out["b_lower"] = sum(1 for v in d if v > 0)
    if len(nonzero) >= 6:
        from scipy.stats import wilcoxon

        out["p_value"] = float(wilcoxon(nonzero).pvalue)
    else:
        out["p_value"] = None
    return out


def holm(p_values: list[float | None]) -> list[float | None]:
    """Holm's step-down adjustment of several p-values (None stays None)."""
    indexed = sorted((p, i) for i, p in enumerate(p_values) if p is not None)
    m = len(indexed)
    adjusted: list[float | None] = [None] * len(p_values)
    running = 0.0
    for rank, (p, i) in enumerate(indexed):
        running = max(running, min(1.0, (m - rank) * p))
        adjusted[i] = running
    return adjusted


def _finite(v) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False
