"""``mjfault list | run | inspect | view | design | plot | bench | sweep | calibrate | report | score``.

Exit status (README, "Exit status"): 0 ok; 1 a run diverged (its partial result was
written); 4 a run lost control (it left its operating envelope; written too); 2 bad input (one
line on stderr naming the file, key or value); 3 an internal error (one line on stderr saying
where the traceback was written). No traceback ever reaches stderr.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys
import tempfile
import threading
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

from mjfault.errors import MjfaultError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        self.exit(2, f"{self.prog}: error: {message}\n")


def _fmt(value, spec=".4g") -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return format(value, spec)
    return str(value)


def metrics_table(doc: dict) -> str:
    """Human-readable headline metrics of one run."""
    status = doc["status"].replace("_", " ")
    if doc.get("stop"):
        status += f" at t = {doc['stop']['time_s']:.6g} s ({doc['stop']['channel'] or 'no channel'})"
    wall = doc.get("wall_time_s")
    took = f" in {wall:.3g} s" if isinstance(wall, (int, float)) and math.isfinite(wall) else ""
    lines = [f"{doc['scenario']} [{doc['plant']}] seed {doc['seed']}: {status}, "
             f"{doc['sim_time_s']:.3g} s simulated{took}"]
    if doc.get("faults"):
        lines.append(f"  {'estimate':<16}{'rmse':>10}{'nrmse':>10}{'peak':>10}{'conv [s]':>10}")
        for key, m in doc["faults"].items():
            lines.append(f"  {key:<16}{_fmt(m['rmse']):>10}{_fmt(m['nrmse']):>10}"
                         f"{_fmt(m['peak_abs_error']):>10}{_fmt(m['convergence_time_s']):>10}")
    if doc.get("detection"):
        lines.append(f"  {'residual':<16}{'thresh':>10}{'delay [s]':>10}{'FAR':>10}{'missed':>10}")
        for key, m in doc["detection"].items():
            missed = f"{m['missed_episodes']}/{m['episodes']}"
            lines.append(f"  {key:<16}{_fmt(m['threshold']):>10}{_fmt(m['detection_delay_s']):>10}"
                         f"{_fmt(m['false_alarm_rate']):>10}{missed:>10}")
    return "\n".join(lines)


class _ProgressBar:
    """A tqdm bar on stderr per run (and per tracking rerun) where stderr is a terminal and the
    run takes more than a second; elsewhere (a log, a pipe) one line per 10 % or per 10 s once
    the run has taken 2 s, so a long run in a log says how far it is and a short one stays quiet."""

    def __init__(self, stream=None):
        self.bar, self.label, self.started = None, None, 0.0
        self.stream = stream if stream is not None else sys.stderr
        self.lines = not (hasattr(self.stream, "isatty") and self.stream.isatty())
        self._next_decile, self._next_time = 1, 0.0

    def update(self, label: str, k: int, n: int) -> None:
        if label != self.label:
            self.close()
            self.label, self.started = label, time.monotonic()
            self._next_decile, self._next_time = 1, self.started + 10.0
        if self.lines:  # (silent for a run shorter than 2 s, as the bar for one under 1 s)
            now, fraction = time.monotonic(), k / n if n else 1.0
            if 0.0 < fraction < 1.0 and now - self.started >= 2.0 and (
                    fraction * 10 >= self._next_decile - 1e-9 or now >= self._next_time):
                print(f"mjfault: {label}: {fraction:.0%} ({k} of {n} control steps, {now - self.started:.1f} s)",
                      file=self.stream, flush=True)
                self._next_decile = math.floor(fraction * 10 + 1e-9) + 1
                self._next_time = now + 10.0
            return
        if self.bar is None and time.monotonic() - self.started > 1.0 and k < n:
            from tqdm import tqdm

            self.bar = tqdm(total=n, desc=label, unit="step", disable=None, leave=False)
        if self.bar is not None:
            self.bar.update(k - self.bar.n)

    def say(self, text: str) -> None:
        self.close()
        print(text, file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.bar, self.label = None, None


def _out_dir(text: str) -> Path:
    """``--out``: a folder that exists or can be made, checked before anything runs (a bad
    one would otherwise cost a finished run). Nothing is created here."""
    if not text:
        raise MjfaultError("--out = '': allowed: a folder (made if missing)")
    path = Path(text)
    probe = path
    while not probe.exists() and probe.parent != probe:  # the nearest existing ancestor
        probe = probe.parent
    if not probe.is_dir():
        raise MjfaultError(f"--out = {text!r}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise MjfaultError(f"--out = {text!r}: {probe} is not writable")
    return path


def _cmd_list(args) -> int:
    import tomllib

    from mjfault.config import scenario_names, scenario_path

    # each file's own description: listing builds no plant and imports neither MuJoCo nor numba
    # (a shipped file's validation is the tests' and every run's; `mjfault design NAME` checks one)
    for name in scenario_names():
        path = scenario_path(name)
        try:
            with open(path, "rb") as f:
                description = tomllib.load(f).get("description", "")
        except tomllib.TOMLDecodeError as exc:
            raise MjfaultError(f"{path}: not TOML ({exc})") from None
        print(f"{name}  {description}")
    return 0


def _prefetch(module: str) -> threading.Thread:
    """Import ``module`` on a thread of its own while the command goes on. The recording's
    rerun import (~0.8 s) then overlaps building and running the simulation, which spends most
    of its time in MuJoCo, numba's kernels and LLVM, all without the GIL; the command's own
    import of the module waits for this one (Python's import locks)."""
    def load():
        try:
            importlib.import_module(module)
        except Exception:  # noqa: BLE001 - the command's own import of it reports the error
            pass

    thread = threading.Thread(target=load, name=f"import {module}")
    thread.start()
    return thread


def _cmd_run(args) -> int:
    _prefetch("mjfault.record")
    from mjfault.config import load_scenario
    from mjfault.pipeline import check_every_plant_kind, run_and_write

    out = _out_dir(args.out)
    scenario = load_scenario(args.name, args.set or [])
    for line in scenario.get("_clipped", ()):
        print(f"mjfault: duration = {scenario['duration']:g} s: {line}", file=sys.stderr)
    kinds = ("mujoco", "nominal") if args.plant == "both" else (args.plant,)
    check_every_plant_kind(scenario, args.seed, kinds)
    statuses = []
    bar = _ProgressBar()
    for kind in kinds:
        try:
            _, doc, paths, error = run_and_write(scenario, kind, out, args.seed, progress=bar.update,
                                                 say=bar.say, twin=args.twin)
        finally:
            bar.close()
        print(metrics_table(doc))
        for path in paths.values():
            print(f"  wrote {path}")
        if error is not None:
            print(f"mjfault: {error}", file=sys.stderr)
        for name, check in doc.get("injection", {}).items():
            if check["active_instants"] and not check["acted"]:
                print(f"mjfault: {kind}: fault {name!r} ({check['port']} {check['kind']}) was active for "
                      f"{check['active_instants']} instants and never changed its port", file=sys.stderr)
        for name, firings in doc.get("triggers", {}).items():  # an accepted trigger that did nothing
            if not firings:
                print(f"mjfault: {kind}: fault {name!r}: its trigger never fired, so the fault never acted",
                      file=sys.stderr)
        statuses.append(doc["status"])
    return exit_for(statuses)


def _entity_units(result) -> dict[str, str]:
    """entity path -> unit of a recording's scalar entities (its meta's units)."""
    out = {}
    for prefix, group, names in (("/plant/state/", "state", result.state_names),
                                 ("/sensors/clean/", "output", result.output_names),
                                 ("/sensors/measured/", "output", result.output_names),
                                 ("/control/commanded/", "input", result.input_names),
                                 ("/control/applied/", "input", result.input_names)):
        out.update({prefix + n: result.unit(group, n) for n in names})
    out.update({"/faults/true/" + n: result.unit("fault", n) for n in result.faults_true})
    out.update({"/disturbances/true/" + n: result.unit("disturbance", n) for n in result.disturbances_true})
    for prefix, keys in (("/faults/estimated/", result.faults_est), ("/disturbances/estimated/", result.disturbances_est),
                         ("/residuals/", result.residuals), ("/thresholds/", result.residuals)):
        out.update({prefix + k: result.unit("estimate", k) for k in keys})
    return out


def _cmd_inspect(args) -> int:
    from mjfault.record import read_rrd, recover_for

    path = Path(args.file)
    recover_for(path)
    if not path.is_file():
        raise MjfaultError(f"no such recording: {path}")
    run = read_rrd(path)
    metrics = run.metrics()
    sim_time = run.time_range.get("sim_time")
    report = {
        "file": str(path),
        "meta": {k: v for k, v in run.meta.items() if k != "metrics_config"},
        "time_range_s": [float(sim_time[0]), float(sim_time[1])] if sim_time else None,
        "entities": run.sample_counts,
        **metrics,
    }
    if args.roc:
        from mjfault.metrics import roc_for

        report["roc"] = roc_for(run.result, run.meta["metrics_config"])
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
        return 0
    print(f"{path}: {run.meta['scenario']} [{run.meta['plant']}], seed {run.meta['seed']}, "
          f"t = {report['time_range_s']}")
    unit_of = _entity_units(run.result)
    for entity, count in run.sample_counts.items():
        unit = unit_of.get(entity, "")
        print(f"  {entity:<48} {count} samples" + (f"  [{unit}]" if unit else ""))
    doc = {"scenario": run.meta["scenario"], "plant": run.meta["plant"], "seed": run.meta["seed"],
           "status": run.meta["status"], "sim_time_s": report["time_range_s"][1] if report["time_range_s"] else 0.0,
           **metrics}  # (a recording keeps no wall time: none is printed)
    print(metrics_table(doc))
    for key, curve in report.get("roc", {}).items():
        print(f"  ROC of {key} (fault {curve['fault']}): AUC {_fmt(curve['auc'])}")
        within = list(curve["points"][0]["detected_within"]) if curve["points"] else []
        print(f"    {'FAR target':>10}{'threshold':>12}{'FAR':>10}{'P_d':>10}{'detected':>10}{'delay [s]':>10}"
              + "".join(f"{'<= ' + d + ' s':>10}" for d in within))
        for p in curve["points"]:
            print(f"    {p['far_target']:>10g}{_fmt(p['threshold']):>12}{_fmt(p['false_alarm_rate']):>10}"
                  f"{_fmt(p['detection_probability']):>10}{str(p['detected_episodes']) + '/' + str(p['episodes']):>10}"
                  f"{_fmt(p['detection_delay_s']):>10}"
                  + "".join(f"{_fmt(p['detected_within'][d], '.3g'):>10}" for d in within))
    return 0


def _cmd_view(args) -> int:
    from mjfault.record import view_recording

    paths = [Path(f) for f in args.files]
    for path in paths:
        if not path.is_file():
            raise MjfaultError(f"no such recording: {path}")
    import signal

    def stop(signum, frame):  # a terminate stops the viewer too (it runs in a session of its own)
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGHUP, stop)
    if args.screenshot:
        from mjfault.record import screenshot

        folder = Path(args.screenshot).resolve().parent
        if not folder.is_dir() or not os.access(folder, os.W_OK):
            raise MjfaultError(f"view --screenshot: {args.screenshot}: its folder {folder} does not exist or "
                               "is not writable")
        if screenshot.chromium() is None:
            raise MjfaultError("view --screenshot: no chromium here (Debian: apt-get install chromium; "
                               "`make chromium` does it where it can)")
    viewer = view_recording(paths if len(paths) > 1 else paths[0], web=True if args.web or args.screenshot else None,
                            tab=args.tab)
    try:
        if args.screenshot:
            try:
                png = screenshot.wait_for_render(viewer.url, args.screenshot, timeout=args.seconds or 300.0)
            except (RuntimeError, OSError) as exc:
                raise MjfaultError(f"view --screenshot: headless Chromium failed: {exc}") from None
            if not screenshot.rendered(png):
                raise MjfaultError(f"view --screenshot: the viewer still showed its loading screen after "
                                   f"{args.seconds or 300.0:g} s; {args.screenshot} holds that last frame")
            print(f"wrote {args.screenshot}")
            return 0
        if viewer.url is not None:
            print(f"rerun web viewer: {viewer.url}", flush=True)
            print("(bound to 127.0.0.1; Ctrl-C stops it)", flush=True)
        if args.seconds is not None:
            try:
                viewer.process.wait(args.seconds)
            except Exception:  # noqa: BLE001 - subprocess.TimeoutExpired: served long enough
                pass
        else:
            viewer.process.wait()
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    return 0


