"""Sweeps: many runs of one scenario over a grid of keys, seeds and plant kinds, as one table.

A sweep file (TOML)::

    name = "car-4ws-mass"
    scenario = "car-4ws-faults-apart-dry"      # a shipped name, or a .toml path (relative to here)
    plants = ["mujoco", "nominal"]             # default: both
    seeds = { start = 0, count = 10 }          # or a list [0, 1, 2]; default: the scenario's seed
    set = ["duration=10.0"]                    # --set overrides for every cell (optional)
    duration = 10.0                            # optional: run that long, windows clipped to it
    record = false                             # true: keep every cell's .rrd/.npz/.json

    [grid]                                     # every combination of these (quoted dotted paths)
    "mismatch.mass" = [1.0, 1.1, 1.2]
    ftc = ["none", "reallocate"]

    [[cases]]                                  # optional: each case is one set of values, crossed
    "observers.0.gamma" = 0.5                  # with the grid (a list, not a product)

    [sample]                                   # optional: axes drawn from distributions, jointly
    n = 64                                     # (mjfault.sampling: Sobol' or Latin hypercube)
    [sample.axes]
    "faults.0.profile.value" = { uniform = [0.5, 2.0], signed = true }

``tracking`` (default true): every cell reruns its scenario's other FTC modes for the tracking
table of ``metrics.tracking`` (false: not, and no tracking columns).
``twins`` (default true): every cell whose scenario has faults also runs its healthy twin (the
faults disabled; the seed, mismatch, manoeuvre and noise draws the same:
``faults.injector.healthy_twin``) in the same batch, and its false alarms and ROC negatives come
from the twin (``metrics``). ``healthy = true``: the cells are the twins themselves (the healthy
runs ``mjfault calibrate`` takes). A cell's values are its case's, its grid point's and its draw's;
cells are ordered by case, grid point (last key fastest), draw, plant kind, seed.

Each cell is one run (:func:`mjfault.pipeline.run_and_write`) keyed by the hash of its resolved
scenario, plant kind, seed and versions (``run_id``). Its row -- identification, the values it
set, every scalar metric of the run's JSON document (fault NRMSE, detection delay, false-alarm
rate, missed episodes, tracking and eta figures), design hashes and versions -- is written to
``<out>/cells/<key>.json`` when the cell finishes; ``<out>/results.parquet`` and ``results.csv``
are rebuilt from those files in cell order (atomically), so a killed sweep restarted with the
same file skips what is done and ends with the same table. A cell file also keeps the
fingerprint of the code that computed it (``pipeline.code_fingerprint``): after an edit of
mjfault's code, models or scenarios, a restart runs the cells again rather than mixing two
codes' numbers in one table (and says so). Wall times go to ``timings.csv``: they differ from
run to run, and the results table must not.

Executors decide where a cell runs, never what it computes: ``serial``, ``process`` (a local
process pool, the default) and ``ray`` (optional extra ``mjfault[ray]``; ``address`` joins a
running cluster, else a local one is started on 127.0.0.1). What they run are jobs: MuJoCo cells
that share the plant and the clock go in batches of up to ``batch`` cells (``BATCH``, 32) through
the batched engine (:mod:`mjfault.sim.batch`, whose run i is the single run bit for bit, so the
table does not depend on the batch size either); nominal cells run alone.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mjfault.errors import ConfigError
from mjfault.kinds import PLANT_KINDS

__all__ = ["Sweep", "Cell", "load_sweep", "sweep_cells", "run_sweep", "read_table", "EXECUTORS"]

EXECUTORS = ("serial", "process", "ray")
_KEYS = {"name", "description", "scenario", "plants", "seeds", "set", "grid", "cases", "duration",
         "record", "sample", "twins", "healthy", "tracking"}
_MAX_CELLS = 1_000_000
_TABLE_EVERY_S = 5.0  # the table is rebuilt at most this often while cells finish (and at the end)
# MuJoCo cells per batch: enough for the batched engine to pay (it reaches half of MuJoCo's own
# rate from N ~ 64 on a plant whose control is vectorised), few enough that a pool stays busy
BATCH = 32


@dataclass(frozen=True)
class Sweep:
    name: str
    scenario: str
    plants: tuple[str, ...]
    seeds: tuple[int, ...] | None  # None: the scenario's own
    set: tuple[str, ...]
    grid: tuple[tuple[str, tuple], ...]
    cases: tuple[tuple[tuple[str, Any], ...], ...]
    duration: float | None
    record: bool
    where: str
    sample: Any = None  # mjfault.sampling.SampleDesign, or None
    twins: bool = True
    healthy: bool = False
    tracking: bool = True  # rerun the other FTC modes of metrics.tracking in every cell


@dataclass(frozen=True)
class Cell:
    index: int
    values: tuple[tuple[str, Any], ...]  # the dotted paths this cell sets, in sweep order
    plant: str
    seed: int | None
    draw: int | None = None  # the index of its draw in the sweep's sample design
    drawn: tuple[tuple[str, Any], ...] = ()  # the sampled paths' values


def _fail(where: str, key: str, value: Any, allowed: str) -> ConfigError:
    shown = repr(value)
    return ConfigError(f"{where}: key {key!r} = {shown if len(shown) <= 80 else shown[:77] + '...'}; "
                       f"allowed: {allowed}")


def _paths(table: Any, where: str, key: str, lists: bool) -> tuple:
    """((dotted path, value), ...) of a [grid] or [[cases]] table; values are lists in a grid."""
    if not isinstance(table, Mapping):
        raise _fail(where, key, table, "a table of quoted dotted paths, e.g. \"mismatch.mass\"")
    out = []
    for path, value in table.items():
        if lists:
            if not isinstance(value, list) or not value:
                raise _fail(where, f"{key}.{path}", value, "a non-empty list of values (write a dotted "
                            "path in quotes: \"mismatch.mass\" = [1.0, 1.2])")
            seen: dict[str, Any] = {}
            for v in value:
                canonical = _canonical(v)
                if canonical in seen:
                    raise _fail(where, f"{key}.{path}", value, f"distinct values ({seen[canonical]!r} and {v!r} "
                                "are one value: 10 and 10.0 are the same number)")
                seen[canonical] = v
            out.append((path, tuple(value)))
        else:
            out.append((path, value))
    return tuple(out)


def _canonical(value: Any) -> str:
    """A value's identity for a grid: numbers as floats (10 and 10.0 are one), tables by key."""
    def plain(v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            if isinstance(v, dict):
                return {str(k): plain(x) for k, x in v.items()}
            if isinstance(v, list):
                return [plain(x) for x in v]
            return v
        try:
            return float(v)
        except OverflowError:
            return str(v)

    return json.dumps(plain(value), sort_keys=True, default=str)


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and check a sweep file; errors name the file, the key, the value and what is allowed."""
    from mjfault.config import read_toml

    path = Path(path)
    where = path.name
    raw = read_toml(path)
    unknown = sorted(set(raw) - _KEYS)
    if unknown:
        raise _fail(where, unknown[0], raw[unknown[0]], f"the keys {', '.join(sorted(_KEYS))}")
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise _fail(where, "name", name, "a non-empty string")
    scenario = raw.get("scenario")
    if not isinstance(scenario, str) or not scenario:
        raise _fail(where, "scenario", scenario, "a shipped scenario's name or a .toml path")
    if scenario.endswith(".toml") and not Path(scenario).is_absolute():
        scenario = str((path.parent / scenario).resolve())
    plants = raw.get("plants", list(PLANT_KINDS))
    if (not isinstance(plants, list) or not plants or len(set(map(str, plants))) != len(plants)
            or any(p not in PLANT_KINDS for p in plants)):
        raise _fail(where, "plants", plants, f"a list of distinct plant kinds among {', '.join(PLANT_KINDS)}")
    seeds = raw.get("seeds")
    if isinstance(seeds, Mapping):
        extra = sorted(set(seeds) - {"start", "count"})
        start, count = seeds.get("start", 0), seeds.get("count")
        if extra or not all(isinstance(v, int) and not isinstance(v, bool) for v in (start, count)) \
                or start < 0 or not 0 < count <= _MAX_CELLS:
            raise _fail(where, "seeds", dict(seeds), "a list of seeds, or {start = S, count = N} with "
                        "S >= 0 and N > 0")
        seeds = list(range(start, start + count))
    if seeds is not None and (not isinstance(seeds, list) or not seeds or len(set(seeds)) != len(seeds)
                              or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**63
                                         for s in seeds)):
        raise _fail(where, "seeds", seeds, "a list of distinct integers 0..2**63-1, or {start, count}")
    overrides = raw.get("set", [])
    if not isinstance(overrides, list) or not all(isinstance(s, str) and "=" in s for s in overrides):
        raise _fail(where, "set", overrides, "a list of \"KEY=VALUE\" strings (as --set)")
    grid = _paths(raw.get("grid", {}), where, "grid", lists=True)
    cases = raw.get("cases", [])
    if not isinstance(cases, list):
        raise _fail(where, "cases", cases, "an array of tables [[cases]]")
    cases = tuple(_paths(c, where, f"cases[{i}]", lists=False) for i, c in enumerate(cases))
    duration = raw.get("duration")
    if duration is not None and (isinstance(duration, bool) or not isinstance(duration, (int, float))
                                 or not (math.isfinite(duration) and duration > 0)):
        raise _fail(where, "duration", duration, "a finite number > 0 [s]")
    record = raw.get("record", False)
    flags = {}
    for key, default in (("record", False), ("twins", True), ("healthy", False), ("tracking", True)):
        flags[key] = raw.get(key, default)
        if not isinstance(flags[key], bool):
            raise _fail(where, key, flags[key], "true or false")
    sample = None
    if "sample" in raw:
        from mjfault.sampling import parse_sample

        sample = parse_sample(raw["sample"], where)
        clash = sorted({a.path for a in sample.axes} & ({p for p, _ in grid} | {p for c in cases for p, _ in c}))
        if clash:
            raise _fail(where, f"sample.axes.{clash[0]}", clash[0], "a path the grid and cases do not set")
    sweep = Sweep(name, scenario, tuple(plants), None if seeds is None else tuple(seeds),
                  tuple(overrides), grid, cases, None if duration is None else float(duration), record,
                  where, sample, flags["twins"], flags["healthy"], flags["tracking"])
    n = _count(sweep)
    if n > _MAX_CELLS:
        raise ConfigError(f"{where}: {n} cells; allowed: at most {_MAX_CELLS}")
    return sweep


def _count(sweep: Sweep) -> int:
    n = max(len(sweep.cases), 1) * len(sweep.plants) * (len(sweep.seeds) if sweep.seeds else 1)
    n *= sweep.sample.n if sweep.sample is not None else 1
    for _, values in sweep.grid:
        n *= len(values)
    return n


def sweep_cells(sweep: Sweep) -> list[Cell]:
    """Every cell, in the table's order: case, the grid (last key fastest), draw, plant, seed."""
    from mjfault.sampling import draws

    cells = []
    grid_paths = [p for p, _ in sweep.grid]
    design = [(None, ())] if sweep.sample is None else list(enumerate(draws(sweep.sample)))
    for case in sweep.cases or ((),):
        for combo in itertools.product(*(v for _, v in sweep.grid)):
            values = (*case, *zip(grid_paths, combo))
            for draw, drawn in design:
                for plant in sweep.plants:
                    for seed in sweep.seeds or (None,):
                        cells.append(Cell(len(cells), tuple(values), plant, seed, draw, drawn))
    return cells


def cell_scenario(sweep: Sweep, cell: Cell) -> dict:
    """The cell's resolved, validated scenario (its healthy twin in a healthy sweep)."""
    from mjfault.config import load_scenario
    from mjfault.faults.injector import healthy_twin

    scenario = load_scenario(sweep.scenario, list(sweep.set), duration=sweep.duration,
                             values={**dict(cell.values), **dict(cell.drawn)})
    return healthy_twin(scenario) if sweep.healthy else scenario


def _check_disjoint(sweep: Sweep, cell: Cell, scenario: dict, seed: int, calibrations: dict) -> None:
    """An evaluation's seeds and its thresholds' calibration seeds must be disjoint (else its
    false alarms would be measured on the runs that set the thresholds)."""
    from mjfault.thresholds import load_thresholds, thresholds_path

    if sweep.healthy:
        return
    path = thresholds_path(scenario.get("thresholds", "scenario"), scenario)
    if path is None:
        return
    if str(path) not in calibrations:
        calibrations[str(path)] = set(load_thresholds(path)["seeds"])
    if seed in calibrations[str(path)]:
        raise ConfigError(f"{sweep.where}: cell {cell.index} runs seed {seed}, one of the seeds that calibrated "
                          f"{path}; allowed: seeds disjoint from the calibration's (its false alarms must come "
                          "from other runs)")


def _twin_of(sweep: Sweep, scenario: dict) -> dict | None:
    """The cell's healthy twin to run beside it, or None (a healthy cell, or twins = false)."""
    from mjfault.faults.injector import has_twin, healthy_twin

    return healthy_twin(scenario) if sweep.twins and not sweep.healthy and has_twin(scenario) else None


# --- one cell -----------------------------------------------------------------------------------

def _scalars(doc: Any, prefix: str, out: dict) -> None:
    """Every number, string and bool of a metrics document under a dotted column name; a list
    of numbers (per tracking period) as name[i]; the configured windows are not results."""
    if isinstance(doc, Mapping):
        for key, value in doc.items():
            if key in ("window", "periods") or (prefix == "" and key in _NOT_RESULTS):
                continue
            _scalars(value, f"{prefix}{key}." if isinstance(value, (Mapping, list)) else f"{prefix}{key}", out)
    elif isinstance(doc, list):
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) or v is None for v in doc):
            for i, v in enumerate(doc):
                out[f"{prefix.rstrip('.')}[{i}]"] = v
    else:
        out[prefix] = doc


