"""``mjfault report TABLE``: a sweep's table summarised, as markdown, JSON and PNGs.

Rows of a sweep (:mod:`mjfault.sweep`) that differ only by seed and by their draw (a sampled
design's ``draw.*`` values) form one group: per scenario, plant kind and the grid or case values
the cell set. Only the runs that finished are scored; a run that lost control, diverged or
stopped is counted in its own column, never in a median.

* **Headline metrics** (fault NRMSE, false-alarm rate, detection delay, AUC, tracking eta): per
  group the median over its runs with the distribution-free order-statistic interval of the
  median and that interval's real level (:func:`mjfault.intervals.median_interval`: 97.9 % at
  n = 10, 75 % at n = 3, where no interval of three values reaches 95 %), and what was sampled
  ("noise only": the seed drives the sensor noise alone; else the sampled axes).
* **Matched false-alarm rates** (the ``matched.*`` columns of cells scored against a calibration
  file, :mod:`mjfault.calibration`): per group, rule, level and residual, the detection
  probability over the fault episodes (pooled, Clopper-Pearson interval), the median delay of the
  detecting cells (order-statistic interval), the missed and alarm-at-onset episodes, the
  healthy twins' false-alarm rate (sample-wise mean, and the fraction of twins that alarmed at
  all), and the delay-aware ROC: P(detected within D) against the twins' measured rate.
* **Paired comparisons**: two residuals of one fault, on the same cells: the median paired
  difference of their delays with its interval and the Wilcoxon signed-rank p-value, and the
  exact McNemar test of their detections; p-values are adjusted across the report by Holm's
  step-down, and say so.

One PNG per scenario and plant kind draws each headline metric against each swept value (one
line per estimate or residual, the interval as a band, each observer in its run-figure colour),
and one more the delay-aware ROC where the table has matched columns. The report is the same
bytes for the same table.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from pathlib import Path

import numpy as np

from mjfault.errors import ConfigError

__all__ = ["HEADLINE", "METRIC_UNITS", "compare", "figures", "matched", "summarise", "write_report"]

# metric family -> the table columns it gathers (estimate or residual name in the group)
HEADLINE = {
    "nrmse": re.compile(r"^faults\.(?P<name>.+)\.nrmse$"),
    "false_alarm_rate": re.compile(r"^detection\.(?P<name>.+)\.false_alarm_rate$"),
    "detection_delay_s": re.compile(r"^detection\.(?P<name>.+)\.detection_delay_s$"),
    "auc": re.compile(r"^detection\.(?P<name>.+)\.auc$"),
    "eta_percent": re.compile(r"^tracking\.eta_percent\.(?P<name>.+)$"),
}
LEVEL = 0.95


def _finite(v) -> bool:
    """A finite number (not a bool, a string, None or an integer beyond a double's range)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def _shown(v):
    """A table value as the report's JSON can hold it: a non-finite or huge number as text."""
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)
    if isinstance(v, int) and not isinstance(v, bool) and not _finite(v):
        return str(v)
    return v


# what a report's file names are built from: a scenario name as scenarios allow it (never a path)
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")


def _check_rows(rows: list[dict], where: str) -> None:
    """The columns a report builds names and groups from: a scenario name (it names files, so
    never a path), a plant kind, a status (string)."""
    from mjfault.kinds import PLANT_KINDS

    for i, row in enumerate(rows):
        scenario, plant, status = row.get("scenario"), row.get("plant"), row.get("status", "ok")
        if not isinstance(scenario, str) or not _NAME.fullmatch(scenario):
            raise ConfigError(f"report: {where}: row {i}: scenario = {str(scenario)[:80]!r}; allowed: a scenario "
                              "name (1-100 letters, digits, '_', '-', '.', starting with a letter or digit)")
        if plant not in PLANT_KINDS:
            raise ConfigError(f"report: {where}: row {i}: plant = {str(plant)[:80]!r}; allowed: "
                              f"{', '.join(PLANT_KINDS)}")
        if not isinstance(status, str) or len(status) > 100:
            raise ConfigError(f"report: {where}: row {i}: status = {str(status)[:80]!r}; allowed: a run's "
                              "status (ok, diverged, lost_control, stopped)")