def _cmd_design(args) -> int:
    from mjfault.config import load_scenario
    from mjfault.observers.registry import design_summaries
    from mjfault.pipeline import check_every_plant_kind

    scenario = load_scenario(args.name, args.set or [])
    from mjfault.sim.runner import identifier

    check_every_plant_kind(scenario)
    summaries = design_summaries(scenario, args.plant, identifier(scenario, args.plant))
    if args.json:
        print(json.dumps(summaries, indent=2, allow_nan=False))
    else:
        print(design_table(scenario["name"], args.plant, summaries))
    return 0


def design_table(name: str, plant: str, summaries: dict) -> str:
    """``mjfault design`` as a reader wants it: per observer its solves, every recheck with the
    value it met and what was required, and the gains' shapes (``--json`` prints everything)."""
    lines = [f"{name} [{plant}]: {len(summaries)} observer design(s)"]
    for observer, d in summaries.items():
        if not isinstance(d, dict):
            lines.append(f"{observer}: {d}")
            continue
        head = f"{observer} ({d.get('kind', '?')}" + (f", design {d['design']}" if d.get("design") else "") + ")"
        lines.append(f"{head}: {d.get('solver_status', 'no solve')}, margin {_fmt(d.get('margin'))}"
                     + (f", fallback {d['fallback']}" if d.get("fallback") else ""))
        for solve in d.get("solves") or ():
            lines.append(f"  solve {solve.get('stage', '')}: {solve.get('solver')} {solve.get('status')}, "
                         f"{solve.get('iterations')} iterations" + (" (cached)" if solve.get("cached") else ""))
        checks = d.get("checks") or {}
        if checks:
            width = max(len(k) for k in checks) + 2
            lines.append(f"  {'check':<{width}}{'value':>12}{'required':>12}  met")
            for key, c in checks.items():
                value, required = c.get("value"), c.get("required")
                met = "yes" if isinstance(value, (int, float)) and isinstance(required, (int, float)) \
                    and value >= required else "NO"
                lines.append(f"  {key:<{width}}{_fmt(value):>12}{_fmt(required):>12}  {met}")
        gains = d.get("gains") or {}
        if gains:
            lines.append("  gains: " + ", ".join(f"{k} {_shape(v)}" for k, v in gains.items()))
    return "\n".join(lines)


