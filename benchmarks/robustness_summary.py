"""The opening tables of docs/robustness.md, from the reports `make robustness` wrote.

Per system, its observers side by side at a matched 1 % sample-wise false-alarm rate (thresholds
calibrated on the design point's healthy runs): at the design point (the one-knob sweep's cell of
the model's own plant, 8 sampled draws) and under the combined mismatch (the -mc sweep, 64
draws), and the paired comparison of the residuals meant for one fault on the -mc sweep's cells.
The tables go between the markers of docs/robustness.md.

    .venv/bin/python benchmarks/robustness_summary.py [--doc docs/robustness.md]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# system -> (its one-knob sweep's design-point group: the set value of the model's own plant)
SYSTEMS = {
    "car-4ws": ("seed 002, H-inf observer of the 4WS steering faults", {"mismatch.mass": 1.0}),
    "car-lane-keeping": ("seed 001, Takagi-Sugeno observer of the psi_L / y_L sensor faults", {"mismatch.mass": 1.0}),
    "hydraulic-slider": ("seed 000, SMO (actuator fault) and UIO (sensor faults)", {"mismatch.load_mass": 1.0}),
    "uav": ("seed 003, fault diagnosis observer of the elevator fault (with the DO and the SMC)", {"mismatch.mass": 1.0}),
    "flexible-link": ("seed 004, descriptor SMO + super-twisting observer, and the EKF baseline",
                      {"mismatch.link_mass": 1.0}),
}
RULE, LEVEL = "sample", "0.01"
BEGIN, END = "<!-- matched-far tables (benchmarks/robustness_summary.py) -->", "<!-- end of the matched-far tables -->"


def _f(v, spec=".3g") -> str:
    return "-" if v is None else format(v, spec)


def _delay(d: dict) -> str:
    if d["median"] is None:
        return "-"
    if d["low"] is None:
        return _f(d["median"])
    return f"{_f(d['median'])} [{_f(d['low'])}, {_f(d['high'])}]"


def _detect(d: dict) -> str:
    return "-" if d["p"] is None else f"{d['p']:.2f} [{d['low']:.2f}, {d['high']:.2f}]"


def tables(root: Path) -> str:
    lines = []
    for system, (title, point) in SYSTEMS.items():
        one = json.loads((root / system / "report.json").read_text())
        mc = json.loads((root / f"{system}-mc" / "report.json").read_text())
        at_point = [m for m in one["matched"] if m["rule"] == RULE and m["level"] == LEVEL
                    and all(m["set"].get(k) == v for k, v in point.items())]
        at_mc = {m["name"]: m for m in mc["matched"] if m["rule"] == RULE and m["level"] == LEVEL}
        lines += [f"**{title}** (`{system}`, `{system}-mc`): thresholds for {float(LEVEL):.0%} sample-wise, "
                  "design point (8 draws) / combined mismatch (64 draws)", "",
                  "| residual | twins' FAR | twins that alarmed | P(detect) [95 %] | median delay [s] [interval] | "
                  "alarm already on at onset | lost control |",
                  "|---|---|---|---|---|---|---|"]
        for m in at_point:
            w = at_mc.get(m["name"])
            if w is None:
                continue
            lines.append(
                f"| {m['name']} | {_f(m['twin_far'])} / {_f(w['twin_far'])} | "
                f"{m['twins_alarmed']['k']}/{m['twins_alarmed']['n']} / {w['twins_alarmed']['k']}/{w['twins_alarmed']['n']} | "
                f"{_detect(m['detection'])} / {_detect(w['detection'])} | {_delay(m['delay'])} / {_delay(w['delay'])} | "
                f"{m['alarm_at_onset']} / {w['alarm_at_onset']} | {m['lost_control']} of {m['runs']} / "
                f"{w['lost_control']} of {w['runs']} |")
        pairs = [p for p in mc["paired"] if p["rule"] == RULE and p["level"] == LEVEL]
        if pairs:
            lines += ["", "Paired, under the combined mismatch (the same 64 cells):", "",
                      "| A | B | pairs both detected | A - B delay [s], median [interval; level] | A earlier / B earlier | "
                      "Wilcoxon p (Holm) | detected by A only / B only (McNemar p) |", "|---|---|---|---|---|---|---|"]
            for p in pairs:
                d = p["delay_difference"]
                interval = ("-" if d["median"] is None else
                            f"{_f(d['median'])}" + ("" if d["low"] is None else
                                                    f" [{_f(d['low'])}, {_f(d['high'])}; {d['level']:.1%}]"))
                pv = "-" if d["p_value"] is None else f"{d['p_value']:.2g} ({p['p_holm']:.2g})"
                lines.append(f"| {p['a']} | {p['b']} | {d['pairs']} | {interval} | {d['a_lower']} / {d['b_lower']} | "
                             f"{pv} | {p['detected_only_a']} / {p['detected_only_b']} ({_f(p['mcnemar_p'], '.2g')}) |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--doc", default="docs/robustness.md")
    parser.add_argument("--root", default="docs/robustness")
    args = parser.parse_args(argv)
    text = tables(Path(args.root))
    doc = Path(args.doc)
    body = doc.read_text()
    if BEGIN in body and END in body:
        body = body[:body.index(BEGIN) + len(BEGIN)] + "\n\n" + text + "\n" + body[body.index(END):]
        doc.write_text(body)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