def _groups(rows: list[dict]) -> tuple[list[str], dict[tuple, list[dict]]]:
    """The set.* columns, and (scenario, plant, set values as JSON) -> the group's rows."""
    sets = [c for c in rows[0] if c.startswith("set.")]  # (a table's rows share its columns)
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        key = (row["scenario"], row["plant"], tuple(json.dumps(_shown(row.get(c)), sort_keys=True) for c in sets))
        groups.setdefault(key, []).append(row)
    return sets, groups


def _sampled(members: list[dict]) -> str:
    """What the group's runs sample: "noise only" (the seed), else the sampled axes too."""
    axes = sorted({c[len("draw."):] for row in members for c in row if c.startswith("draw.")})
    return "noise only" if not axes else "noise and " + ", ".join(axes)


def _outcomes(members: list[dict]) -> dict:
    return {"runs": len(members), **{status: sum(1 for r in members if r.get("status", "ok") == status)
                                     for status in ("lost_control", "diverged", "stopped")}}


def summarise(rows: list[dict], where: str = "table") -> list[dict]:
    """One entry per group (scenario, plant, set values) and headline column: the median of the
    group's finished runs with its order-statistic interval and that interval's level. A run
    that lost control, diverged or stopped is counted apart (``runs``, ``lost_control``,
    ``diverged``, ``stopped``), never averaged in."""
    from mjfault.intervals import median_interval

    if not rows:
        raise ConfigError("report: the table has no rows")
    _check_rows(rows, where)
    sets, groups = _groups(rows)
    columns = list(dict.fromkeys((c, family, m.group("name")) for family, rx in HEADLINE.items()
                                 for row in rows[:1] for c in row if (m := rx.match(c))))
    out = []
    for (scenario, plant, values), members in groups.items():
        finished = [r for r in members if r.get("status", "ok") == "ok"]
        for column, family, name in columns:
            interval = median_interval([r.get(column) for r in finished], LEVEL)
            out.append({"scenario": scenario, "plant": plant,
                        "set": {c[4:]: json.loads(v) for c, v in zip(sets, values)},
                        "metric": family, "name": name, "column": column, **_outcomes(members),
                        "sampled": _sampled(members), "seeds": interval["n"],
                        "median": interval["median"], "low": interval["low"], "high": interval["high"],
                        "level": interval["level"]})
    return out


_MATCHED = re.compile(r"^matched\.(?P<rule>sample|run)\.(?P<level>\d+(?:\.\d+)?(?:e-\d+)?)\.(?P<name>.+)\.episodes$")


def _matched_keys(rows: list[dict]) -> list[tuple[str, str, str]]:
    """(rule, level, residual) of every ``matched.*`` column, in column order (a table's rows
    share its columns)."""
    return list(dict.fromkeys((m.group("rule"), m.group("level"), m.group("name"))
                              for c in rows[0] if (m := _MATCHED.match(c))))


def matched(rows: list[dict], where: str = "table") -> list[dict]:
    """Per group, rule, level and residual: the scores at that calibrated threshold (module
    docstring), from the ``matched.*`` columns of the group's finished runs."""
    from mjfault.intervals import median_interval, proportion_interval

    if not rows:
        return []
    _check_rows(rows, where)
    sets, groups = _groups(rows)
    keys = _matched_keys(rows)
    out = []
    for (scenario, plant, values), members in groups.items():
        finished = [r for r in members if r.get("status", "ok") == "ok"]
        for rule, level, name in keys:
            base = f"matched.{rule}.{level}.{name}"

            def total(field):
                return sum(int(r.get(f"{base}.{field}") or 0) for r in finished)

            episodes = total("episodes")
            detected = total("detected_episodes")
            delays = [r.get(f"{base}.detection_delay_s") for r in finished]
            far = [r.get(f"{base}.false_alarm_rate") for r in finished if _finite(r.get(f"{base}.false_alarm_rate"))]
            alarmed = [r.get(f"{base}.alarmed") for r in finished if r.get(f"{base}.alarmed") is not None]
            prefix = f"{base}.detected_within."  # (the delay itself has a decimal point: 0.05)
            within = sorted({c[len(prefix):] for c in finished[0] if c.startswith(prefix)},
                            key=float) if finished else []
            out.append({
                "scenario": scenario, "plant": plant, "set": {c[4:]: json.loads(v) for c, v in zip(sets, values)},
                "rule": rule, "level": level, "name": name, **_outcomes(members), "sampled": _sampled(members),
                "cells": len(finished), "episodes": episodes, "detected": detected,
                "missed": total("missed_episodes"), "alarm_at_onset": total("alarm_at_onset_episodes"),
                "detection": proportion_interval(detected, episodes, LEVEL),
                "delay": median_interval(delays, LEVEL),
                "twin_far": float(np.mean(far)) if far else None,
                "twins_alarmed": proportion_interval(sum(bool(a) for a in alarmed), len(alarmed), LEVEL),
                "within": {d: (total(f"detected_within.{d}") / episodes if episodes else None) for d in within},
            })
    return out