# identification and cost keys of a run document that the row carries its own way
_NOT_RESULTS = {"run_id", "scenario", "plant", "seed", "wall_time_s", "versions", "designs", "units", "stop",
                "status_message", "thresholds", "injection", "triggers"}


def run_cell(sweep: Sweep, cell: Cell, out_dir: str | None) -> tuple[dict, dict]:
    """Run one cell: (its row, its timing). Pure but for the wall time and the optional files."""
    from mjfault.pipeline import run_and_write, run_id

    scenario = cell_scenario(sweep, cell)
    seed = scenario["seed"] if cell.seed is None else cell.seed
    key = run_id(scenario, cell.plant, seed)
    start = time.perf_counter()
    record_dir = Path(out_dir) / "recordings" / key if (out_dir and sweep.record) else Path(".")
    result, doc, _, error = run_and_write(scenario, cell.plant, record_dir, seed, record=sweep.record,
                                          twin=_twin_of(sweep, scenario) is not None, tracking=sweep.tracking)
    return _row(sweep, cell, scenario, key, seed, doc, error, time.perf_counter() - start)


def run_batch(sweep: Sweep, cells: list[Cell], out_dir: str | None, threads: int | None = None) -> list:
    """Run cells that share the plant kind and the clock as one batch
    (:class:`mjfault.sim.batch.BatchSession`): [(row, timing), ...], each the row
    :func:`run_cell` gives (run i of a batch is the single run bit for bit; the tracking
    reruns stay single runs). Wall time is the batch's, shared out. If the batch cannot run
    (an error outside the physics, e.g. a fault expression failing at some t), every cell
    runs alone, which is what decides its result."""
    from mjfault.pipeline import finish_run, run_id
    from mjfault.sim.batch import BatchSession

    scenarios = [cell_scenario(sweep, cell) for cell in cells]
    seeds = [sc["seed"] if cell.seed is None else cell.seed for sc, cell in zip(scenarios, cells)]
    twins = [_twin_of(sweep, sc) for sc in scenarios]
    runs = list(zip(scenarios, seeds)) + [(tw, seed) for tw, seed in zip(twins, seeds) if tw is not None]
    start = time.perf_counter()
    try:  # the twins in the same batch: the same kernels, the same rows' float order
        batch = BatchSession(cells=runs, plant_kind=cells[0].plant, threads=threads)
        results = batch.run()
    except ConfigError:
        return [run_cell(sweep, cell, out_dir) for cell in cells]
    twin_results = iter(results[len(cells):])
    wall = (time.perf_counter() - start) / len(cells)
    out = []
    for cell, scenario, seed, session, result, twin in zip(cells, scenarios, seeds, batch.sessions, results, twins):
        key = run_id(scenario, cell.plant, seed)
        t0 = time.perf_counter()
        record_dir = Path(out_dir) / "recordings" / key if (out_dir and sweep.record) else Path(".")
        error = None if result.status == "ok" else result.status_message
        _, doc, _, _ = finish_run(scenario, cell.plant, record_dir, seed, session, result, error,
                                  record=sweep.record, twin=next(twin_results) if twin is not None else None,
                                  tracking=sweep.tracking)
        out.append(_row(sweep, cell, scenario, key, seed, doc, error, wall + time.perf_counter() - t0))
    return out


