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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mjfault.demo")
    parser.add_argument("--out", default="runs")
    args = parser.parse_args(argv)
    out = Path(args.out)
    status = 0
    npz = []
    for name in DEMO_SCENARIOS:
        scenario = load_scenario(name)
        for kind in ("mujoco", "nominal"):
            _, doc, paths, error = run_and_write(scenario, kind, out)
            print(metrics_table(doc))
            npz.append(paths["npz"])
            if error is not None:
                print(f"mjfault: {error}", file=sys.stderr)
                status = 1
    for path in plot_runs(npz, out / "plots"):
        print(f"wrote {path}")
    print(f"recordings, arrays and metrics in {out}/ (open a .rrd with the rerun viewer; "
          f"`mjfault inspect {out}/flexible-link-paper.mujoco.rrd` summarises one)")
    return status


if __name__ == "__main__":
    sys.exit(main())
