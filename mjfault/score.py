"""``mjfault score``: a researcher's observer through a system's benchmark, beside the papers'.

A system's benchmark is a sweep file and its calibration beside it
(``benchmarks/robustness/<system>.toml`` and ``<system>.calibrate.toml`` in a checkout, or any
pair of such files). :func:`score` adds the observer (a table, as a scenario's ``[[observers]]``
entry, of a kind a plugin registered) and its detection residuals to both, then:

1. calibrates every residual, the shipped observers' and the new one's, on the calibration's
   healthy runs (``<out>/thresholds.json``; the same rule and runs as ``make robustness``);
2. runs the sweep at those thresholds, every cell with its healthy twin (``<out>/sweep``);
3. writes the report (``<out>/sweep/report.md``, figures) and the scorecard
   (``<out>/scorecard.md``): the new residuals' matched-false-alarm scores next to the shipped
   residuals of the same fault, and every paired comparison that involves them.

The shipped observers are recalibrated with the new one rather than read from
``mjfault/thresholds``: one file holds every residual a run scores, and the runs are the same.
``draws`` and ``cases`` shorten the benchmark (fewer sampled draws per level, the first cases)
for a quick look; the scorecard says what was run.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import mjfault
from mjfault.errors import ConfigError

__all__ = ["score", "benchmark_file"]


def benchmark_file(system: str | os.PathLike) -> Path:
    """A sweep file by path, or a shipped benchmark's name (``hydraulic-slider``, ...) in this
    checkout's ``benchmarks/robustness``."""
    path = Path(system)
    if path.suffix == ".toml":
        if not path.is_file():
            raise ConfigError(f"score: {system}: no such sweep file")
        return path
    folder = Path(mjfault.__file__).resolve().parents[1] / "benchmarks" / "robustness"
    candidate = folder / f"{system}.toml"
    if not candidate.is_file():
        known = sorted(p.stem for p in folder.glob("*.toml") if not p.stem.endswith(".calibrate")) if folder.is_dir() else []
        raise ConfigError(f"score: system {str(system)!r}; allowed: a sweep file (.toml)"
                          + (f" or one of {', '.join(known)}" if known else " (no benchmarks/ in this installation)"))
    return candidate