def _identified(row: dict, sweep: Sweep, cell: Cell, scenario: dict) -> dict:
    """A finished run's row as this sweep's cell: its identification and set values from the
    cell, its results from the run (a run another sweep computed names that sweep's values)."""
    head = _head(cell, row["key"], scenario, scenario["seed"] if cell.seed is None else cell.seed)
    return {**head, **{k: v for k, v in row.items()
                       if k not in head and not k.startswith(("set.", "draw.")) and k != "draw"}}


def _head(cell: Cell, key: str, scenario: dict, seed: int) -> dict:
    """A row's identification: the cell, its run, the values it set and its draw."""
    head = {"cell": cell.index, "key": key, "scenario": scenario["name"], "plant": cell.plant, "seed": seed}
    head.update({f"set.{path}": value for path, value in cell.values})
    if cell.draw is not None:
        head["draw"] = cell.draw
        head.update({f"draw.{path}": value for path, value in cell.drawn})
    return head


def _row(sweep: Sweep, cell: Cell, scenario: dict, key: str, seed: int, doc: dict, error, wall: float):
    row = _head(cell, key, scenario, seed)
    # how the run ended: a run that lost control or diverged is a row of its own kind, with when and
    # where it stopped (a report counts it apart, never in a median)
    stop = doc.get("stop") or {}
    row.update(status=doc["status"], status_message=doc.get("status_message", ""),
               stop_time_s=stop.get("time_s"), stop_channel=stop.get("channel"))
    # the thresholds' source: the scenario's own, or a calibration file's hash and level
    thresholds = doc.get("thresholds") or {"source": "scenario"}
    row["thresholds"] = (thresholds["source"] if thresholds["source"] == "scenario"
                         else f"{thresholds['sha256']} {thresholds['rule']} {thresholds['far']}")
    metrics: dict = {}
    _scalars(doc, "", metrics)
    metrics.pop("status", None)
    row.update(sorted(metrics.items()))
    row.update({f"design.{name}": d.get("design_hash") for name, d in sorted(doc["designs"].items())})
    row["versions"] = json.dumps(doc["versions"], sort_keys=True)
    return row, {"cell": cell.index, "key": key, "wall_time_s": wall, "sim_time_s": doc["sim_time_s"],
                 "physics_steps": doc["physics_steps"], "error": None if error is None else str(error)}