def compare(rows: list[dict], where: str = "table") -> list[dict]:
    """Paired comparisons: per group, rule and level, every two residuals meant for the same
    fault (``detection.<residual>.fault``), on the cells both were scored on: the paired delay
    differences (A - B; both detected) and the exact McNemar test of their detections. The
    delay p-values are Holm-adjusted across the report (``p_holm``)."""
    from scipy.stats import binomtest

    from mjfault.intervals import holm, paired

    if not rows:
        return []
    _check_rows(rows, where)
    sets, groups = _groups(rows)
    faults = {}
    for c in rows[0]:
        m = re.match(r"^detection\.(?P<name>.+)\.fault$", c)
        if m:
            faults.setdefault(rows[0][c], []).append(m.group("name"))
    keys = _matched_keys(rows)
    out = []
    for (scenario, plant, values), members in groups.items():
        finished = [r for r in members if r.get("status", "ok") == "ok"]
        for rule, level in dict.fromkeys((r, lv) for r, lv, _ in keys):
            for fault, names in faults.items():
                names = [n for n in names if (rule, level, n) in keys]
                for i, a in enumerate(names):
                    for b in names[i + 1:]:
                        da = [r.get(f"matched.{rule}.{level}.{a}.detection_delay_s") for r in finished]
                        db = [r.get(f"matched.{rule}.{level}.{b}.detection_delay_s") for r in finished]
                        ha = [bool(r.get(f"matched.{rule}.{level}.{a}.detected_episodes")) for r in finished]
                        hb = [bool(r.get(f"matched.{rule}.{level}.{b}.detected_episodes")) for r in finished]
                        only_a = sum(1 for x, y in zip(ha, hb) if x and not y)
                        only_b = sum(1 for x, y in zip(ha, hb) if y and not x)
                        mcnemar = (binomtest(min(only_a, only_b), only_a + only_b, 0.5).pvalue
                                   if only_a + only_b else None)
                        out.append({"scenario": scenario, "plant": plant,
                                    "set": {c[4:]: json.loads(v) for c, v in zip(sets, values)},
                                    "rule": rule, "level": level, "fault": fault, "a": a, "b": b,
                                    "sampled": _sampled(members), "delay_difference": paired(da, db, LEVEL),
                                    "detected_only_a": only_a, "detected_only_b": only_b,
                                    "mcnemar_p": None if mcnemar is None else float(mcnemar)})
    adjusted = holm([c["delay_difference"]["p_value"] for c in out])
    for c, p in zip(out, adjusted):
        c["p_holm"] = p
    return out


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def _interval(e: dict, key: str = "median") -> str:
    if e.get(key) is None:
        return "-"
    if e.get("low") is None:
        return _fmt(e[key])
    return f"{_fmt(e[key])} [{_fmt(e['low'])}, {_fmt(e['high'])}; {e['level']:.1%}]"


