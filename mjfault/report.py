"""``mjfault report TABLE``: a sweep's table summarised over seeds, as markdown, JSON and PNGs.

Rows of a sweep (:mod:`mjfault.sweep`) that differ only by seed form one group: per
scenario, plant kind and the values the cell set. For each group and each headline metric --
fault NRMSE, false-alarm rate, detection delay, the detection AUC, and the tracking eta -- the
report gives the median over seeds and a 95 % percentile-bootstrap interval of that median
(``scipy.stats.bootstrap``, 2000 resamples, a generator seeded per group and metric so the
report is the same bytes on every run). One PNG per scenario and plant kind draws each metric
against each swept value, one line per estimate or residual (and per combination of the other
swept values), the interval as a band, in the style of the run figures: units on the axes,
each observer in its own colour.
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

__all__ = ["HEADLINE", "METRIC_UNITS", "bootstrap_median", "figures", "summarise", "write_report"]

# metric family -> the table columns it gathers (estimate or residual name in the group)
HEADLINE = {
    "nrmse": re.compile(r"^faults\.(?P<name>.+)\.nrmse$"),
    "false_alarm_rate": re.compile(r"^detection\.(?P<name>.+)\.false_alarm_rate$"),
    "detection_delay_s": re.compile(r"^detection\.(?P<name>.+)\.detection_delay_s$"),
    "auc": re.compile(r"^detection\.(?P<name>.+)\.auc$"),
    "eta_percent": re.compile(r"^tracking\.eta_percent\.(?P<name>.+)$"),
}
RESAMPLES = 2000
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


def bootstrap_median(values, seed: int = 0) -> tuple[float | None, float | None, float | None]:
    """(median, low, high) of the finite ``values``; the interval is None with fewer than 2."""
    from scipy.stats import bootstrap

    x = np.asarray([float(v) for v in values if _finite(v)], dtype=float)
    if x.size == 0:
        return None, None, None
    median = float(np.median(x))
    if x.size < 2 or np.ptp(x) == 0.0:
        return median, (median if x.size >= 2 else None), (median if x.size >= 2 else None)
    res = bootstrap((x,), np.median, n_resamples=RESAMPLES, confidence_level=LEVEL, method="percentile",
                    rng=np.random.default_rng(seed))
    return median, float(res.confidence_interval.low), float(res.confidence_interval.high)


def _seed(*parts) -> int:
    from mjfault.synthesis.common import fingerprint

    return int(fingerprint(*parts)[:15], 16)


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


def summarise(rows: list[dict], where: str = "table") -> list[dict]:
    """One entry per group (scenario, plant, set values) and headline column. Only the group's
    runs that finished (status ``ok``) are scored: a run that lost control, diverged or stopped
    is counted apart (``runs``, ``lost_control``, ``diverged``, ``stopped``), never averaged in."""
    if not rows:
        raise ConfigError("report: the table has no rows")
    _check_rows(rows, where)
    sets = [c for c in rows[0] if c.startswith("set.")]
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        key = (row["scenario"], row["plant"], tuple(json.dumps(_shown(row.get(c)), sort_keys=True) for c in sets))
        groups.setdefault(key, []).append(row)
    columns = [(c, family, m.group("name")) for family, rx in HEADLINE.items() for c in rows[0]
               if (m := rx.match(c))]
    out = []
    for (scenario, plant, values), members in groups.items():
        finished = [r for r in members if r.get("status", "ok") == "ok"]
        outcomes = {status: sum(1 for r in members if r.get("status", "ok") == status)
                    for status in ("lost_control", "diverged", "stopped")}
        for column, family, name in columns:
            data = [r.get(column) for r in finished]
            median, low, high = bootstrap_median(data, _seed(scenario, plant, values, column))
            out.append({"scenario": scenario, "plant": plant,
                        "set": {c[4:]: json.loads(v) for c, v in zip(sets, values)},
                        "metric": family, "name": name, "column": column,
                        "runs": len(members), **outcomes,
                        "seeds": sum(1 for v in data if _finite(v)),
                        "median": median, "low": low, "high": high})
    return out


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def _markdown(summary: list[dict]) -> str:
    lines = [f"# Sweep report\n\nMedian over seeds [{LEVEL:.0%} bootstrap interval of the median], over the runs "
             "that finished: a run that lost control (left its operating envelope) or diverged is counted in "
             "its own column, never in a median (`seeds`: the runs scored).\n"]
    by_system: dict[tuple, list[dict]] = {}
    for s in summary:
        by_system.setdefault((s["scenario"], s["plant"]), []).append(s)
    for (scenario, plant), entries in by_system.items():
        lines.append(f"## {scenario} [{plant}]\n")
        columns = list(dict.fromkeys((e["metric"], e["name"]) for e in entries))
        set_keys = list(entries[0]["set"])
        header = [*set_keys, "runs", "lost control", "diverged", "seeds", *(f"{m} {n}" for m, n in columns)]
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
                       str(first["seeds"])])
            for col in columns:
                e = cells.get(col)
                text.append("-" if e is None or e["median"] is None else
                            f"{_fmt(e['median'])} [{_fmt(e['low'])}, {_fmt(e['high'])}]")
            lines.append("| " + " | ".join(text) + " |")
        lines.append("")
    return "\n".join(lines)


def _numeric(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


# the unit of each headline metric (mjfault.metrics): NRMSE is the RMSE over the range of the
# true fault, the false-alarm rate a fraction of the fault-free samples
METRIC_UNITS = {"nrmse": "1", "false_alarm_rate": "1", "detection_delay_s": "s", "auc": "1",
                "eta_percent": "%"}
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
    from mjfault.record import observer_colour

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


def _line_label(e: dict, knob: str, set_keys: list[str]) -> str:
    others = ", ".join(f"{k}={e['set'][k]}" for k in set_keys if k != knob and e["set"][k] is not None)
    return e["name"] + (f" ({others})" if others else "")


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
                ax.set_ylabel(axis_label(family, METRIC_UNITS.get(family, "")), fontsize=8)
                ax.grid(alpha=0.3)
                ax.tick_params(labelsize=7)
                if c == 0 and lines:
                    ax.legend(fontsize=6, loc="best")
        bottom_labels(fig, lambda column: axis_label(knobs[column % len(knobs)],
                                                     units.get(knobs[column % len(knobs)], "")))
        fig.suptitle(f"{scenario} [{plant}]: median over seeds, {LEVEL:.0%} bootstrap interval", fontsize=10)
        out[scenario, plant] = fig
    return out


def _plots(summary: list[dict], out: Path) -> list[Path]:
    """One PNG per system (:func:`figures`), the same bytes for the same table."""
    from mjfault.plotting import save_figure

    return [save_figure(fig, out / f"{scenario}.{plant}.png", dpi=100, metadata={"Software": None})
            for (scenario, plant), fig in figures(summary).items()]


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
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _atomic(out / "report.md", _markdown(summary))
    _atomic(out / "report.json", json.dumps(summary, indent=1, allow_nan=False))
    return [out / "report.md", out / "report.json", *_plots(summary, out)]