def _run_job(job: tuple) -> list:
    """A process or Ray worker's entry: run the job's cells (one, or a batch) and keep their row
    files (the worker writes them, so a killed driver loses no finished cell)."""
    from mjfault.pipeline import code_fingerprint

    from mjfault import plugins

    sweep, cells, out_dir, threads, inputs, plugin_specs = job
    plugins.load_entry_points()
    plugins.load(plugin_specs)  # the driver's plugins, before anything is looked up
    code = code_fingerprint()  # before the cells: what they run is what is read now
    done = [run_cell(sweep, cells[0], out_dir)] if len(cells) == 1 else run_batch(sweep, cells, out_dir, threads)
    for row, timing in done:
        _write_cell(Path(out_dir), row, timing, code, inputs)
    return [(row, timing, code) for row, timing in done]


def _jobs(sweep: Sweep, cells: list[Cell], scenarios: dict, out_dir: str, batch: int, threads: int,
          inputs: str) -> list:
    """The cells to run as jobs: MuJoCo cells sharing the plant and the clock in batches of up to
    ``batch`` (in cell order within each group), every other cell alone."""
    from mjfault.plugins import loaded as loaded_plugins

    loaded = loaded_plugins()  # each worker loads the driver's plugins (mjfault.plugins)
    groups: dict = {}
    jobs = []
    for cell in cells:
        sc = scenarios[cell.index]
        if cell.plant == "mujoco" and batch > 1:
            groups.setdefault((sc["plant"], sc["duration"], sc["physics_dt"], sc["control_dt"]), []).append(cell)
        else:
            jobs.append((sweep, [cell], out_dir, threads, inputs, loaded))
    for group in groups.values():
        for i in range(0, len(group), batch):
            jobs.append((sweep, group[i:i + batch], out_dir, threads, inputs, loaded))
    return sorted(jobs, key=lambda job: job[1][0].index)