def _shape(value) -> str:
    shape = np.shape(value)
    return "x".join(str(n) for n in shape) if shape else "scalar"


def _cmd_plot(args) -> int:
    from mjfault.plotting import plot_runs
    from mjfault.record import recover_for

    out = _out_dir(args.out)
    for f in args.files:
        recover_for(f)
    for path in plot_runs([Path(f) for f in args.files], out):
        print(f"wrote {path}")
    return 0


def _cmd_bench(args) -> int:
    from mjfault.bench import run_benchmark

    doc, path = run_benchmark(args.name, _out_dir(args.out), duration=args.duration)
    print(f"{doc['scenario']}: {doc['duration']:g} s simulated, {doc['repeats']} interleaved rounds, medians")
    for key, m in doc["measurements"].items():
        rate = m.get("steps_per_s", {}).get("median") if isinstance(m, dict) else None
        if rate is not None:
            print(f"  {key:<20} {rate:>12.4g} physics steps/s")
    for key, ratio in doc["ratios"].items():
        target = doc["targets"].get(key)
        verdict = "" if target is None else f"  (target >= {target:g}: {'met' if doc['pass'][key] else 'NOT met'})"
        print(f"  {key:<20} {ratio:>12.3f}{verdict}")
    print(f"wrote {path}")
    return 0