def _markdown(summary: list[dict], scores: list[dict] = (), pairs: list[dict] = ()) -> str:
    lines = ["# Sweep report\n",
             "Medians over each group's runs that finished, with the distribution-free order-statistic "
             "interval of the median and that interval's own level (`mjfault.intervals`; at n = 10 it is "
             "97.9 %, at n = 3 no interval reaches 95 % and [min, max] is 75 %). A run that lost control "
             "(left its operating envelope) or diverged is counted in its own column, never in a median; "
             "`runs` counts all, `n` those scored. `sampled` says what a group's runs vary: the noise "
             "alone (the seed), or sampled faults and mismatch too.\n"]
    by_system: dict[tuple, list[dict]] = {}
    for s in summary:
        by_system.setdefault((s["scenario"], s["plant"]), []).append(s)
    for (scenario, plant), entries in by_system.items():
        lines.append(f"## {scenario} [{plant}]\n")
        mine = [m for m in scores if (m["scenario"], m["plant"]) == (scenario, plant)]
        if mine:
            lines += _matched_markdown(mine)
        comparisons = [c for c in pairs if (c["scenario"], c["plant"]) == (scenario, plant)]
        if comparisons:
            lines += _pairs_markdown(comparisons)
        lines.append("### Headline metrics\n")
        columns = list(dict.fromkeys((e["metric"], e["name"]) for e in entries))
        set_keys = list(entries[0]["set"])
        header = [*set_keys, "runs", "lost control", "diverged", "n", "sampled", *(f"{m} {n}" for m, n in columns)]
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        rows: dict[str, dict] = {}
        for e in entries:
            rows.setdefault(json.dumps(e["set"], sort_keys=True), {})[(e["metric"], e["name"])] = e
        for key, cells in rows.items():
            values = json.loads(key)
            first = next(iter(cells.values()))
            text = (["-" if values[k] is None else str(values[k]) for k in set_keys]
                    + [str(first["runs"]), str(first["lost_control"]), str(first["diverged"] + first["stopped"]),
                       str(first["seeds"]), first["sampled"]])
            for col in columns:
                e = cells.get(col)
                text.append("-" if e is None else _interval(e))
            lines.append("| " + " | ".join(text) + " |")
        lines.append("")
    return "\n".join(lines)


def _set_label(values: dict) -> str:
    return ", ".join(f"{k} = {v}" for k, v in values.items() if v is not None) or "-"