# --- files --------------------------------------------------------------------------------------

def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _write_cell(out_dir: Path, row: dict, timing: dict, code: str, inputs: str) -> None:
    folder = out_dir / "cells"
    folder.mkdir(parents=True, exist_ok=True)
    # the fingerprint of the worker that ran it and the scenario file's version it read
    doc = {"row": row, "timing": timing, "code": code, "inputs": inputs}
    _atomic_text(folder / f"{row['key']}.json", json.dumps(doc, allow_nan=True))


def _read_cell(path: Path, key: str, code: str, inputs: str) -> dict | None:
    """A finished cell's file, or None if it is missing, not whole, tampered with, or computed by
    other code than ``code`` (``pipeline.code_fingerprint``: the cell key names the versions of
    the numerical packages and mjfault's, not an edit within one) or from another version of the
    scenario file than ``inputs``; that cell runs again."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("row"), dict) or doc["row"].get("key") != key:
        return None
    timing = doc.get("timing")
    if not (isinstance(timing, dict) and set(_TIMING) <= set(timing)
            and all(_plain_scalar(timing[k]) for k in _TIMING)
            and all(_plain_scalar(v) or k.startswith(("set.", "draw.")) for k, v in doc["row"].items())):
        return None  # damaged or tampered with: the cell runs again
    return doc if doc.get("code") == code and doc.get("inputs") == inputs else None


_TIMING = ("cell", "key", "wall_time_s", "sim_time_s", "physics_steps", "error")


def _plain_scalar(v) -> bool:
    """What a cell file's row and timing hold: None, a bool, a string, an int or a float."""
    return v is None or isinstance(v, (bool, str, int, float))


def _column_type(values: list):
    """One arrow type per column, decided by its values alone (so the same rows give the same
    schema on every machine and executor): bool, int64, float64, string, else JSON text."""
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_(), values
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64(), values
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64(), [None if v is None else float(v) for v in values]
    if all(isinstance(v, str) for v in present):
        return pa.string(), values
    return pa.string(), [None if v is None else json.dumps(v, sort_keys=True) for v in values]


def _write_table(out_dir: Path, rows: list[dict], timings: list[dict]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    arrays, fields = [], []
    for name in columns:
        kind, values = _column_type([row.get(name) for row in rows])
        arrays.append(pa.array(values, type=kind))
        fields.append(pa.field(name, kind))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    buffer = pa.BufferOutputStream()
    pq.write_table(table, buffer, compression="zstd")
    tmp = out_dir / f".results.parquet.{os.getpid()}.tmp"
    with open(tmp, "wb") as f:
        f.write(buffer.getvalue().to_pybytes())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, out_dir / "results.parquet")
    _atomic_text(out_dir / "results.csv", _csv(list(columns), rows))
    _atomic_text(out_dir / "timings.csv", _csv(["cell", "key", "wall_time_s", "sim_time_s",
                                                "physics_steps", "error"], timings))