def _inline(value) -> str:
    """A TOML inline value of a plain table (strings, numbers, booleans, lists of them)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"score: observer value {value!r}; allowed: finite numbers")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_inline(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_inline(v)}" for k, v in value.items()) + "}"
    raise ConfigError(f"score: observer value {value!r}; allowed: strings, numbers, booleans, lists, tables")


def _with_observer(sweep, observer: Mapping, detect: Sequence[tuple[str, str]]):
    """``sweep`` with the observer appended to its scenario's observers and each (residual,
    fault) to its detection table, after what its own ``set`` adds."""
    from mjfault.config import load_scenario

    scenario = load_scenario(sweep.scenario, list(sweep.set))
    names = {o.get("name") for o in scenario["observers"]}
    if observer.get("name") in names:
        raise ConfigError(f"score: observer name {observer.get('name')!r} is taken by the benchmark's "
                          f"({', '.join(sorted(map(str, names)))})")
    faults = {f.get("name") for f in scenario["faults"]}
    first = len(scenario["metrics"].get("detection", []))
    extra = [f"observers.{len(scenario['observers'])}={_inline(dict(observer))}"]
    for i, (residual, fault) in enumerate(detect):
        if fault not in faults:
            raise ConfigError(f"score: --detect {residual}={fault}: no fault {fault!r} in {scenario['name']} "
                              f"({', '.join(sorted(map(str, faults)))})")
        key = json.dumps(f"{observer['name']}/{residual}")
        extra.append(f"metrics.detection.{first + i}={{residual = {key}, fault = {json.dumps(fault)}, threshold = 1.0}}")
    return dataclasses.replace(sweep, set=(*sweep.set, *extra))


def score(system: str | os.PathLike, observer: Mapping, detect: Sequence[tuple[str, str]],
          out: str | os.PathLike, *, draws: int | None = None, cases: int | None = None,
          executor: str = "process", workers: int | None = None, progress: bool | None = None) -> Path:
    """Run the benchmark of ``system`` with ``observer`` added (module docstring); the path of
    the scorecard. ``detect``: (the observer's residual, the fault it detects) pairs."""
    from mjfault.calibration import calibrate
    from mjfault.report import write_report
    from mjfault.sweep import load_sweep, read_table, run_sweep

    if not isinstance(observer, Mapping) or not isinstance(observer.get("name"), str) or "kind" not in observer:
        raise ConfigError(f"score: observer {observer!r}; allowed: a table with name and kind (and its kind's keys)")
    if not detect:
        raise ConfigError("score: no --detect RESIDUAL=FAULT; allowed: at least one of the observer's residuals")
    for value, what in ((draws, "draws"), (cases, "cases")):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise ConfigError(f"score: {what} = {value!r}; allowed: an integer >= 1")
    sweep_path = benchmark_file(system)
    calibration_path = sweep_path.with_name(f"{sweep_path.stem}.calibrate.toml")
    if not calibration_path.is_file():
        raise ConfigError(f"score: {sweep_path}: no calibration beside it ({calibration_path.name})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    thresholds = (out / "thresholds.json").resolve()
    calibration = _with_observer(load_sweep(calibration_path), observer, detect)
    calibrate(calibration, thresholds, executor=executor, workers=workers, work=out / "calibration",
              progress=progress)
    sweep = _with_observer(load_sweep(sweep_path), observer, detect)
    sets = tuple(s for s in sweep.set if not s.replace(" ", "").startswith("thresholds="))
    sweep = dataclasses.replace(sweep, name=f"{sweep.name}-{observer['name']}", set=(f"thresholds={json.dumps(str(thresholds))}", *sets))
    if draws is not None and sweep.sample is not None:
        sweep = dataclasses.replace(sweep, sample=dataclasses.replace(sweep.sample, n=min(draws, sweep.sample.n)))
    if cases is not None:
        sweep = dataclasses.replace(sweep, cases=sweep.cases[:cases])
    table = run_sweep(sweep, out / "sweep", executor=executor, workers=workers, progress=progress)
    write_report(table, out / "sweep")
    from mjfault.plugins import loaded

    command = " ".join(["mjfault score", str(system), *(f"--plugin {p}" for p in _relative(loaded())),
                        f"--observer '{_inline(dict(observer))}'", *(f"--detect {r}={f}" for r, f in detect),
                        *([f"--draws {draws}"] if draws else []), *([f"--cases {cases}"] if cases else []),
                        f"--out {out}"])
    return _scorecard(read_table(table).to_pylist(), observer["name"], command, sweep_path, out)


def _relative(paths) -> list[str]:
    """Plugin files as the working directory names them (a module name as it is)."""
    out = []
    for p in paths:
        try:
            out.append(str(Path(p).relative_to(Path.cwd())) if os.path.isabs(p) else p)
        except ValueError:
            out.append(p)
    return out


def _scorecard(rows: list[dict], name: str, command: str, sweep_path: Path, out: Path) -> Path:
    """The new residuals' scores beside the shipped residuals of the same fault, and every
    paired comparison with them, in the report's own tables."""
    from mjfault.report import _groups, _matched_markdown, _pairs_markdown, compare, matched

    fault_of = {c[len("detection."):-len(".fault")]: v for c, v in rows[0].items()
                if c.startswith("detection.") and c.endswith(".fault")}
    faults = {fault_of.get(n) for n in fault_of if n.startswith(f"{name}/")}
    scores = [s for s in matched(rows) if fault_of.get(s["name"]) in faults]
    pairs = [c for c in compare(rows) if f"{name}/" in (c["a"][:len(name) + 1], c["b"][:len(name) + 1])]
    mine = [s for s in scores if s["name"].startswith(f"{name}/")]
    groups = _groups(rows)[1]
    lines = [f"# Scorecard: observer `{name}` on the `{sweep_path.stem}` benchmark\n",
             f"```\n{command}\n```\n",
             f"`mjfault score` (`mjfault/score.py`): {len(rows)} cells in {len(groups)} groups "
             f"({mine[0]['sampled'] if mine else '-'}), each with its healthy twin; thresholds calibrated "
             "for every residual, the shipped observers' and this one's, on the benchmark's healthy runs "
             "(`thresholds.json`). The residuals of the same fault"
             f" ({', '.join(sorted(map(str, faults)))}) side by side; the whole report is `sweep/report.md`.\n"]
    lines += _matched_markdown(scores) + _pairs_markdown(pairs)
    path = out / "scorecard.md"
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text("\n".join(lines) + "\n")
    os.replace(tmp, path)
    return path