def _matched_markdown(scores: list[dict]) -> list[str]:
    lines = ["### At matched false-alarm rates\n",
             "Thresholds calibrated on healthy runs (the rule and level: `sample` = the fraction of a "
             "healthy run's samples in alarm, `run` = the probability that a healthy run alarms at "
             "all), false alarms measured on each cell's healthy twin. P(detect): detected fault "
             "episodes over all, with its Clopper-Pearson 95 % interval; the delay: median over the "
             "detecting cells [order-statistic interval; level].\n",
             "| set | rule | level | residual | cells | twin FAR | twins alarmed | P(detect) | delay [s] | "
             "missed | at onset |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in scores:
        d, ta = m["detection"], m["twins_alarmed"]
        p = "-" if d["p"] is None else f"{d['p']:.3f} [{d['low']:.3f}, {d['high']:.3f}] ({d['k']}/{d['n']})"
        alarmed = "-" if ta["p"] is None else f"{ta['p']:.3f} ({ta['k']}/{ta['n']})"
        lines.append(f"| {_set_label(m['set'])} | {m['rule']} | {m['level']} | {m['name']} | {m['cells']} | "
                     f"{_fmt(m['twin_far'])} | {alarmed} | {p} | {_interval(m['delay'])} | {m['missed']} | "
                     f"{m['alarm_at_onset']} |")
    return lines + [""]


def _pairs_markdown(pairs: list[dict]) -> list[str]:
    lines = ["### Paired comparisons (the same cells)\n",
             "A - B: the median paired difference of the detection delays on the cells both detected, "
             "[order-statistic interval; level], the Wilcoxon signed-rank p-value and its Holm adjustment "
             "over every comparison of this report; cells only A / only B detected, with the exact "
             "McNemar p-value.\n",
             "| set | rule | level | A | B | pairs | A - B delay [s] | A earlier / B earlier | p (Holm) | "
             "only A / only B detected | McNemar p |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in pairs:
        d = c["delay_difference"]
        p = "-" if d["p_value"] is None else f"{d['p_value']:.3g} ({c['p_holm']:.3g})"
        lines.append(f"| {_set_label(c['set'])} | {c['rule']} | {c['level']} | {c['a']} | {c['b']} | {d['pairs']} | "
                     f"{_interval(d)} | {d['a_lower']} / {d['b_lower']} | {p} | {c['detected_only_a']} / "
                     f"{c['detected_only_b']} | {_fmt(c['mcnemar_p'])} |")
    return lines + [""]


def _numeric(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# the unit of each headline metric (mjfault.metrics): NRMSE is the RMSE over the range of the
# true fault, the false-alarm rate a fraction of the fault-free samples
METRIC_UNITS = {"nrmse": "1", "false_alarm_rate": "1", "detection_delay_s": "s", "auc": "1",
                "eta_percent": "%"}
# what a figure's axis says of each family (a ratio goes without a "[1]"; report.md defines each)
METRIC_LABELS = {"nrmse": "NRMSE of the fault estimate", "false_alarm_rate": "false-alarm rate",
                 "detection_delay_s": "detection delay [s]", "auc": "AUC", "eta_percent": "eta [%]"}
LINESTYLES = ("-", "--", ":", "-.")
MARKERS = ("o", "s", "^", "D", "v")


def _system(scenario: str, plant_kind: str) -> tuple[dict, list]:
    """What the table alone does not say, from the shipped scenario of that name: the unit of
    each mismatch knob, and the observers in the scenario's order (their colours in the run
    figures). A scenario file's own name may not resolve: its knobs then go without a unit (the
    generic ones keep theirs) and the observers take the table's order."""
    from mjfault.config import load_scenario, scenario_names
    from mjfault.mismatch import GENERIC_KNOBS
    from mjfault.plants import plant_class

    knobs, observers = dict(GENERIC_KNOBS), []
    if scenario in scenario_names():  # (never a path: a table's name is no file to open)
        resolved = load_scenario(scenario)
        with contextlib.suppress(ConfigError):  # a plant kind the table names but the plant lacks
            knobs.update(plant_class(resolved["plant"], plant_kind).mismatch_knobs)
        observers = [spec["name"] for spec in resolved["observers"] if spec.get("enabled", True)]
    return {f"mismatch.{k}": knob.unit for k, knob in knobs.items()}, observers


def _line_styles(entries: list[dict], knob: str, set_keys: list[str], observers: list[str]) -> dict[str, tuple]:
    """label -> (colour, line style, marker): each observer its own colour, as in the run
    figures and recordings (``record.observer_colour`` in the scenario's order, then the
    table's); its estimates and residuals, and the other swept values, by line style and
    marker."""
    from mjfault.style import observer_colour

    observers = list(observers)
    styles: dict[str, tuple] = {}
    within: dict[str, int] = {}
    for e in entries:
        owner = e["name"].split("/", 1)[0] if "/" in e["name"] else e["metric"]
        if owner not in observers:
            observers.append(owner)
        label = _line_label(e, knob, set_keys)
        if label not in styles:
            k = within.get(owner, 0)
            within[owner] = k + 1
            colour = tuple(c / 255 for c in observer_colour(observers, owner))
            styles[label] = (colour, LINESTYLES[k % len(LINESTYLES)], MARKERS[k % len(MARKERS)])
    return styles


def _knob_label(knob: str, units: dict) -> str:
    """A swept knob as an axis says it: a scale knob ("x") as a multiple of the scenario's own
    value, any other with its unit."""
    from mjfault.plotting import axis_label

    unit = units.get(knob, "")
    return f"{knob} (x the scenario's value)" if unit == "x" else axis_label(knob, unit)


def display_name(name: str) -> str:
    """A table name as a figure says it: a per-period entry ``reallocation[0]`` (the tracking
    periods' list) as ``reallocation, period 1``."""
    base, bracket, index = name.partition("[")
    return f"{base}, period {int(index.rstrip(']')) + 1}" if bracket and index.rstrip("]").isdigit() else name


def _line_label(e: dict, knob: str, set_keys: list[str]) -> str:
    others = ", ".join(f"{k}={e['set'][k]}" for k in set_keys if k != knob and e["set"][k] is not None)
    return display_name(e["name"]) + (f" ({others})" if others else "")


def figures(summary: list[dict]) -> dict[tuple[str, str], object]:
    """(scenario, plant kind) -> a matplotlib Figure in the run figures' style
    (``mjfault.plotting``): a panel per metric family and swept numeric value, units on both
    axes, each observer its own colour, the interval as a band, the scenario's own plant (1 x)
    marked on a scale knob's axis; the families go into columns where they would make the
    figure more than twice as tall as wide. Systems where nothing numeric was swept have none
    (the markdown table says it all)."""
    from mjfault.plotting import axis_label, bottom_labels, panel_grid, plt  # (plotting picks Agg)

    out = {}
    by_system: dict[tuple, list[dict]] = {}
    for s in summary:
        by_system.setdefault((s["scenario"], s["plant"]), []).append(s)
    for (scenario, plant), entries in by_system.items():
        set_keys = list(entries[0]["set"])
        knobs = [k for k in set_keys if len({json.dumps(e["set"][k]) for e in entries if _numeric(e["set"][k])}) > 1]
        if not knobs:
            continue
        units, observers = _system(scenario, plant)
        families = list(dict.fromkeys(e["metric"] for e in entries))
        rows, cols, size = panel_grid(len(families), group=len(knobs))
        fig, axes = plt.subplots(rows, cols * len(knobs), figsize=size, squeeze=False, sharex="col",
                                 layout="constrained")
        for i in range(len(families), rows * cols):  # (the last column of families may be short)
            for c in range(len(knobs)):
                axes[i % rows, (i // rows) * len(knobs) + c].set_visible(False)
        for c, knob in enumerate(knobs):
            styles = _line_styles([e for e in entries if _numeric(e["set"][knob])], knob, set_keys, observers)
            for i, family in enumerate(families):
                ax, lines = axes[i % rows, (i // rows) * len(knobs) + c], {}
                for e in entries:
                    if e["metric"] != family or e["median"] is None or not _numeric(e["set"][knob]):
                        continue
                    label = _line_label(e, knob, set_keys)
                    lines.setdefault(label, []).append((e["set"][knob], e["median"], e["low"], e["high"]))
                for label, points in lines.items():
                    points.sort()
                    x = [p[0] for p in points]
                    colour, style, marker = styles[label]
                    ax.plot(x, [p[1] for p in points], color=colour, ls=style, marker=marker, ms=3.5, lw=1.1,
                            label=label)
                    if all(p[2] is not None for p in points):
                        ax.fill_between(x, [p[2] for p in points], [p[3] for p in points], color=colour,
                                        alpha=0.15, lw=0)
                if units.get(knob) == "x":
                    ax.axvline(1.0, color="0.4", ls=":", lw=1, label="1 x: the scenario's plant")
                if c == 0:  # (a row of panels shares its family: labelled once, on the left)
                    ax.set_ylabel(METRIC_LABELS.get(family) or axis_label(family, METRIC_UNITS.get(family, "")),
                                  fontsize=8)
                ax.grid(alpha=0.3)
                ax.tick_params(labelsize=7)
        # one legend for the figure, outside every panel (the lines are the same in each)
        handles = {}
        for ax in fig.axes:
            for handle, label in zip(*ax.get_legend_handles_labels()):
                handles.setdefault(label, handle)
        if handles:
            fig.legend(list(handles.values()), list(handles), loc="outside right upper", fontsize=6)
        bottom_labels(fig, lambda column: _knob_label(knobs[column % len(knobs)], units))
        fig.suptitle(f"{scenario} [{plant}]: median over the runs, order-statistic interval (its level in "
                     "report.md)", fontsize=10)
        out[scenario, plant] = fig
    return out


def _plots(summary: list[dict], out: Path) -> list[Path]:
    """One PNG per system (:func:`figures`), the same bytes for the same table."""
    from mjfault.plotting import save_figure

    return [save_figure(fig, out / f"{scenario}.{plant}.png", dpi=100, metadata={"Software": None})
            for (scenario, plant), fig in figures(summary).items()]


def roc_figures(scores: list[dict]) -> dict:
    """(scenario, plant kind) -> the delay-aware ROC: per residual, P(detected within D) against
    the healthy twins' measured false-alarm rate at each calibrated level, one line per D (of the
    group that sets nothing, else of the table's first group)."""
    from matplotlib.ticker import NullFormatter

    from mjfault.plotting import plt
    from mjfault.style import observer_colour

    out = {}
    by_system: dict[tuple, list[dict]] = {}
    for m in scores:
        by_system.setdefault((m["scenario"], m["plant"]), []).append(m)
    for (scenario, plant), entries in by_system.items():
        # one group's curves: the one that sets nothing (a sampled sweep's), else the first
        plain = [m for m in entries if all(v is None for v in m["set"].values())]
        entries = plain or [m for m in entries if m["set"] == entries[0]["set"]]
        names = list(dict.fromkeys(m["name"] for m in entries))
        observers = list(dict.fromkeys(n.split("/", 1)[0] for n in names))
        fig, axes = plt.subplots(1, len(names), figsize=(max(8.0, 3.6 * len(names)), 3.6), squeeze=False,
                                 layout="constrained")
        for ax, name in zip(axes[0], names):
            mine = sorted((m for m in entries if m["name"] == name and m["twin_far"] is not None),
                          key=lambda m: m["twin_far"])
            colour = tuple(c / 255 for c in observer_colour(observers, name.split("/", 1)[0]))
            delays = list(mine[0]["within"]) if mine else []
            for i, d in enumerate(delays):
                ax.plot([m["twin_far"] for m in mine], [m["within"][d] for m in mine], marker="o", ms=3,
                        color=colour, alpha=0.35 + 0.65 * (i + 1) / len(delays), label=f"within {d} s")
            # symlog: a level whose twins never alarmed (rate 0) stays on the axis; decade ticks
            # only (the log scale's minor labels ran into each other over less than a decade)
            ax.set_xscale("symlog", linthresh=1e-4)
            ax.set_xlim(0.0, 1.0)
            ax.set_xticks([0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0], ["0", "1e-4", "1e-3", "0.01", "0.1", "1"])
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel("healthy twins' false-alarm rate (fraction of samples)", fontsize=8)
            ax.set_ylabel("P(detected within D)", fontsize=8)
            ax.set_ylim(-0.02, 1.02)
            ax.set_title(name, fontsize=9)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
        if delays:
            fig.legend(*axes[0][0].get_legend_handles_labels(), loc="outside right upper", fontsize=7)
        fig.suptitle(f"{scenario} [{plant}]: delay-aware ROC at the calibrated thresholds", fontsize=10)
        out[scenario, plant] = fig
    return out


def _roc_plots(scores: list[dict], out: Path) -> list[Path]:
    from mjfault.plotting import save_figure

    return [save_figure(fig, out / f"{scenario}.{plant}.roc.png", dpi=100, metadata={"Software": None})
            for (scenario, plant), fig in roc_figures(scores).items()]


def _atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_report(table: str | os.PathLike, out_dir: str | os.PathLike) -> list[Path]:
    """report.md, report.json and one PNG per system into ``out_dir``; the paths written."""
    from mjfault.sweep import read_table

    path = Path(table)
    if not path.exists():
        raise ConfigError(f"report: no such table: {path} (a sweep's results.parquet or its folder)")
    try:
        rows = read_table(path).to_pylist()
    except (OSError, ValueError) as exc:
        raise ConfigError(f"report: {path} is not a sweep table ({type(exc).__name__}: {exc})") from None
    missing = [c for c in ("scenario", "plant") if rows and c not in rows[0]]
    if missing:
        raise ConfigError(f"report: {path} has no column {missing[0]!r}: not a sweep table")
    summary = summarise(rows, str(path))
    scores, pairs = matched(rows, str(path)), compare(rows, str(path))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _atomic(out / "report.md", _markdown(summary, scores, pairs))
    _atomic(out / "report.json", json.dumps({"headline": summary, "matched": scores, "paired": pairs},
                                            indent=1, allow_nan=False))
    return [out / "report.md", out / "report.json", *_plots(summary, out), *_roc_plots(scores, out)]