def _csv(columns: list[str], rows: list[dict]) -> str:
    """CSV with floats as repr (the shortest text that reads back to the same double)."""
    def cell(v):
        if v is None:
            return ""
        if isinstance(v, float):
            return repr(v)
        if isinstance(v, (list, dict)):
            return json.dumps(v, sort_keys=True)
        return v

    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([cell(row.get(c)) for c in columns])
    return text.getvalue()


def read_table(path: str | os.PathLike, form: str = "wide"):
    """A sweep's results as a pyarrow Table (``results.parquet`` or its folder): one row per cell
    and one column per result (``form = "wide"``), or one row per cell and result
    (``form = "long"``, :func:`long_form`)."""
    import pyarrow.parquet as pq

    if form not in ("wide", "long"):
        raise ConfigError(f"read_table: form = {form!r}; allowed: 'wide', 'long'")
    path = Path(path)
    table = pq.read_table(path / "results.parquet" if path.is_dir() else path)
    return long_form(table) if form == "long" else table


# a row's identification and cost (the columns _row writes besides the metrics document)
_ID_COLUMNS = {"cell", "key", "scenario", "plant", "seed", "draw", "status", "status_message", "stop_time_s",
               "stop_channel", "thresholds", "control_dt", "control_steps", "physics_dt", "physics_steps",
               "samples", "sim_time_s", "versions"}


def _is_id(column: str) -> bool:
    return column in _ID_COLUMNS or column.startswith(("set.", "draw.", "design."))


def split_result(column: str) -> tuple[str, str, str, str]:
    """A wide result column's (family, qualifier, subject, metric): the metrics document's
    section, what selects within it (a matched rule and level), the observer key or name it is
    about and the quantity. ``detection.hinf/f_front.auc`` is ``("detection", "", "hinf/f_front",
    "auc")``; ``matched.run.0.05.hinf/f_front.detected_within.0.1`` is ``("matched", "run.0.05",
    "hinf/f_front", "detected_within.0.1")``; ``states.smo.rmse`` is ``("states", "", "smo", "rmse")``."""
    family, _, rest = column.partition(".")
    parts = rest.split(".") if rest else []
    at = next((i for i, part in enumerate(parts) if "/" in part), None)
    if at is not None:
        return family, ".".join(parts[:at]), parts[at], ".".join(parts[at + 1:])
    if len(parts) >= 2:
        return family, "", parts[0], ".".join(parts[1:])
    return family, "", "", rest


def long_form(table):
    """The wide sweep table as one row per (cell, result): its identification columns, then
    ``family``, ``qualifier``, ``subject``, ``metric`` (:func:`split_result`), ``value`` (float64:
    a number, a bool as 0/1, null for a string or a missing result) and ``text`` (a string result,
    else null). Rows are in the wide table's order, result by result within each cell."""
    import numpy as np
    import pyarrow as pa
    import pyarrow.compute as pc

    ids = [c for c in table.column_names if _is_id(c)]
    results = [c for c in table.column_names if not _is_id(c)]
    n, m = table.num_rows, len(results)
    order = np.arange(n).repeat(m)  # cell-major: each cell's results together
    out = {c: table.column(c).take(pa.array(order)) for c in ids}
    labels = [split_result(c) for c in results]
    for j, name in enumerate(("family", "qualifier", "subject", "metric")):
        encoded = pa.array([label[j] for label in labels], pa.string()).dictionary_encode()
        out[name] = pa.DictionaryArray.from_arrays(  # (the m labels once, repeated over the cells)
            pa.array(np.tile(encoded.indices.to_numpy(zero_copy_only=False), n), pa.int32()), encoded.dictionary)
    values = np.full((n, m), np.nan)
    valid = np.zeros((n, m), dtype=bool)
    texts: list = [[None] * m for _ in range(n)]
    for j, c in enumerate(results):
        col = table.column(c)
        kind = col.type
        if pa.types.is_string(kind) or pa.types.is_large_string(kind):
            for i, v in enumerate(col.to_pylist()):
                texts[i][j] = v
        elif pa.types.is_null(kind):
            continue
        else:
            numeric = pc.cast(col, pa.float64()) if not pa.types.is_boolean(kind) else pc.cast(pc.cast(col, pa.int8()), pa.float64())
            values[:, j] = numeric.to_numpy(zero_copy_only=False)
            valid[:, j] = numeric.is_valid().to_numpy(zero_copy_only=False)
    out["value"] = pa.array(values.ravel(), pa.float64(), mask=~valid.ravel())
    out["text"] = pa.array([t for row in texts for t in row], pa.string())
    return pa.table(out)


MANIFEST = "sweep.json"


