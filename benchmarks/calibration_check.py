"""Do calibrated thresholds keep their guarantee on runs they have not seen? (docs/calibration.md)

The hydraulic slider on MuJoCo (``hydraulic-slider-combined``), where the scenario's own
thresholds (tuned on the nominal plant) raise 70 % false alarms: thresholds calibrated for a 1 %
sample-wise false-alarm rate on the healthy twins of seeds 0-19 (K = 20, k = 20: P(a new healthy
run's rate > 1 %) <= 5 %), then

* the false-alarm rates of 20 held-out healthy runs (seeds 100-119): how many exceed 1 %, and the
  pooled rate, against the stated bound;
* what the calibrated thresholds cost against the scenario's: detection delay, missed episodes
  and alarms at onset of the 20 fault runs on the same seeds, their false alarms from their twins.

    .venv/bin/python benchmarks/calibration_check.py [--out docs/calibration.md]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

SCENARIO = "hydraulic-slider-combined"
CALIBRATION = range(0, 20)
EVALUATION = range(100, 120)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/calibration.md")
    args = parser.parse_args(argv)
    from scipy.stats import binom

    from mjfault.calibration import calibrate
    from mjfault.config import load_scenario
    from mjfault.faults.injector import healthy_twin
    from mjfault.intervals import proportion_interval
    from mjfault.metrics import metrics_for
    from mjfault.sim.batch import BatchSession

    work = Path(tempfile.mkdtemp(prefix="mjfault-calibration-check-"))
    path = calibrate(SCENARIO, work / "thresholds.json", plants=("mujoco",), seeds=CALIBRATION,
                     levels={"sample": (0.01,)}, progress=False)
    doc = json.loads(path.read_text())
    thresholds = {k: e["threshold"] for k, e in doc["kinds"]["mujoco"]["sample"]["0.01"].items()}
    residuals = list(thresholds)
    own = load_scenario(SCENARIO)
    calibrated = load_scenario(SCENARIO, [f"thresholds='{path}'"])
    # held-out healthy runs (the twins of the evaluation seeds) at the calibrated thresholds
    healthy = BatchSession(cells=[(healthy_twin(calibrated), s) for s in EVALUATION], plant_kind="mujoco").run()
    window = (healthy[0].t >= own["metrics"]["window"][0]) & (healthy[0].t <= own["metrics"]["window"][1])
    rates = {k: [float(r.alarms[k][window].mean()) for r in healthy] for k in residuals}
    # fault runs with their twins, the scenario's thresholds against the calibrated
    scored = {}
    for label, scenario in (("scenario's", own), ("calibrated", calibrated)):
        cells = [(scenario, s) for s in EVALUATION] + [(healthy_twin(scenario), s) for s in EVALUATION]
        results = BatchSession(cells=cells, plant_kind="mujoco").run()
        n = len(EVALUATION)
        scored[label] = [metrics_for(r, twin=t) for r, t in zip(results[:n], results[n:])]
    lines = ["# Calibrated thresholds on held-out runs", "",
             f"`benchmarks/calibration_check.py`: `{SCENARIO}` on MuJoCo. Thresholds for a 1 % sample-wise "
             f"false-alarm rate from the healthy twins of seeds {CALIBRATION.start}-{CALIBRATION.stop - 1} "
             f"(K = {len(CALIBRATION)}, k = {doc['kinds']['mujoco']['sample']['0.01'][residuals[0]]['k']}: "
             f"{doc['kinds']['mujoco']['sample']['0.01'][residuals[0]]['guarantee']}), judged on "
             f"{len(EVALUATION)} held-out healthy runs (seeds {EVALUATION.start}-{EVALUATION.stop - 1}) and on "
             "the fault runs of those seeds, whose false alarms come from their healthy twins.", "",
             "## False alarms of held-out healthy runs", "",
             "| residual | threshold | runs above 1 % | P(that many or more \\| 5 %) | pooled rate | largest run |",
             "|---|---|---|---|---|---|"]
    for k in residuals:
        above = sum(r > 0.01 for r in rates[k])
        tail = float(binom.sf(above - 1, len(EVALUATION), 0.05)) if above else 1.0
        lines.append(f"| {k} | {thresholds[k]:.4g} | {above} / {len(EVALUATION)} | {tail:.2f} | "
                     f"{np.mean(rates[k]):.4f} | {max(rates[k]):.4f} |")
    within = [sum(r > 0.01 for r in rates[k]) for k in residuals]
    lines += ["", "The bound is on the probability that a new healthy run exceeds 1 %; with it at 5 %, the "
              f"count above 1 % among 20 runs is binomial(20, <= 0.05): {', '.join(map(str, within))} here. "
              "The third column is the chance of a count at least this large were the rate exactly 5 %.", "",
              "## What the calibrated thresholds cost", "",
              "| residual | thresholds | threshold | twins' false-alarm rate | runs alarmed (twins) | detected | "
              "missed | alarm at onset | delay, median [min, max] [s] |", "|---|---|---|---|---|---|---|---|---|"]
    for k in residuals:
        for label, docs in scored.items():
            d = [m["detection"][k] for m in docs]
            delays = [x["detection_delay_s"] for x in d if x["detection_delay_s"] is not None]
            alarmed = proportion_interval(sum(x["twin_alarmed"] for x in d), len(d))
            span = (f"{np.median(delays):.3f} [{min(delays):.3f}, {max(delays):.3f}]" if delays else "-")
            lines.append(f"| {k} | {label} | {d[0]['threshold']:.4g} | {np.mean([x['false_alarm_rate'] for x in d]):.4f} | "
                         f"{alarmed['k']} / {alarmed['n']} | {sum(x['detected_episodes'] for x in d)} / "
                         f"{sum(x['episodes'] for x in d)} | {sum(x['missed_episodes'] for x in d)} | "
                         f"{sum(x['alarm_at_onset_episodes'] for x in d)} | {span} |")
    lines.append("")
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