def _cmd_sweep(args) -> int:
    from mjfault.sweep import read_table, run_sweep

    out = _out_dir(args.out)
    path = run_sweep(args.file, out, executor=args.executor, workers=args.workers, address=args.address,
                     batch=args.batch)
    table = read_table(path)
    statuses = table.column("status").to_pylist()
    counts = {s: statuses.count(s) for s in sorted(set(statuses)) if s != "ok"}
    said = ", ".join(f"{n} {s.replace('_', ' ')}" for s, n in counts.items()) or "all ok"
    print(f"{table.num_rows} cells ({said}) in {path} and {path.with_suffix('.csv')}")
    return exit_for(statuses)


def _rates(text: str, flag: str) -> tuple[float, ...]:
    out = []
    for part in (p.strip() for p in text.split(",") if p.strip()):
        try:
            value = float(part)
        except ValueError:
            raise MjfaultError(f"{flag} = {text!r}: {part!r} is not a number; allowed: rates 0 < r < 1, "
                               "comma-separated") from None
        if not 0.0 < value < 1.0:
            raise MjfaultError(f"{flag} = {text!r}: {part}; allowed: rates 0 < r < 1")
        out.append(value)
    return tuple(out)


def _cmd_calibrate(args) -> int:
    from mjfault.calibration import calibrate

    seeds = None
    if args.seeds is not None:
        a, sep, b = args.seeds.partition(":")
        if not sep or not a.strip().isdigit() or not b.strip().isdigit() or int(a) >= int(b):
            raise MjfaultError(f"--seeds = {args.seeds!r}; allowed: A:B with integers 0 <= A < B")
        seeds = range(int(a), int(b))
    levels = {"sample": _rates(args.sample, "--sample"), "run": _rates(args.run, "--run")}
    levels = {rule: rates for rule, rates in levels.items() if rates}
    if not levels:
        raise MjfaultError("--sample and --run are both empty; allowed: some false-alarm rates")
    plants = ("mujoco", "nominal") if args.plant == "both" else (args.plant,)
    path = calibrate(args.target, args.out, plants=plants, seeds=seeds, levels=levels, beta=args.beta,
                     delta=args.delta, executor=args.executor, workers=args.workers, work=args.work)
    doc = json.loads(path.read_text())
    for kind, rules in doc["kinds"].items():
        for rule, lv in rules.items():
            for level, residuals in lv.items():
                for key, e in residuals.items():
                    print(f"{kind:8s} {rule:6s} {level:>6s} {key:<16s} {e['threshold']:>12.6g}  K = {e['K']}, "
                          f"k = {e['k']}: {e['guarantee']}")
    print(f"wrote {path}")
    return EXIT_OK