def _scenario_version(sweep: Sweep) -> str:
    """A hash of the scenario file a sweep of a path reads ("shipped": the code fingerprint
    covers the shipped scenarios)."""
    import hashlib

    if not sweep.scenario.endswith(".toml"):
        return "shipped"
    try:
        return hashlib.sha256(Path(sweep.scenario).read_bytes()).hexdigest()[:16]
    except OSError as exc:
        raise ConfigError(f"{sweep.where}: scenario {sweep.scenario!r} cannot be read ({exc.strerror or exc})") from None


def _claim(out: Path, sweep: Sweep) -> str:
    """Make ``out`` this sweep's folder, or refuse it: a table never mixes two sweeps. The folder's
    ``sweep.json`` names the sweep that began in it (its name and scenario), its ``record`` option
    and the version of its scenario file. Another sweep's folder (or one with cells but no
    manifest) and a resume with another ``record`` are refused; a changed scenario file is said,
    and its cells run again. The same sweep with more cells (seeds, levels) reuses the runs it
    has. Returns the scenario file's version, which every cell file carries."""
    version = _scenario_version(sweep)
    path = out / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None
    except (OSError, ValueError):
        manifest = {}
    if manifest is None:
        if (out / "cells").is_dir() or (out / "results.parquet").exists():
            raise ConfigError(f"--out {out}: holds the cells or table of a sweep that left no {MANIFEST} (another "
                              f"sweep, or an earlier mjfault); allowed: an empty folder, or the folder a sweep of "
                              f"{sweep.where} began in")
    elif not isinstance(manifest, dict) or manifest.get("format") != "mjfault-sweep":
        raise ConfigError(f"--out {out}: {MANIFEST} is not an mjfault sweep manifest; allowed: a folder "
                          "a sweep began in, or an empty one")
    else:
        if (manifest.get("name"), manifest.get("scenario")) != (sweep.name, sweep.scenario):
            raise ConfigError(f"--out {out}: holds sweep {str(manifest.get('name'))[:80]!r} of scenario "
                              f"{str(manifest.get('scenario'))[:200]!r}, not {sweep.name!r} of {sweep.scenario!r} "
                              f"({sweep.where}); allowed: the sweep that began there, or another folder")
        if manifest.get("record") != sweep.record:
            raise ConfigError(f"{sweep.where}: record = {str(sweep.record).lower()}, but the sweep in {out} began "
                              f"with record = {str(manifest.get('record')).lower()}; allowed: the same (a resume "
                              "keeps the options its sweep began with)")
        if manifest.get("scenario_version") != version:
            print(f"{sweep.name}: the scenario file {sweep.scenario} changed since this sweep began in {out}; "
                  "the cells of the earlier version run again", file=sys.stderr)
    _atomic_text(path, json.dumps({"format": "mjfault-sweep", "name": sweep.name,
                                   "record": sweep.record, "scenario": sweep.scenario,
                                   "scenario_version": version}, indent=1, sort_keys=True) + "\n")
    return version


def _remove_dead_temporaries(out: Path) -> None:
    """The temporaries a killed sweep left (``.<file>.<pid>.tmp`` of the table and the cells)
    whose writer is gone; a live writer's are left alone."""
    import re

    pattern = re.compile(r"^\..+\.(\d+)\.tmp$")
    for folder in (out, out / "cells"):
        if not folder.is_dir():
            continue
        for path in folder.iterdir():
            m = pattern.match(path.name)
            if m and not _alive(int(m.group(1))):
                try:
                    path.unlink()
                except OSError:
                    pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    except (OverflowError, ValueError):  # not a pid at all
        return False
    return True


def _end_with_parent(parent: int) -> None:
    """A pool worker's initializer: it ends when the sweep's driver does (killed, it leaves no
    orphan that runs on for minutes). Linux: the kernel's parent-death signal; everywhere: a
    thread that watches the parent."""
    import threading

    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass

    def watch():
        while True:
            if os.getppid() != parent:
                os._exit(1)
            time.sleep(0.2)

    if os.getppid() != parent:
        os._exit(1)
    threading.Thread(target=watch, name="mjfault-parent-watch", daemon=True).start()


# --- executors ----------------------------------------------------------------------------------

def _serial(jobs: list, workers: int, address: str | None) -> Iterable:
    for job in jobs:
        yield _run_job(job)


def _process(jobs: list, workers: int, address: str | None) -> Iterable:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn: a fresh interpreter per worker (MuJoCo's global callbacks and thread pools do not
    # survive a fork cleanly); each imports mjfault once and runs many cells
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                             initializer=_end_with_parent, initargs=(os.getpid(),)) as pool:
        futures = [pool.submit(_run_job, job) for job in jobs]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()


