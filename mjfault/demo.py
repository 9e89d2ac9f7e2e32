"""``make demo``: the flexible-link paper scenario on both plants, end to end.

Runs ``flexible-link-paper`` and ``flexible-link-healthy`` on the MuJoCo and
the nominal plant, writes recordings, raw arrays, metrics and plots under the
output folder, and prints the headline metrics.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mjfault.cli import metrics_table
from mjfault.config import load_scenario
from mjfault.pipeline import run_and_write
from mjfault.plotting import plot_runs

DEMO_SCENARIOS = ("flexible-link-paper", "flexible-link-healthy")


def headline_table(docs: list[dict]) -> str:
    """One line per run: NRMSE of every fault estimate over the metrics window,
    and the worst false-alarm rate over its residuals."""
    estimates = list(dict.fromkeys(k for d in docs for k in d["faults"]))
    head = f"{'scenario [plant]':<36}" + "".join(f"{k:>10}" for k in estimates) + f"{'max FAR':>10}"
    lines = ["headline metrics: NRMSE of each fault estimate (t in the metrics window), "
             "worst false-alarm rate", head]
    for d in docs:
        cells = "".join(f"{_cell(d['faults'].get(k, {}).get('nrmse')):>10}" for k in estimates)
        rates = [e["false_alarm_rate"] for e in d["detection"].values() if e["false_alarm_rate"] is not None]
        lines.append(f"{d['scenario'] + ' [' + d['plant'] + ']':<36}{cells}"
                     f"{_cell(max(rates) if rates else None):>10}")
    return "\n".join(lines)


def _cell(value) -> str:
    return "-" if value is None else f"{value:.4f}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mjfault.demo")
    parser.add_argument("--out", default="runs")
    args = parser.parse_args(argv)
    out = Path(args.out)
    status = 0
    npz, docs = [], []
    for name in DEMO_SCENARIOS:
        scenario = load_scenario(name)
        for kind in ("mujoco", "nominal"):
            _, doc, paths, error = run_and_write(scenario, kind, out)
            print(metrics_table(doc))
            npz.append(paths["npz"])
            docs.append(doc)
            if error is not None:
                print(f"mjfault: {error}", file=sys.stderr)
                status = 1
    for path in plot_runs(npz, out / "plots"):
        print(f"wrote {path}")
    print()
    print(headline_table(docs))
    print(f"recordings, arrays and metrics in {out}/ (`mjfault view {out}/flexible-link-paper.mujoco.rrd` "
          f"opens one in rerun's viewer, `mjfault inspect` summarises it)")
    return status


if __name__ == "__main__":
    sys.exit(main())
