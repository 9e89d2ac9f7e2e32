"""How often each interval method of a median covers the true median: the table behind the
report's intervals (``docs/intervals.md``).

For n = 3, 5, 10, 30 draws of known distributions (their medians known exactly) and REPS
replicates each, seeded: the percentile bootstrap at 95 % (what ``mjfault report`` printed before
issue 26), scipy's BCa bootstrap at 95 %, and the order-statistic interval the report prints now
(the narrowest (X_(j), X_(n-j+1)) with coverage >= 95 %, else [min, max], with its real level;
``mjfault.intervals.median_interval``). The printed level of an interval is what this table
measures for its method at that n.

    .venv/bin/python benchmarks/interval_coverage.py [--reps 10000] [--out docs/intervals.md]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

NS = (3, 5, 10, 30)
REPS = 10000
SEED = 26


def distributions():
    """name -> (draw(rng, shape), true median)."""
    return {
        "normal": (lambda rng, shape: rng.normal(0.0, 1.0, shape), 0.0),
        "lognormal (sigma 1)": (lambda rng, shape: rng.lognormal(0.0, 1.0, shape), 1.0),
        "exponential": (lambda rng, shape: rng.exponential(1.0, shape), math.log(2.0)),
        "uniform": (lambda rng, shape: rng.uniform(0.0, 1.0, shape), 0.5),
        "bimodal (0.7 N(0,1) + 0.3 N(4,1))": (_bimodal, _bimodal_median()),
    }


def _bimodal(rng, shape):
    pick = rng.uniform(size=shape) < 0.7
    return np.where(pick, rng.normal(0.0, 1.0, shape), rng.normal(4.0, 1.0, shape))


def _bimodal_median() -> float:
    from scipy.optimize import brentq
    from scipy.stats import norm

    return float(brentq(lambda x: 0.7 * norm.cdf(x) + 0.3 * norm.cdf(x - 4.0) - 0.5, -2.0, 4.0))


def coverage(reps: int = REPS, seed: int = SEED) -> list[dict]:
    from scipy.stats import bootstrap

    from mjfault.intervals import median_interval

    rows = []
    for d, (name, (draw, median)) in enumerate(distributions().items()):
        for n in NS:
            rng = np.random.default_rng([seed, d, n])
            x = draw(rng, (reps, n))
            order = [median_interval(row) for row in x]
            hit_order = np.mean([o["low"] <= median <= o["high"] for o in order])
            out = {"distribution": name, "n": n, "reps": reps,
                   "order_statistic": float(hit_order), "order_statistic_level": order[0]["level"]}
            for method in ("percentile", "BCa"):
                res = bootstrap((x,), np.median, axis=-1, n_resamples=999, confidence_level=0.95, method=method,
                                rng=np.random.default_rng([seed, d, n, 1]), batch=200)
                lo, hi = res.confidence_interval.low, res.confidence_interval.high
                ok = np.isfinite(lo) & np.isfinite(hi)
                out[method] = float(np.mean(ok & (lo <= median) & (median <= hi)))
            rows.append(out)
    return rows


def markdown(rows: list[dict], reps: int) -> str:
    lines = [
        "# Coverage of the median's intervals",
        "",
        "How often an interval of the median of n values covers the true median, measured on "
        f"{reps} seeded replicates per cell (`benchmarks/interval_coverage.py`; Monte Carlo error "
        f"about +-{2 * math.sqrt(0.95 * 0.05 / reps):.3f} at 95 %). The bootstraps are asked for 95 %; "
        "the order-statistic interval (what `mjfault report` prints) is the narrowest "
        "(X_(j), X_(n-j+1)) whose exact coverage, 1 - 2 BinomCDF(j - 1; n, 1/2) for every continuous "
        "distribution, reaches 95 %, else [min, max] with its lower level; its level column is that "
        "exact level, which the report prints beside the interval. That level is a theorem for "
        "continuous data, so its measured column checks the code: over 20 cells one or two "
        "cells 2-3 standard errors off are the seed's draw, and the pooled lines below weigh them.",
        "",
        "| distribution | n | percentile bootstrap (95 %) | BCa bootstrap (95 %) | order statistic | its exact level |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['distribution']} | {r['n']} | {r['percentile']:.3f} | {r['BCa']:.3f} | "
                     f"{r['order_statistic']:.3f} | {r['order_statistic_level']:.3f} |")
    err = 2 * math.sqrt(0.95 * 0.05 / reps)
    lines.append("")
    for n in NS:
        mine = [r for r in rows if r["n"] == n]
        short = sum(1 for r in mine if r["percentile"] < 0.95 - err)
        # (each level's own Monte Carlo error: two standard errors of a rate at that level)
        held = sum(1 for r in mine if r["order_statistic"] >= r["order_statistic_level"] - 2 * math.sqrt(
            r["order_statistic_level"] * (1 - r["order_statistic_level"]) / reps))
        level = mine[0]["order_statistic_level"]
        pooled = sum(r["order_statistic"] for r in mine) / len(mine)
        z = (pooled - level) / math.sqrt(level * (1 - level) / (reps * len(mine)))
        lines.append(f"- n = {n}: the percentile bootstrap falls short of 95 % by more than the Monte Carlo "
                     f"error on {short} of {len(mine)} distributions; the order-statistic interval reaches its "
                     f"stated {level:.1%} within two standard errors on {held} of {len(mine)} (by chance alone "
                     f"one cell in 20 falls outside), pooled over the {len(mine)}: {pooled:.4f}, "
                     f"{z:+.1f} standard errors from {level:.4f}.")
    lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=REPS)
    parser.add_argument("--out", default="docs/intervals.md")
    parser.add_argument("--json", default="benchmarks/results/interval_coverage.json")
    args = parser.parse_args(argv)
    rows = coverage(args.reps)
    Path(args.out).write_text(markdown(rows, args.reps))
    Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    print(markdown(rows, args.reps))
    return 0


if __name__ == "__main__":
    sys.exit(main())