def _ray(jobs: list, workers: int, address: str | None) -> Iterable:
    try:
        import ray
    except ImportError:
        raise ConfigError("executor 'ray' needs Ray: pip install 'mjfault[ray]'") from None
    import logging

    started = not ray.is_initialized()
    if started:
        quiet = {"log_to_driver": False, "logging_level": logging.ERROR}
        if address:
            ray.init(address=address, **quiet)
        else:
            # a local cluster of this machine, no dashboard, its node on the loopback address
            # (Ray 2.61's gRPC servers still listen on every interface: see the README)
            ray.init(num_cpus=workers, include_dashboard=False, _node_ip_address="127.0.0.1", **quiet)
    try:
        remote = ray.remote(num_cpus=1)(_run_job)
        pending = [remote.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


_EXECUTORS: dict[str, Callable] = {"serial": _serial, "process": _process, "ray": _ray}


def run_sweep(sweep: Sweep | str | os.PathLike, out_dir: str | os.PathLike, *, executor: str = "process",
              workers: int | None = None, address: str | None = None, progress: bool | None = None,
              batch: int = BATCH) -> Path:
    """Run every cell not done yet into ``out_dir``; the path of ``results.parquet``.

    Every cell's scenario is resolved and checked (and each distinct one built on its plant kind)
    before any cell runs. MuJoCo cells that share the plant and the clock run as batches of up to
    ``batch`` (1: every cell alone; the table is the same bit for bit either way); the executor
    runs the jobs. ``progress``: a tqdm bar on stderr (None: when stderr is a terminal).
    """
    from mjfault.sim.runner import Session

    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    if executor not in _EXECUTORS:
        raise ConfigError(f"executor = {executor!r}; allowed: {', '.join(EXECUTORS)}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigError(f"workers = {workers!r}; allowed: an integer >= 1")
    if isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 4096:
        raise ConfigError(f"batch = {batch!r}; allowed: an integer 1..4096")
    workers = workers or os.cpu_count() or 1
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not os.access(out, os.W_OK):
        raise ConfigError(f"output folder {out} is not writable")
    cells = sweep_cells(sweep)
    keys, built, scenarios, calibrations = [], set(), {}, {}
    from mjfault.pipeline import code_fingerprint, run_id

    for cell in cells:
        try:
            scenario = scenarios[cell.index] = cell_scenario(sweep, cell)
            seed = scenario["seed"] if cell.seed is None else cell.seed
            shape = (_canonical([list(v) for v in cell.values]), cell.plant)  # (values may be lists, tables)
            if shape not in built:
                Session(scenario, cell.plant, seed)
                built.add(shape)
        except ConfigError as exc:
            shown = ", ".join(f"{p} = {v!r}" for p, v in cell.values) or "no values"
            raise ConfigError(f"{sweep.where}: cell {cell.index} ({shown}; {cell.plant}): {exc}") from None
        keys.append(run_id(scenario, cell.plant, seed))
        _check_disjoint(sweep, cell, scenario, seed, calibrations)
    if len(set(keys)) != len(keys):
        raise ConfigError(f"{sweep.where}: two cells resolve to the same run (a grid value that "
                          "does not change the scenario?); every cell must differ")
    _remove_dead_temporaries(out)
    inputs = _claim(out, sweep)
    finished, stale = {}, 0
    code = code_fingerprint()
    for cell, key in zip(cells, keys):
        path = out / "cells" / f"{key}.json"
        doc = _read_cell(path, key, code, inputs)
        if doc is not None:
            # the run is this cell's (the key is the run's): its row names this sweep's cell
            doc["row"] = _identified(doc["row"], sweep, cell, scenarios[cell.index])
            finished[cell.index] = doc
        elif path.is_file():
            stale += 1
    # a pool's workers share the cores: each batch then steps on one thread
    threads = 1 if executor != "serial" and workers > 1 else workers
    todo = _jobs(sweep, [c for c in cells if c.index not in finished], scenarios, str(out), batch, threads,
                 inputs)

    def rebuild():
        docs = [finished[i] for i in sorted(finished)]
        rows = [{**d["row"], "cell": i} for i, d in zip(sorted(finished), docs)]
        _write_table(out, rows, [{**d["timing"], "cell": i} for i, d in zip(sorted(finished), docs)])

    from tqdm import tqdm

    bar = tqdm(total=len(cells), initial=len(finished), desc=sweep.name, unit="run",
               disable=(not progress) if progress is not None else None)
    if stale:
        tqdm.write(f"{sweep.name}: {stale} finished cell(s) in {out / 'cells'} were computed by other "
                   "code or another version of the scenario file, or are damaged; they run again",
                   file=sys.stderr)
    last = time.monotonic()
    try:
        for done in (_EXECUTORS[executor](todo, workers, address) if todo else ()):
            for row, timing, worker_code in done:
                if worker_code != code:  # a cluster's worker with another checkout or install
                    raise ConfigError(f"{sweep.name}: cell {row['cell']} ran on a worker with other mjfault "
                                      f"code ({worker_code}, here {code}); install the same code there")
                finished[row["cell"]] = {"row": row, "timing": timing}
            bar.update(len(done))
            if time.monotonic() - last > _TABLE_EVERY_S:
                rebuild()
                last = time.monotonic()
    finally:
        bar.close()
        if finished:
            rebuild()
    return out / "results.parquet"