def _cmd_score(args) -> int:
    import tomllib

    from mjfault.score import score

    try:
        observer = tomllib.loads(f"observer = {args.observer}")["observer"]
    except tomllib.TOMLDecodeError as exc:
        raise MjfaultError(f"--observer = {args.observer!r}: not a TOML inline table ({exc}); allowed: "
                           "'{name = \"mine\", kind = \"...\", ...}'") from None
    detect = []
    for item in args.detect:
        residual, sep, fault = item.partition("=")
        if not sep or not residual.strip() or not fault.strip():
            raise MjfaultError(f"--detect = {item!r}; allowed: RESIDUAL=FAULT (the observer's residual, a fault)")
        detect.append((residual.strip(), fault.strip()))
    path = score(args.system, observer, detect, _out_dir(args.out), draws=args.draws, cases=args.cases,
                 executor=args.executor, workers=args.workers)
    print(f"wrote {path}")
    return EXIT_OK


def _cmd_report(args) -> int:
    from mjfault.report import write_report

    table = Path(args.table)
    out = args.out or str(table if table.is_dir() else table.parent)
    for path in write_report(table, _out_dir(out)):
        print(f"wrote {path}")
    if args.long:
        import pyarrow.parquet as pq

        from mjfault.sweep import read_table

        long = read_table(table, form="long")
        path = Path(out) / "results.long.parquet"
        pq.write_table(long, path)
        print(f"wrote {path} ({long.num_rows} rows: one per cell and result)")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    from mjfault.sweep import BATCH

    from mjfault import __version__

    parser = _Parser(prog="mjfault", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"mjfault {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("list", help="one scenario per line: name, description").set_defaults(func=_cmd_list)

    run = sub.add_parser("run", help="run a scenario, write DIR/NAME.<plant>.{rrd,npz,json}")
    run.add_argument("name", help="a shipped scenario (mjfault list) or a scenario TOML file")
    run.add_argument("--plant", choices=("mujoco", "nominal", "both"), default="mujoco",
                     help="the true plant (MuJoCo), the paper's own model as an ODE (nominal), or both")
    run.add_argument("--seed", type=int, default=None,
                     help="the run's random seed (noise, random faults; default: the scenario's seed)")
    run.add_argument("--out", default="runs", help="the folder the .rrd, .npz and .json go to (default: runs)")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override a scenario key (dotted TOML path); repeatable")
    run.add_argument("--twin", action="store_true",
                     help="also run the healthy twin (the faults disabled): the false alarms come from it")
    run.add_argument("--plugin", action="append", default=[], metavar="FILE_OR_MODULE",
                     help="a module of your own that registers observers, controllers, fault kinds or plants; repeatable")
    run.set_defaults(func=_cmd_run)

    inspect = sub.add_parser("inspect", help="summarise a recording and recompute its metrics")
    inspect.add_argument("file", help="a .rrd written by mjfault run")
    inspect.add_argument("--json", action="store_true", help="everything as JSON")
    inspect.add_argument("--roc", action="store_true",
                         help="each detection residual judged at every threshold (ROC, AUC)")
    inspect.set_defaults(func=_cmd_inspect)

    view = sub.add_parser("view", help="open recordings in rerun's viewer (web viewer on 127.0.0.1 without a display)")
    view.add_argument("files", nargs="+", metavar="file",
                      help="a .rrd written by mjfault run; several runs of one scenario (up to 4) are "
                           "overlaid, one shade per run")
    view.add_argument("--web", action="store_true", help="the web viewer even where there is a display")
    view.add_argument("--tab", default=None, help="the tab to open on (default: summary)")
    view.add_argument("--seconds", type=float, default=None,
                      help="stop after this long (default: at Ctrl-C); with --screenshot, how long to wait "
                           "for the page to render (default: 300)")
    view.add_argument("--screenshot", default=None, metavar="PNG",
                      help="screenshot the viewer in headless Chromium into PNG once it shows the recording, "
                           "then stop")
    view.set_defaults(func=_cmd_view)
    design = sub.add_parser("design", help="solve and print the observer designs of a scenario")
    design.add_argument("name", help="a shipped scenario (mjfault list) or a scenario TOML file")
    design.add_argument("--plant", choices=("mujoco", "nominal"), default="mujoco",
                        help="the plant kind whose observers are designed (default: mujoco)")
    design.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a scenario key (dotted TOML path); repeatable")
    design.add_argument("--json", action="store_true", help="every number of every design as JSON")
    design.add_argument("--plugin", action="append", default=[], metavar="FILE_OR_MODULE",
                     help="a module of your own that registers observers, controllers, fault kinds or plants; repeatable")
    design.set_defaults(func=_cmd_design)

    plot = sub.add_parser("plot", help="PNG figures of runs (.npz files)")
    plot.add_argument("files", nargs="+", help="the .npz files of runs")
    plot.add_argument("--out", default="runs/plots", help="the folder for the PNGs (default: runs/plots)")
    plot.set_defaults(func=_cmd_plot)

    bench = sub.add_parser("bench", help="speed benchmark, side by side in one run")
    bench.add_argument("name", nargs="?", default="flexible-link-paper",
                       help="the scenario to time (default: flexible-link-paper)")
    bench.add_argument("--out", default="runs/bench", help="the folder for the JSON of timings (default: runs/bench)")
    bench.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    bench.set_defaults(func=_cmd_bench)

    sweep = sub.add_parser("sweep", help="run a sweep file's cells into one table (resumable)")
    sweep.add_argument("file", help="a sweep TOML file")
    sweep.add_argument("--out", default="sweeps/out", help="the sweep's folder: table, cells, report (default: sweeps/out)")
    sweep.add_argument("--executor", choices=("serial", "process", "ray"), default="process",
                       help="where the cells run: this process, a process pool, or Ray (default: process)")
    sweep.add_argument("--workers", type=int, default=None, help="parallel runs (default: the CPUs)")
    sweep.add_argument("--address", default=None, help="with --executor ray: a running cluster's address")
    sweep.add_argument("--batch", type=int, default=BATCH,
                       help=f"MuJoCo cells run together by the batched engine (default {BATCH}; 1: one by one)")
    sweep.add_argument("--plugin", action="append", default=[], metavar="FILE_OR_MODULE",
                     help="a module of your own that registers observers, controllers, fault kinds or plants; repeatable")
    sweep.set_defaults(func=_cmd_sweep)

    calibrate = sub.add_parser("calibrate", help="thresholds for a target false-alarm rate from healthy runs, "
                               "with a distribution-free guarantee")
    calibrate.add_argument("target", help="a scenario (its design point) or a sweep file (its cells' healthy twins)")
    calibrate.add_argument("--out", required=True, help="the thresholds file to write (JSON)")
    calibrate.add_argument("--plant", choices=("mujoco", "nominal", "both"), default="mujoco",
                           help="the plant kind(s) of a scenario's calibration (default mujoco)")
    calibrate.add_argument("--seeds", default=None, metavar="A:B",
                           help="calibration seeds A..B-1 (default 1000:1040; disjoint from the evaluation's)")
    calibrate.add_argument("--sample", default="0.001,0.01,0.05", metavar="RATES",
                           help="sample-wise false-alarm rates (fraction of a healthy run's samples in alarm)")
    calibrate.add_argument("--run", default="0.05", metavar="RATES",
                           help="run-wise false-alarm rates (probability a healthy run alarms at all); '' for none")
    calibrate.add_argument("--beta", type=float, default=0.05,
                           help="sample-wise: the allowed probability that a new healthy run exceeds the rate")
    calibrate.add_argument("--delta", type=float, default=None,
                           help="state each guarantee with confidence 1 - delta over the calibration runs")
    calibrate.add_argument("--executor", choices=("serial", "process", "ray"), default="process",
                           help="where the healthy runs run (default: a process pool)")
    calibrate.add_argument("--workers", type=int, default=None, help="parallel runs (default: the CPUs)")
    calibrate.add_argument("--work", default=None,
                           help="the healthy runs' sweep folder (default OUT.runs; resumable)")
    calibrate.add_argument("--plugin", action="append", default=[], metavar="FILE_OR_MODULE",
                     help="a module of your own that registers observers, controllers, fault kinds or plants; repeatable")
    calibrate.set_defaults(func=_cmd_calibrate)

    score_ = sub.add_parser("score", help="your observer through a system's benchmark, beside the papers': a scorecard")
    score_.add_argument("system", help="a benchmark (hydraulic-slider, ... in benchmarks/robustness) or a sweep file")
    score_.add_argument("--observer", required=True, metavar="TABLE",
                        help="the observer as a TOML inline table: '{name = \"mine\", kind = \"...\", ...}'")
    score_.add_argument("--detect", action="append", default=[], metavar="RESIDUAL=FAULT",
                        help="one of its residuals and the fault it detects; repeatable")
    score_.add_argument("--out", required=True, help="the scorecard's folder")
    score_.add_argument("--draws", type=int, default=None, help="sampled draws per level (default: the benchmark's)")
    score_.add_argument("--cases", type=int, default=None, help="only the benchmark's first N cases")
    score_.add_argument("--executor", choices=("serial", "process", "ray"), default="process",
                        help="where the cells run (default: a process pool)")
    score_.add_argument("--workers", type=int, default=None, help="parallel runs (default: the CPUs)")
    score_.add_argument("--plugin", action="append", default=[], metavar="FILE_OR_MODULE",
                        help="the module that registers the observer's kind; repeatable")
    score_.set_defaults(func=_cmd_score)

    report = sub.add_parser("report", help="a sweep table over seeds: medians, intervals, plots")
    report.add_argument("table", help="a sweep's results.parquet or its folder")
    report.add_argument("--out", default=None, help="default: the table's folder")
    report.add_argument("--long", action="store_true",
                        help="also write results.long.parquet: one row per cell and result (family, subject, metric, value)")
    report.set_defaults(func=_cmd_report)
    return parser


EXIT_OK, EXIT_DIVERGED, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_LOST_CONTROL = 0, 1, 2, 3, 4


def exit_for(statuses) -> int:
    """The exit status of runs that ended with ``statuses``: 1 if one did not finish for another
    reason than leaving its envelope (diverged, stopped), else 4 if one lost control, else 0."""
    statuses = set(statuses) - {"ok"}
    if statuses - {"lost_control"}:
        return EXIT_DIVERGED
    return EXIT_LOST_CONTROL if statuses else EXIT_OK


def _one_line(text: str) -> str:
    """A message as one line (MuJoCo's XML errors and some library errors span several)."""
    return " | ".join(part.strip() for part in str(text).splitlines() if part.strip())


def _write_traceback(args) -> Path | None:
    """The full traceback of an internal error, under the run's --out folder if it has one."""
    folder = Path(getattr(args, "out", None) or tempfile.gettempdir())
    name = f"mjfault-internal-error-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.txt"
    for candidate in (folder, Path(tempfile.gettempdir())):
        try:
            candidate.mkdir(parents=True, exist_ok=True)
            path = candidate / name
            path.write_text(f"mjfault {' '.join(sys.argv[1:])}\n\n{traceback.format_exc()}")
            return path
        except OSError:
            continue
    return None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # The one-line contract: overflow in a diverging run and reader warnings are
    # reported through the run's status / the error, not as extra stderr lines.
    warnings.simplefilter("ignore")
    try:
        from mjfault import plugins

        plugins.load_entry_points()  # the installed distributions' (entry point group mjfault.plugins)
        plugins.load(getattr(args, "plugin", None) or ())
        with np.errstate(all="ignore"):
            return args.func(args)
    except BrokenPipeError:  # `mjfault inspect ... | head`
        sys.stderr = open(os.devnull, "w")
        return EXIT_OK
    except KeyboardInterrupt:
        print("mjfault: interrupted", file=sys.stderr)
        return 130
    except (MjfaultError, OSError) as exc:
        print(f"mjfault: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # a bug: one line, the traceback in a file
        where = _write_traceback(args)
        saved = f"; traceback in {where}" if where else ""
        print(f"mjfault: internal error: {type(exc).__name__}: {_one_line(exc)[:300]}{saved}",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
