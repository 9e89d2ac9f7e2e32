"""Write finished runs to disk (.rrd, .npz, .json) and read them back.

This is the only module that imports rerun (rerun-sdk 0.41). A run is written
once, after it finished, with one batched ``send_columns`` per scalar entity;
logging per sample costs ~30 µs a call and is never done.

Files of a run ``<stem>``:

``<stem>.rrd``
    A rerun recording (application id ``"mjfault"``, recording name ``<stem>``)
    with a default blueprint. Every signal is a float64 ``rr.Scalars`` entity on
    two timelines, ``step`` (sequence, k) and ``sim_time`` (duration, seconds;
    rerun stores it in integer nanoseconds, so exact times come from ``/meta``:
    ``t[k] = k * control_dt``)::

        /plant/state/<state>            /estimates/state/<observer>/<state>
        /sensors/clean/<output>         /sensors/measured/<output>
        /control/commanded/<input>      /control/applied/<input>
        /faults/true/<fault>            /faults/active/<fault>      (0/1)
        /faults/estimated/<observer>/<fault>
        /disturbances/true/<name>       /disturbances/estimated/<observer>/<name>
        /residuals/<observer>/<name>    /alarms/<observer>/<name>   (0/1)
        /thresholds/<observer>/<name>   (each detection threshold, a constant series)

    Each series has a fixed colour (``TRUTH``, ``OBSERVER_COLOURS`` in observer order,
    ``MEASURED``, ``COMMANDED``, ``APPLIED``, ``THRESHOLD``, ``ALARM``, ``EPISODE``); 0/1
    series aggregate by their maximum. The blueprint's tabs: ``summary`` (per detected fault:
    truth and estimates, the residual against its threshold, the alarm against the fault's
    episodes), ``faults``, ``residuals``, ``states``, ``disturbances``, ``sensors`` (with the
    measurement noise), ``control``; every view names its unit (``/meta`` ``units``).

    ``/meta`` (static ``rr.TextDocument``) holds the JSON of :func:`run_meta`:
    scenario, plant, seed, physics_dt, control_dt, n, status, step counts, the
    scenario's ``[metrics]`` table, ``state_names``/``output_names``/``input_names``
    and ``channels`` (the keys of every dict-valued group), which is what
    :func:`read_rrd` uses to map entities back to arrays. NaN (sensor dropout) is stored as a float64 NaN and
    comes back as NaN.
``<stem>.npz``
    Every array of the SimResult under the same group names (``t``, ``state``,
    ``y_clean``, ``faults_true/<fault>``, ``faults_est/<observer>/<fault>``, ...),
    channel names as unicode arrays and ``meta`` as a 0-d unicode array holding
    the same JSON. No object arrays: it loads with ``allow_pickle=False``.
``<stem>.json``
    The metrics document given to :func:`write_run`, written with
    ``allow_nan=False``.

Every file is written under a temporary name in its final directory, flushed to
disk and then ``os.replace``-d, so a crash or an exception never leaves a
truncated file under a final name. :func:`write_run` renames only once all three
temporaries are complete.
"""

from __future__ import annotations

import contextlib
import glob
import json
import math
import os
import sys
import tempfile
import time
import uuid
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from mjfault.envelope import as_json
from mjfault.errors import ConfigError, MjfaultError
from mjfault.limits import MAX_CHANNELS, MAX_NAME_LENGTH, MAX_RECORDED_STEPS, MAX_SEED
from mjfault.metrics import compute_metrics
from mjfault.metrics_config import validate_config as validate_metrics_config
from mjfault.sim.result import SimResult

APPLICATION_ID = "mjfault"
FORMAT_VERSION = 1
META_ENTITY = "/meta"
STEP = "step"
SIM_TIME = "sim_time"
_SCALARS = "Scalars:scalars"
_TEXT = "TextDocument:text"

# (group, entity prefix, kind): kind "matrix" = (n, k) array with a name list,
# "dict" = name -> (n,), "observer_dict" = "<observer>/<name>" -> (n,),
# "observer_matrix" = observer -> (n, nx) in state_names order.
_GROUPS = (
    ("state", ("plant", "state"), "matrix", "state_names"),
    ("y_clean", ("sensors", "clean"), "matrix", "output_names"),
    ("y_meas", ("sensors", "measured"), "matrix", "output_names"),
    ("u_cmd", ("control", "commanded"), "matrix", "input_names"),
    ("u_applied", ("control", "applied"), "matrix", "input_names"),
    ("faults_true", ("faults", "true"), "dict", None),
    ("faults_active", ("faults", "active"), "dict", None),
    ("faults_est", ("faults", "estimated"), "observer_dict", None),
    ("disturbances_true", ("disturbances", "true"), "dict", None),
    ("disturbances_est", ("disturbances", "estimated"), "observer_dict", None),
    ("state_est", ("estimates", "state"), "observer_matrix", "state_names"),
    ("residuals", ("residuals",), "observer_dict", None),
    ("alarms", ("alarms",), "observer_dict", None),
    ("controller_signals", ("control", "internal"), "dict", None),
    ("outputs_est", ("estimates", "outputs"), "observer_dict", None),
)
_BOOL_GROUPS = frozenset({"faults_active", "alarms"})
_DICT_GROUPS = tuple(g for g, _, kind, _ in _GROUPS if kind != "matrix")


def _path(*parts: str) -> str:
    return "/" + "/".join(rr.escape_entity_path_part(p) for p in parts)


def _split_key(group: str, key: str) -> tuple[str, str]:
    observer, sep, name = key.partition("/")
    if not sep or not observer or not name:
        raise ConfigError(
            f"record: key {key!r} of {group} is not of the form '<observer>/<name>'"
        )
    return observer, name


@dataclass(frozen=True)
class _Channel:
    """One scalar entity: where it lives in the .rrd and in the SimResult."""

    path: str
    group: str
    key: str | None  # dict key (None for matrix groups)
    column: int | None  # column of a matrix / observer_matrix (None for dicts)
    label: str


def run_meta(result: SimResult) -> dict:
    """The JSON-serialisable description of a run stored in ``/meta`` and the .npz."""
    return {
        "format": "mjfault-run",
        "format_version": FORMAT_VERSION,
        "scenario": result.scenario,
        "plant": result.plant,
        "seed": int(result.seed),
        "physics_dt": float(result.physics_dt),
        "control_dt": float(result.control_dt),
        "n": result.n,
        "status": result.status,
        "status_message": result.status_message,
        "stop": result.stop,
        "physics_steps": int(result.physics_steps),
        "control_steps": int(result.control_steps),
        "wall_time_s": float(result.wall_time_s),
        "metrics_config": result.metrics_config,
        "envelope": as_json(result.envelope) if result.envelope else {},
        "state_names": list(result.state_names),
        "output_names": list(result.output_names),
        "input_names": list(result.input_names),
        # the keys of every dict-valued signal group, e.g. channels["faults_est"] = ["sto/fa"]
        "channels": {g: list(getattr(result, g)) for g in _DICT_GROUPS},
        "run_id": result.run_id,
        # group -> name -> unit (SimResult.units; absent in recordings before it: no units)
        "units": result.units,
        "fault_kinds": result.fault_kinds,
    }


def _meta_json(meta: dict) -> str:
    try:
        return json.dumps(meta, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"record: run metadata is not JSON-serialisable ({exc}); metrics_config = "
            f"{meta.get('metrics_config')!r} must hold only strings, numbers, booleans, "
            "lists and tables of finite values"
        ) from exc


def _channels(meta: dict) -> list[_Channel]:
    """Every scalar entity of a run, derived from the names in ``meta`` alone."""
    names = {**meta["channels"], **{k: meta[k] for k in
                                    ("state_names", "output_names", "input_names")}}
    out: list[_Channel] = []
    for group, prefix, kind, name_list in _GROUPS:
        if kind == "matrix":
            for j, nm in enumerate(names[name_list]):
                out.append(_Channel(_path(*prefix, nm), group, None, j, f"{prefix[-1]} {nm}"))
        elif kind == "dict":
            for nm in names[group]:
                out.append(_Channel(_path(*prefix, nm), group, nm, None, f"{prefix[-1]} {nm}"))
        elif kind == "observer_dict":
            for key in names[group]:
                obs, nm = _split_key(group, key)
                out.append(_Channel(_path(*prefix, obs, nm), group, key, None, f"{obs} {nm}"))
        else:  # observer_matrix
            for obs in names[group]:
                for j, nm in enumerate(names[name_list]):
                    out.append(
                        _Channel(_path(*prefix, obs, nm), group, obs, j, f"{obs} {nm}")
                    )
    paths = [c.path for c in out]
    if len(set(paths)) != len(paths):
        dup = sorted({p for p in paths if paths.count(p) > 1})
        raise ConfigError(f"record: channel names collide on entity path(s) {dup}")
    return out


def _values(result: SimResult, ch: _Channel) -> np.ndarray:
    src = getattr(result, ch.group)
    a = src[ch.key] if ch.key is not None else src
    if ch.column is not None:
        a = a[:, ch.column]
    a = np.asarray(a)
    if a.shape != (result.n,):
        raise ConfigError(
            f"record: {ch.group}[{ch.key if ch.key is not None else ch.column}] has shape "
            f"{a.shape}; expected ({result.n},)"
        )
    return np.ascontiguousarray(a, dtype=np.float64)


# Fixed colours (rerun's default is a hash of the entity path, so a truth and its estimate
# could share one): the truth dark, each observer its own (in the run's observer order),
# commanded and applied, clean and measured, thresholds and alarms distinct.
TRUTH = (25, 25, 25)
OBSERVER_COLOURS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75),
                    (227, 119, 194), (23, 190, 207), (188, 189, 34))
MEASURED = (23, 190, 207)
COMMANDED = (31, 119, 180)
APPLIED = (214, 39, 40)
THRESHOLD = (214, 39, 40)
ALARM = (214, 39, 40)
EPISODE = (127, 127, 127)
CONTROLLER = (148, 103, 189)
THRESHOLDS = "thresholds"  # /thresholds/<observer>/<residual>: each detection threshold as a series


def observer_order(channels: dict) -> list[str]:
    """The run's observers in the order they first appear in its channels (group -> names, as
    in a recording's meta): the scenario's order, which gives each its colour."""
    keys = [*channels.get("state_est", []),
            *(k.partition("/")[0] for g in ("faults_est", "disturbances_est", "outputs_est", "residuals")
              for k in channels.get(g, []))]
    return list(dict.fromkeys(keys))


def observer_colour(observers: list[str], observer: str) -> tuple[int, int, int]:
    """An observer's colour everywhere (recordings, run figures, sweep reports)."""
    return OBSERVER_COLOURS[observers.index(observer) % len(OBSERVER_COLOURS)]


def _colour(ch: _Channel, observers: list[str]) -> tuple[int, int, int]:
    g = ch.group
    if g in ("state", "faults_true", "disturbances_true", "y_clean"):
        return TRUTH
    if g in ("state_est", "faults_est", "disturbances_est", "outputs_est", "residuals"):
        return observer_colour(observers, ch.key.partition("/")[0])
    return {"y_meas": MEASURED, "u_cmd": COMMANDED, "u_applied": APPLIED, "faults_active": EPISODE,
            "alarms": ALARM}.get(g, CONTROLLER)


def _thresholds(meta: dict) -> dict[str, float]:
    """residual key -> its detection threshold (the residuals the run has)."""
    residuals = set(meta["channels"].get("residuals", []))
    return {d["residual"]: float(d["threshold"]) for d in meta["metrics_config"].get("detection", [])
            if d["residual"] in residuals}


def _threshold_path(key: str) -> str:
    observer, _, name = key.partition("/")
    return _path(THRESHOLDS, observer, name)


STATUS_ENTITY = "/status"
ENVELOPE = "envelope"  # /envelope/<group>/<name>/low|high: the bound a stopped run's channel left
_STOP_GROUPS = {"state": ("state", ("plant", "state"), "state_names"),
                "output": ("y_clean", ("sensors", "clean"), "output_names"),
                "input": ("u_applied", ("control", "applied"), "input_names")}


def _stop_path(meta: dict) -> str | None:
    """The entity of the channel a stopped run left its envelope on ("output pitch": the clean
    sensor), or None."""
    group, _, name = ((meta.get("stop") or {}).get("channel") or "").partition(" ")
    if group not in _STOP_GROUPS or name not in meta.get(_STOP_GROUPS[group][2], []):
        return None
    return _path(*_STOP_GROUPS[group][1], name)


def _envelope_bound(meta: dict, group: str, name: str):
    """[low, high] of a state or output in the run's envelope (for its plant kind), or None."""
    if group not in ("state", "output"):
        return None
    value = meta.get("envelope", {}).get(f"{group}s", {}).get(name)
    value = value.get(meta["plant"]) if isinstance(value, dict) else value
    return None if value is None else [(-math.inf if value[0] is None else value[0]),
                                       (math.inf if value[1] is None else value[1])]


def _envelope_path(group: str, name: str, side: str) -> str:
    return _path(ENVELOPE, group, name, side)


def _blueprint(channels: list[_Channel], meta: dict, active_tab: str | None = None) -> rrb.Blueprint:
    by_group: dict[str, list[_Channel]] = {}
    for ch in channels:
        by_group.setdefault(ch.group, []).append(ch)
    units = meta.get("units", {})
    kinds = meta.get("fault_kinds", {})
    noise = {name for name, kind in kinds.items() if kind.endswith(" noise")}

    def unit(group, name):
        u = units.get(group, {}).get(name, "")
        return f" [{u}]" if u else ""

    def paths(group, pred):
        return [c.path for c in by_group.get(group, []) if pred(c)]

    def name_of(c):
        return c.key.partition("/")[2] if c.group in ("faults_est", "disturbances_est") else c.key

    def pair_view(true_group, est_group, nm, unit_group):
        return rrb.TimeSeriesView(
            name=f"{nm}{unit(unit_group, nm)}", origin="/",
            contents=paths(true_group, lambda c: c.key == nm) + paths(est_group, lambda c: name_of(c) == nm))

    def pair_names(true_group, est_group):
        return [nm for nm in dict.fromkeys([c.key for c in by_group.get(true_group, [])]
                                           + [name_of(c) for c in by_group.get(est_group, [])])
                if nm not in noise]

    thresholds = _thresholds(meta)
    targets = {d["residual"]: d["fault"] for d in meta["metrics_config"].get("detection", [])}

    def residual_view(key):
        contents = [_path("residuals", *key.split("/", 1))]
        if key in thresholds:
            contents.append(_threshold_path(key))
        name = f"{key}{unit('estimate', key)}" + (" and threshold" if key in thresholds else "")
        return rrb.TimeSeriesView(name=name, origin="/",
                                  contents=contents)

    def alarm_view(key):
        contents = paths("alarms", lambda a: a.key == key)
        fault = targets.get(key)
        contents += paths("faults_active", lambda a: a.key == fault)
        return rrb.TimeSeriesView(name=f"{key}: alarm, {fault} episode (0/1)" if fault else f"{key}: alarm (0/1)",
                                  origin="/", contents=contents)

    tabs = []
    # a run that lost control or diverged opens on how it ended: the message, and the channel
    # that left the envelope against its bounds
    if meta.get("status", "ok") != "ok":
        views = [rrb.TextDocumentView(origin=STATUS_ENTITY, name=f"status: {meta['status'].replace('_', ' ')}")]
        stop_path = _stop_path(meta)
        if stop_path is not None:
            group, name = (meta.get("stop") or {}).get("channel", " ").split(" ", 1)
            views.append(rrb.TimeSeriesView(
                name=f"{name}{unit(group, name)} and its envelope", origin="/",
                contents=[stop_path, *(_envelope_path(group, name, side) for side, value in
                                       zip(("low", "high"), _envelope_bound(meta, group, name) or ())
                                       if math.isfinite(value))]))
        tabs.append(rrb.Grid(*views, grid_columns=len(views), name="status"))
    # the summary next: per detected fault, its truth and estimates, the residual against its
    # threshold, the alarm against the fault's episodes
    summary = []
    for key, fault in targets.items():
        if key not in thresholds:
            continue
        summary += [pair_view("faults_true", "faults_est", fault, "fault"), residual_view(key), alarm_view(key)]
    if summary:
        tabs.append(rrb.Grid(*summary, grid_columns=3, name="summary"))
    fault_views = [pair_view("faults_true", "faults_est", nm, "fault")
                   for nm in pair_names("faults_true", "faults_est")]
    if fault_views:
        tabs.append(rrb.Grid(*fault_views, name="faults"))
    res_views = []
    for c in by_group.get("residuals", []):
        res_views.append(residual_view(c.key))
        if c.key in targets or paths("alarms", lambda a: a.key == c.key):
            res_views.append(alarm_view(c.key))
    if res_views:
        tabs.append(rrb.Grid(*res_views, grid_columns=2, name="residuals"))
    state_views = [
        rrb.TimeSeriesView(name=f"{nm}{unit('state', nm)}", origin="/",
                           contents=paths("state", lambda c: c.column == j)
                           + paths("state_est", lambda c: c.column == j))
        for j, nm in enumerate(meta["state_names"])
    ]
    if state_views:
        tabs.append(rrb.Grid(*state_views, name="states"))
    dist_views = [pair_view("disturbances_true", "disturbances_est", nm, "disturbance")
                  for nm in pair_names("disturbances_true", "disturbances_est")]
    if dist_views:
        tabs.append(rrb.Grid(*dist_views, name="disturbances"))
    for title, names_key, g1, g2, unit_group in (
        ("sensors", "output_names", "y_clean", "y_meas", "output"),
        ("control", "input_names", "u_cmd", "u_applied", "input"),
    ):
        views = [
            rrb.TimeSeriesView(name=f"{nm}{unit(unit_group, nm)}", origin="/",
                               contents=paths(g1, lambda c: c.column == j)
                               + paths(g2, lambda c: c.column == j))
            for j, nm in enumerate(meta[names_key])
        ]
        if views:
            if title == "sensors":  # measurement noise is the sensors' own, not a fault
                views += [rrb.TimeSeriesView(name=f"{nm} (sensor noise){unit('fault', nm)}", origin="/",
                                             contents=paths("faults_true", lambda c, nm=nm: c.key == nm))
                          for nm in sorted(noise) if paths("faults_true", lambda c, nm=nm: c.key == nm)]
            if title == "control":  # the controller's own signals (e.g. a sliding variable)
                views += [rrb.TimeSeriesView(name=c.key, origin="/", contents=[c.path])
                          for c in by_group.get("controller_signals", [])]
            tabs.append(rrb.Grid(*views, name=title))
    if not tabs:
        return rrb.Blueprint(rrb.TextDocumentView(origin=META_ENTITY, name="meta"))
    names = [t.name for t in tabs]
    if active_tab is not None and active_tab not in names:
        raise ConfigError(f"tab {active_tab!r}; this recording's tabs: {', '.join(names)}")
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=None if active_tab is None else names.index(active_tab)),
                         rrb.TimePanel(timeline=SIM_TIME))


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _temp_for(path: Path) -> Path:
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    # mkstemp makes the file private (0600); results are for sharing: honour the umask
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(name, 0o666 & ~umask)
    return Path(name)


def _write_rrd_raw(result: SimResult, path: Path, stem: str) -> None:
    meta = run_meta(result)
    meta_text = _meta_json(meta)
    channels = _channels(meta)
    blueprint = _blueprint(channels, meta)
    # One explicit recording id per file: rerun's default id is shared by every
    # recording of the process, which would merge runs written by one `bench`.
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4()))
    if not rec.is_enabled():
        raise MjfaultError(
            "record: rerun logging is disabled (environment variable RERUN set to off?); "
            "cannot write the .rrd"
        )
    steps = np.arange(result.n, dtype=np.int64)
    index = [rr.TimeColumn(STEP, sequence=steps),
             rr.TimeColumn(SIM_TIME, duration=np.asarray(result.t, dtype=np.float64))]
    # The context manager finalises the file sink (footer, close) on exit, also
    # when an exception leaves the block.
    with rec:
        rec.save(path, default_blueprint=blueprint)
        rec.send_recording_name(stem)
        rec.log(META_ENTITY, rr.TextDocument(meta_text, media_type=rr.MediaType.TEXT),
                static=True)
        observers = observer_order(meta["channels"])
        for ch in channels:
            step_mode = ch.group in _BOOL_GROUPS
            # 0/1 series keep their maximum when zoomed out (an alarm never renders as 0.5)
            rec.log(ch.path, rr.SeriesLines(
                names=ch.label, colors=[_colour(ch, observers)],
                aggregation_policy="Max" if step_mode else None,
                interpolation_mode="StepAfter" if step_mode else None), static=True)
            rec.send_columns(ch.path, indexes=index,
                             columns=rr.Scalars.columns(scalars=_values(result, ch)))
        if meta.get("status", "ok") != "ok":
            rec.log(STATUS_ENTITY, rr.TextDocument(
                f"**{meta['status'].replace('_', ' ')}**\n\n{meta.get('status_message', '')}",
                media_type=rr.MediaType.MARKDOWN), static=True)
            group, _, name = ((meta.get("stop") or {}).get("channel") or "").partition(" ")
            bound = _envelope_bound(meta, group, name)
            for side, value in zip(("low", "high"), bound or ()):
                if math.isfinite(value):
                    entity = _envelope_path(group, name, side)
                    rec.log(entity, rr.SeriesLines(names=f"envelope {side}", colors=[THRESHOLD], widths=[1.0]),
                            static=True)
                    rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=np.full(result.n, value)))
        for key, value in _thresholds(meta).items():
            entity = _threshold_path(key)
            rec.log(entity, rr.SeriesLines(names=f"threshold {key}", colors=[THRESHOLD], widths=[1.0]),
                    static=True)
            rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=np.full(result.n, value)))
    rec.disconnect()
    _fsync(path)


def _npz_arrays(result: SimResult) -> dict[str, np.ndarray]:
    meta = run_meta(result)
    out: dict[str, np.ndarray] = {
        "meta": np.array(_meta_json(meta)),
        "t": np.asarray(result.t, dtype=np.float64),
        "state_names": np.array(list(result.state_names), dtype=str),
        "output_names": np.array(list(result.output_names), dtype=str),
        "input_names": np.array(list(result.input_names), dtype=str),
    }
    for group, _, kind, _ in _GROUPS:
        src = getattr(result, group)
        if kind == "matrix":
            out[group] = np.asarray(src)
        else:
            for key, a in src.items():
                out[f"{group}/{key}"] = np.asarray(a, dtype=bool if group in _BOOL_GROUPS else None)
    for key, a in out.items():
        if a.dtype.kind == "O":
            raise ConfigError(f"record: array {key!r} has dtype object; expected numbers or bool")
    return out


def _write_npz_raw(result: SimResult, path: Path) -> None:
    arrays = _npz_arrays(result)
    # A file object, not a name: np.savez appends ".npz" to names not ending in it.
    with open(path, "wb") as f:
        np.savez(f, **arrays)
        f.flush()
        os.fsync(f.fileno())


def _write_json_raw(doc: Any, path: Path) -> None:
    try:
        text = json.dumps(doc, indent=2, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"record: metrics document is not strict JSON ({exc}); NaN/Inf must be None"
        ) from exc
    with open(path, "w", encoding="utf-8") as f:
        f.write(text + "\n")
        f.flush()
        os.fsync(f.fileno())


def _atomic(path: Path, writer: Callable[[Path], None]) -> Path:
    path = Path(path)
    tmp = _temp_for(path)
    try:
        writer(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def write_rrd(result: SimResult, path: str | os.PathLike, stem: str | None = None) -> Path:
    """Write the .rrd of ``result`` atomically; recording name ``stem`` (default: file stem)."""
    path = Path(path)
    return _atomic(path, lambda p: _write_rrd_raw(result, p, stem or path.stem))


def write_npz(result: SimResult, path: str | os.PathLike) -> Path:
    """Write every array of ``result`` to ``path`` (.npz, no pickles) atomically."""
    return _atomic(Path(path), lambda p: _write_npz_raw(result, p))


def write_json(metrics_doc: Any, path: str | os.PathLike) -> Path:
    """Write ``metrics_doc`` as strict JSON (indent 2, no NaN) atomically."""
    return _atomic(Path(path), lambda p: _write_json_raw(metrics_doc, p))


def _journal(out_dir: Path, stem: str) -> Path:
    return out_dir / f".{stem}.commit"


def recover(out_dir: str | os.PathLike, stem: str) -> bool:
    """Finish or undo an interrupted :func:`write_run` of ``stem`` in ``out_dir``.

    A commit journal means the new set was complete on disk when the writer was killed:
    its remaining renames are done (roll forward). Without one, any temporary file of
    ``stem`` is a set that never got that far and is removed: the old set stands.
    Returns True if a commit was completed.
    """
    out_dir = Path(out_dir)
    journal = _journal(out_dir, stem)
    completed = False
    if journal.exists():
        try:
            moves = json.loads(journal.read_text())["moves"]
            for tmp, final in moves:
                if "/" in tmp or "/" in final or not tmp.startswith(f".{stem}."):
                    raise ValueError(f"journal entry {tmp!r} -> {final!r}")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ConfigError(f"{journal}: a damaged commit journal ({exc}); remove it and rerun") from None
        for tmp, final in moves:
            if (out_dir / tmp).exists():
                os.replace(out_dir / tmp, out_dir / final)
        journal.unlink()
        completed = True
    # exactly this stem's temporaries: _temp_for(X) is ".{X.name}.*.tmp" (the journal's, "..")
    for final in [f"{stem}.{ext}" for ext in ("rrd", "npz", "json")] + [journal.name]:
        for stale in out_dir.glob(f".{glob.escape(final)}.*.tmp"):
            stale.unlink(missing_ok=True)
    return completed


def recover_for(path: str | os.PathLike) -> None:
    """Before reading one file of a run: complete an interrupted commit of its set."""
    path = Path(path)
    stem = path.name.rsplit(".", 1)[0]
    if _journal(path.parent, stem).exists():
        try:
            recover(path.parent, stem)
        except OSError as exc:
            raise ConfigError(f"{path}: its set was being written when the writer stopped and "
                              f"cannot be completed here ({exc.strerror or exc})") from None


def write_run(result: SimResult, metrics: dict, out_dir: str | os.PathLike,
              stem: str) -> dict[str, Path]:
    """Write ``<stem>.rrd``, ``<stem>.npz`` and ``<stem>.json`` into ``out_dir`` as one set.

    ``metrics`` is the JSON document written as is (the caller decides what
    identification goes with the metrics; ``result.run_id`` goes into all three).

    The three are written to temporaries; a commit journal naming the renames is then
    written atomically, the temporaries are renamed and the journal removed. A kill
    before the journal leaves the old set (its temporaries are removed by the next
    :func:`recover`); a kill after it is completed by the next :func:`recover`, which
    this function, ``inspect`` and ``plot`` run first. So the folder always holds one
    whole set, never a mix. Returns ``{"rrd": path, "npz": path, "json": path}``.
    """
    if not isinstance(stem, str) or not stem or stem in (".", "..") or any(
        c in stem for c in "/\\\0"
    ):
        raise ConfigError(f"record: stem {stem!r} is not a file name (no '/', '\\', empty)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    recover(out_dir, stem)
    finals = {ext: out_dir / f"{stem}.{ext}" for ext in ("rrd", "npz", "json")}
    writers = {
        "rrd": lambda p: _write_rrd_raw(result, p, stem),
        "npz": lambda p: _write_npz_raw(result, p),
        "json": lambda p: _write_json_raw(metrics, p),
    }
    temps: dict[str, Path] = {}
    journal = _journal(out_dir, stem)
    try:
        for ext, final in finals.items():
            temps[ext] = _temp_for(final)
            writers[ext](temps[ext])
        moves = [[temps[ext].name, final.name] for ext, final in finals.items()]
        pending = _temp_for(journal)
        pending.write_text(json.dumps({"run_id": result.run_id, "moves": moves}))
        os.replace(pending, journal)  # the commit point
    except BaseException:
        for tmp in temps.values():
            tmp.unlink(missing_ok=True)
        raise
    for ext, final in finals.items():
        os.replace(temps[ext], final)
    journal.unlink()
    return finals


# ---------------------------------------------------------------- reading


def _result_from(meta: dict, t: np.ndarray, arrays: dict[str, Any]) -> SimResult:
    return SimResult(
        scenario=meta["scenario"], plant=meta["plant"], seed=int(meta["seed"]),
        physics_dt=float(meta["physics_dt"]), control_dt=float(meta["control_dt"]), t=t,
        state_names=tuple(meta["state_names"]), state=arrays["state"],
        output_names=tuple(meta["output_names"]), y_clean=arrays["y_clean"],
        y_meas=arrays["y_meas"], input_names=tuple(meta["input_names"]),
        u_cmd=arrays["u_cmd"], u_applied=arrays["u_applied"],
        faults_true=arrays["faults_true"], faults_active=arrays["faults_active"],
        disturbances_true=arrays["disturbances_true"], faults_est=arrays["faults_est"],
        disturbances_est=arrays["disturbances_est"], state_est=arrays["state_est"],
        residuals=arrays["residuals"], alarms=arrays["alarms"],
        controller_signals=arrays.get("controller_signals", {}),
        outputs_est=arrays.get("outputs_est", {}),
        physics_steps=int(meta["physics_steps"]), control_steps=int(meta["control_steps"]),
        wall_time_s=float(meta["wall_time_s"]), status=meta["status"],
        status_message=meta.get("status_message", ""), stop=meta.get("stop"),
        metrics_config=meta["metrics_config"], envelope=meta.get("envelope", {}), run_id=meta.get("run_id", ""),
        units=meta.get("units", {}), fault_kinds=meta.get("fault_kinds", {}),
    )


def _meta_error(source: Path, key: str, value: Any, allowed: str) -> ConfigError:
    shown = repr(value)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    return ConfigError(f"{source}: meta key {key!r} = {shown}; allowed: {allowed}")


def _meta_names(meta: dict, key: str, source: Path, value=None) -> list[str]:
    value = meta.get(key) if value is None else value
    if (not isinstance(value, list) or len(value) > MAX_CHANNELS
            or not all(isinstance(v, str) and 0 < len(v) <= MAX_NAME_LENGTH for v in value)
            or len(set(value)) != len(value)):
        raise _meta_error(source, key, value, f"a list of at most {MAX_CHANNELS} distinct names")
    return value


def _check_meta(meta: Any, source: Path) -> dict:
    """Every key of a recording's run description, with its type and range."""
    if not isinstance(meta, dict) or meta.get("format") != "mjfault-run":
        raise ConfigError(f"{source}: /meta is not an mjfault run description")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ConfigError(
            f"{source}: format_version = {meta.get('format_version')!r}; this mjfault "
            f"reads version {FORMAT_VERSION}"
        )
    for key in ("scenario", "plant", "status"):
        if not isinstance(meta.get(key), str) or len(meta[key]) > 10_000:
            raise _meta_error(source, key, meta.get(key), "a string")
    if not isinstance(meta.get("status_message", ""), str) or len(meta.get("status_message", "")) > 10_000:
        raise _meta_error(source, "status_message", meta.get("status_message"), "a string")
    stop = meta.get("stop")
    if stop is not None and not (isinstance(stop, dict) and set(stop) == {"time_s", "channel"}
                                 and isinstance(stop["channel"], str) and len(stop["channel"]) <= 1000
                                 and isinstance(stop["time_s"], (int, float)) and not isinstance(stop["time_s"], bool)
                                 and math.isfinite(stop["time_s"])):
        raise _meta_error(source, "stop", stop, "null or a table {time_s = finite number, channel = string}")
    for key, lo, hi in (("n", 0, MAX_RECORDED_STEPS), ("seed", 0, MAX_SEED),
                        ("physics_steps", 0, 10**12), ("control_steps", 0, MAX_RECORDED_STEPS)):
        v = meta.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise _meta_error(source, key, v, f"an integer in [{lo}, {hi}]")
    for key in ("physics_dt", "control_dt"):
        v = meta.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise _meta_error(source, key, v, "a finite number > 0 [s]")
    v = meta.get("wall_time_s")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _meta_error(source, "wall_time_s", v, "a finite number [s]")
    if not isinstance(meta.get("metrics_config"), dict):
        raise _meta_error(source, "metrics_config", meta.get("metrics_config"), "a table")
    validate_metrics_config(meta["metrics_config"], f"{source}: meta key 'metrics_config'")
    if meta.get("envelope"):  # (recordings before it have none)
        from mjfault.envelope import validate_envelope

        meta["envelope"] = validate_envelope(meta["envelope"], f"{source}: meta key")
    if not isinstance(meta.get("run_id", ""), str) or len(meta.get("run_id", "")) > 100:
        raise _meta_error(source, "run_id", meta.get("run_id"), "a string")
    for key in ("state_names", "output_names", "input_names"):
        _meta_names(meta, key, source)
    units = meta.get("units", {})
    if (not isinstance(units, dict) or len(units) > 16
            or not all(isinstance(g, str) and isinstance(table, dict) and len(table) <= MAX_CHANNELS
                       and all(isinstance(k, str) and isinstance(v, str) and len(k) <= MAX_NAME_LENGTH
                               and len(v) <= 200 for k, v in table.items())
                       for g, table in units.items())):
        raise _meta_error(source, "units", units, f"tables of at most {MAX_CHANNELS} name -> unit strings")
    kinds = meta.get("fault_kinds", {})
    if (not isinstance(kinds, dict) or len(kinds) > MAX_CHANNELS
            or not all(isinstance(k, str) and isinstance(v, str) and len(k) <= MAX_NAME_LENGTH and len(v) <= 100
                       for k, v in kinds.items())):
        raise _meta_error(source, "fault_kinds", kinds, f"a table of at most {MAX_CHANNELS} name -> kind strings")
    channels = meta.get("channels")
    if not isinstance(channels, dict) or set(channels) - set(_DICT_GROUPS):
        raise _meta_error(source, "channels", channels, f"a table of {', '.join(_DICT_GROUPS)}")
    # groups added within version 1 (controller signals, output estimates): absent = none
    for group in _DICT_GROUPS:
        channels.setdefault(group, [])
        _meta_names(meta, f"channels.{group}", source, channels[group])
    for group, _, kind, _ in _GROUPS:
        if kind in ("observer_dict", "observer_matrix"):
            for key in channels[group]:
                observer, sep, name = key.partition("/")
                if kind == "observer_dict" and not (sep and observer and name):
                    raise _meta_error(source, f"channels.{group}", key, "'<observer>/<name>' keys")
    return meta


def _unreadable(path, exc: BaseException) -> str:
    """One line for a file that made a library raise: the type and the first line of it."""
    detail = (str(exc).splitlines() or [""])[0][:200]
    return f"{path}: not a readable mjfault file ({type(exc).__name__}{': ' + detail if detail else ''})"


def _untrusted(reader):
    """Wrap a reader of an untrusted file: every failure is one ConfigError naming the file."""
    import functools

    @functools.wraps(reader)
    def read(path):
        path = Path(path)
        try:
            return reader(path)
        except ConfigError as exc:
            if str(path) in str(exc):
                raise
            raise ConfigError(f"{path}: {exc}") from None
        except RecursionError:
            raise ConfigError(f"{path}: nested too deeply to be an mjfault file") from None
        except MemoryError:
            raise ConfigError(f"{path}: declares more data than fits in memory") from None
        except Exception as exc:  # whatever a damaged or forged file makes a library raise
            raise ConfigError(_unreadable(path, exc)) from None

    return read


def _npz_array(z, key: str, shape: tuple, path: Path, dtype=None) -> np.ndarray:
    """One member of a run's .npz, checked against the shape its meta declares."""
    if key not in z.files:
        raise ConfigError(f"{path}: member {key!r} is missing")
    try:
        a = z[key]
    except Exception as exc:  # zlib / zipfile / format errors of a damaged member
        raise ConfigError(f"{path}: member {key!r} is damaged ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    if a.dtype == object or a.shape != shape or (dtype is not None and a.dtype.kind not in dtype):
        raise ConfigError(f"{path}: member {key!r} has shape {a.shape} and dtype {a.dtype}; "
                          f"its meta says {shape} of {'/'.join(dtype or 'numbers')}")
    return a


@_untrusted
def read_npz(path: str | os.PathLike) -> SimResult:
    """Read a .npz written by :func:`write_npz` back into a SimResult (exact arrays).

    The file is untrusted: its meta is checked key by key (:func:`_check_meta`) and every
    array against the shape the meta declares; any failure is one ConfigError naming the
    file and what is wrong with it.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such file")
    if not zipfile.is_zipfile(path):
        raise ConfigError(f"{path}: not an mjfault .npz (written by `mjfault run`)")
    try:
        z = np.load(path, allow_pickle=False)
    except Exception as exc:
        raise ConfigError(f"{path}: not a readable .npz ({type(exc).__name__})") from None
    with z:
        if "meta" not in z.files:
            raise ConfigError(f"{path}: no 'meta' entry; not an mjfault .npz")
        raw = _npz_array(z, "meta", (), path, dtype="U")
        try:
            meta = json.loads(str(raw[()]))
        except ValueError as exc:
            raise ConfigError(f"{path}: member 'meta' is not JSON ({exc})") from None
        meta = _check_meta(meta, path)
        n = meta["n"]
        names = {**meta, **meta["channels"]}
        arrays: dict[str, Any] = {}
        for group, _, kind, name_list in _GROUPS:
            bools = "b" if group in _BOOL_GROUPS else "fiu"
            if kind == "matrix":
                arrays[group] = _npz_array(z, group, (n, len(names[name_list])), path, "fiu")
            elif kind == "observer_matrix":
                arrays[group] = {key: _npz_array(z, f"{group}/{key}", (n, len(meta["state_names"])),
                                                 path, "fiu") for key in names[group]}
            else:
                arrays[group] = {key: _npz_array(z, f"{group}/{key}", (n,), path, bools + "fiu")
                                 for key in names[group]}
        t = _npz_array(z, "t", (n,), path, "f")
    return _result_from(meta, t, arrays)


@dataclass
class RecordedRun:
    """What :func:`read_rrd` found in a .rrd.

    ``series`` maps each scalar entity path to its (n,) float64 values indexed
    by ``step`` (NaN where the entity has no sample); ``result`` is the run
    rebuilt as a SimResult with ``t[k] = k * control_dt``, 0/1 channels as bool.
    Every array field of SimResult (``t``, ``state``, ``faults_est``, ...) is
    also readable directly on this object.
    """

    path: Path
    application_id: str
    recording_id: str
    recording_name: str | None
    has_blueprint: bool
    meta: dict
    entity_paths: list[str]
    sample_counts: dict[str, int]
    time_range: dict[str, tuple[float, float] | None]
    series: dict[str, np.ndarray] = field(repr=False)
    result: SimResult = field(repr=False)

    def metrics(self) -> dict:
        """The run's metrics recomputed from the recording alone."""
        r = self.result
        try:
            return self._metrics(r)
        except ConfigError as exc:
            raise ConfigError(f"{self.path}: the recorded metrics configuration: {exc}") from None

    def _metrics(self, r) -> dict:
        return compute_metrics(
            r.t, r.faults_true, r.faults_active, r.faults_est, r.residuals, r.alarms,
            self.meta["metrics_config"], state=r.state, state_est=r.state_est,
            state_names=r.state_names, disturbances_true=r.disturbances_true,
            disturbances_est=r.disturbances_est, outputs_est=r.outputs_est, y_clean=r.y_clean,
            output_names=r.output_names,
        )


_RESULT_FIELDS = (
    "t", "state_names", "state", "output_names", "y_clean", "y_meas", "input_names", "u_cmd",
    "u_applied", "faults_true", "faults_active", "disturbances_true", "faults_est",
    "disturbances_est", "state_est", "residuals", "alarms", "controller_signals", "outputs_est",
)
for _name in _RESULT_FIELDS:
    setattr(RecordedRun, _name, property(lambda self, _n=_name: getattr(self.result, _n)))
del _name


def _iter_chunks(path: Path):
    try:
        reader = rr.chunk.RrdReader(path)
        recordings = reader.recordings()
    except RuntimeError as exc:  # rerun reports undecodable files as RuntimeError
        raise ConfigError(f"{path}: not a readable .rrd file ({exc})") from exc
    recs = [s for s in recordings if s.application_id == APPLICATION_ID]
    if len(recs) != 1:
        found = [s.application_id for s in recordings]
        raise ConfigError(
            f"{path}: expected one recording of application {APPLICATION_ID!r}; found {found}"
        )
    return reader, recs[0], reader.stream(store=recs[0])


def _column(rb, name: str):
    i = rb.schema.get_field_index(name)
    return None if i < 0 else rb.column(i)


def _one_per_row(col, what: str) -> np.ndarray:
    """Values of a list<...> column holding exactly one value a row."""
    offsets = col.offsets.to_numpy()
    if np.any(np.diff(offsets) != 1) or col.null_count:
        raise ConfigError(f"{what}: expected one value per row")
    return col.flatten().to_numpy(zero_copy_only=False)


def _decode(path: Path) -> dict:
    """Everything read_rrd takes from a recording, as plain values: what rerun decodes."""
    reader, store, stream = _iter_chunks(path)
    meta_text = None
    name = None
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    ranges: dict[str, list[float]] = {}
    entities: set[str] = set()
    for chunk in stream:
        ep = chunk.entity_path
        if ep.startswith("/__"):
            rb = chunk.to_record_batch()
            col = _column(rb, "RecordingInfo:name")
            if col is not None:
                name = col.flatten()[0].as_py()
            continue
        entities.add(ep)
        if chunk.is_static:
            if ep == META_ENTITY:
                col = _column(chunk.to_record_batch(), _TEXT)
                if col is not None:
                    meta_text = col.flatten()[-1].as_py()
            continue
        rb = chunk.to_record_batch()
        col = _column(rb, _SCALARS)
        steps = _column(rb, STEP)
        if col is None or steps is None:
            continue
        values = _one_per_row(col, f"{path}: {ep} {_SCALARS}")
        k = steps.to_numpy(zero_copy_only=False).astype(np.int64)
        parts.setdefault(ep, []).append((k, values.astype(np.float64)))
        sim = _column(rb, SIM_TIME)
        for tl, arr in ((STEP, k.astype(float)),
                        (SIM_TIME, None if sim is None else
                         sim.cast("int64").to_numpy(zero_copy_only=False) * 1e-9)):
            if arr is not None and arr.size:
                lo_hi = ranges.setdefault(tl, [math.inf, -math.inf])
                lo_hi[0] = min(lo_hi[0], float(arr.min()))
                lo_hi[1] = max(lo_hi[1], float(arr.max()))
    return {"application_id": store.application_id, "recording_id": store.recording_id,
            "name": name, "has_blueprint": bool(reader.blueprints()), "meta_text": meta_text,
            "parts": parts, "ranges": ranges, "entities": sorted(entities)}


def _pack(decoded: dict, out: str) -> dict:
    """The worker's reply: a JSON header, the samples of every entity in an .npz."""
    series = sorted(decoded["parts"])
    arrays = {}
    for i, ep in enumerate(series):
        chunks = decoded["parts"][ep]
        arrays[f"k{i}"] = np.concatenate([k for k, _ in chunks])
        arrays[f"v{i}"] = np.concatenate([v for _, v in chunks])
    with open(out, "wb") as f:
        np.savez(f, **arrays)
    header = {k: v for k, v in decoded.items() if k != "parts"}
    return {"status": "ok", **header, "series": series}


def _unpack(reply: dict, out: str) -> dict:
    with np.load(out, allow_pickle=False) as z:
        parts = {ep: [(z[f"k{i}"], z[f"v{i}"])] for i, ep in enumerate(reply["series"])}
    return {**{k: v for k, v in reply.items() if k not in ("status", "series")}, "parts": parts}


def _serve() -> None:
    """``python -m mjfault.record --decode-worker``: decode the .rrd files named on stdin,
    one JSON request a line, one JSON reply a line (the protocol has stdout to itself)."""
    replies = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # whatever else prints goes to the log, not into the protocol
    for line in sys.stdin:
        request = json.loads(line)
        try:
            reply = _pack(_decode(Path(request["path"])), request["out"])
        except ConfigError as exc:
            reply = {"status": "error", "message": str(exc)}
        except BaseException as exc:  # noqa: BLE001 - reported by the parent as one line
            reply = {"status": "error", "message": _unreadable(request["path"], exc)}
        replies.write(json.dumps(reply) + "\n")
        replies.flush()


class _Decoder:
    """The .rrd decoder of :func:`read_rrd`: rerun's reader in a worker process of its own.

    rerun 0.41 aborts the whole process on some damaged files (a Rust panic in arrow-ipc,
    "the offset of the new Buffer cannot exceed the existing length", built with
    panic = abort) instead of raising; in the worker, that costs the worker, which is
    reported as one line naming the file and started afresh for the next file. A plain
    subprocess (not multiprocessing): nothing of the caller's ``__main__`` is run again,
    nothing is forked from a process whose rerun threads could hold a lock, and no pickle
    crosses (JSON and an .npz). The worker ends when this process closes its stdin or dies.
    """

    def __init__(self):
        import atexit
        import threading

        self._proc = None
        self._lock = threading.Lock()
        atexit.register(self._stop)

    def _start(self) -> None:
        import subprocess

        import mjfault

        env = dict(os.environ)
        root = str(Path(mjfault.__file__).resolve().parents[1])
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        self._log = tempfile.TemporaryFile()
        self._proc = subprocess.Popen([sys.executable, "-m", "mjfault.record", "--decode-worker"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._log,
                                      env=env)

    def _close(self, log: bool = True) -> None:
        """Let the worker go: its pipes (the worker's loop ends on EOF) and, unless the caller
        still reads it, its log. Left open, they reach the garbage collector, which warns."""
        for pipe in (self._proc.stdin, self._proc.stdout):
            with contextlib.suppress(OSError):  # (unflushed bytes to a dead worker)
                pipe.close()
        self._proc.wait(timeout=10)
        if log:
            self._log.close()
        self._proc = None

    def _stop(self) -> None:
        if self._proc is not None:
            self._close()

    def _died(self, path: Path) -> ConfigError:
        proc = self._proc
        self._close(log=False)
        code = proc.returncode
        self._log.seek(self._mark)
        log = self._log.read().decode("utf-8", "replace").splitlines()
        self._log.close()
        reason = next((log[i + 1].strip() for i, ln in enumerate(log[:-1]) if "panicked at" in ln), "")
        return ConfigError(f"{path}: rerun's reader died on this file (exit code {code}"
                           f"{': ' + reason[:160] if reason else ''}); a damaged recording")

    def decode(self, path: Path) -> dict:
        with self._lock:
            if self._proc is not None and self._proc.poll() is not None:
                self._close()  # it died between two reads
            if self._proc is None:
                self._start()
            self._log.seek(0, os.SEEK_END)
            self._mark = self._log.tell()
            fd, out = tempfile.mkstemp(prefix="mjfault-rrd-", suffix=".npz")
            os.close(fd)
            try:
                try:
                    self._proc.stdin.write((json.dumps({"path": str(path), "out": out}) + "\n").encode())
                    self._proc.stdin.flush()
                    line = self._proc.stdout.readline()
                except (BrokenPipeError, OSError):
                    line = b""
                if not line:
                    raise self._died(path)
                reply = json.loads(line)
                if reply["status"] != "ok":
                    raise ConfigError(reply["message"])
                return _unpack(reply, out)
            finally:
                os.unlink(out)


_DECODER = _Decoder()


@_untrusted
def read_rrd(path: str | os.PathLike) -> RecordedRun:
    """Read a .rrd written by :func:`write_rrd` with rerun's own file reader.

    Reads the file directly (``rerun.chunk.RrdReader``, in a worker process: see
    :class:`_Decoder`): no viewer, no server, no network. The file is untrusted:
    the meta is checked key by key, and any failure is one ConfigError naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"read_rrd: {path} does not exist")
    decoded = _DECODER.decode(path)
    parts, ranges, entities, name = (decoded["parts"], decoded["ranges"], decoded["entities"],
                                     decoded["name"])
    meta = None
    if isinstance(decoded["meta_text"], str):
        try:
            meta = json.loads(decoded["meta_text"])
        except ValueError as exc:
            raise ConfigError(f"{path}: {META_ENTITY} is not JSON ({exc})") from None
    if meta is None:
        raise ConfigError(f"{path}: no {META_ENTITY} entity; not an mjfault recording")
    meta = _check_meta(meta, path)
    n = int(meta["n"])

    series: dict[str, np.ndarray] = {}
    counts: dict[str, int] = {}
    for ep, chunks in parts.items():
        a = np.full(n, np.nan)
        c = 0
        for k, v in chunks:
            if k.size and (k.min() < 0 or k.max() >= n):
                raise ConfigError(f"{path}: {ep} has steps outside 0..{n - 1}")
            a[k] = v
            c += k.size
        series[ep] = a
        counts[ep] = c

    # Rebuild the SimResult from the channel layout of /meta.
    names = {**meta, **meta["channels"]}
    arrays: dict[str, Any] = {}
    for group, _, kind, name_list in _GROUPS:
        if kind == "matrix":
            arrays[group] = np.full((n, len(names[name_list])), np.nan)
        elif kind == "observer_matrix":
            arrays[group] = {o: np.full((n, len(names[name_list])), np.nan)
                             for o in names[group]}
        else:
            arrays[group] = {}
    for ch in _channels(meta):
        v = series.get(ch.path)
        if v is None:
            v = np.full(n, np.nan)
        if ch.group in _BOOL_GROUPS:
            v = v > 0.5
        if ch.key is None:
            arrays[ch.group][:, ch.column] = v
        elif ch.column is None:
            arrays[ch.group][ch.key] = v
        else:
            arrays[ch.group][ch.key][:, ch.column] = v
    t = np.arange(n, dtype=np.float64) * float(meta["control_dt"])

    return RecordedRun(
        path=path, application_id=decoded["application_id"], recording_id=decoded["recording_id"],
        recording_name=name, has_blueprint=decoded["has_blueprint"], meta=meta,
        entity_paths=entities, sample_counts=counts,
        time_range={tl: (lo, hi) for tl, (lo, hi) in ranges.items()},
        series=series, result=_result_from(meta, t, arrays),
    )


# ---------------------------------------------------------------- the viewer


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@dataclass
class Viewer:
    """A rerun viewer started by :func:`view_recording`: ``url`` (the web viewer's, None for the
    native one), ``process``; :meth:`stop` ends it and everything it started."""

    process: Any
    url: str | None
    blueprint: Path | None = None

    def stop(self, timeout: float = 10.0) -> None:
        import signal
        import subprocess

        if self.process.poll() is None:
            for sig, wait in ((signal.SIGTERM, timeout), (signal.SIGKILL, timeout)):
                try:
                    os.killpg(self.process.pid, sig)  # the viewer's own process group
                except ProcessLookupError:
                    break
                try:
                    self.process.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if self.blueprint is not None:
            self.blueprint.unlink(missing_ok=True)


def view_recording(path: str | os.PathLike, *, web: bool | None = None, tab: str | None = None,
                   port: int | None = None, web_port: int | None = None) -> Viewer:
    """Open a recording in rerun's viewer: the native one where there is a display
    (``DISPLAY`` / ``WAYLAND_DISPLAY``), else (or with ``web=True``) the web viewer, its servers
    bound to 127.0.0.1. ``tab``: the blueprint's tab to open on (default ``summary``, the
    first). The recording is read and checked first (a bad file is one ConfigError)."""
    import subprocess

    path = Path(path)
    recover_for(path)
    run = read_rrd(path)
    if web is None:
        web = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    blueprint = None
    if tab is not None:
        opening = _blueprint(_channels(run.meta), run.meta, active_tab=tab)  # (a bad tab: before any file)
        fd, name = tempfile.mkstemp(prefix="mjfault-view-", suffix=".rbl")
        os.close(fd)
        blueprint = Path(name)
        opening.save(APPLICATION_ID, blueprint)
    command = [sys.executable, "-m", "rerun"]
    url = None
    if web:
        port, web_port = port or _free_port(), web_port or _free_port()
        command += ["--web-viewer", "--bind", "127.0.0.1", "--port", str(port),
                    "--web-viewer-port", str(web_port)]
        url = (f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{port}%2Fproxy")
    command += [str(path)] + ([str(blueprint)] if blueprint else [])
    process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True)
    viewer = Viewer(process, url, blueprint)
    if url is not None:
        import urllib.request

        deadline = time.monotonic() + 30.0
        while True:  # the web server up before the URL is handed out
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=2):
                    break
            except OSError:
                if process.poll() is not None or time.monotonic() > deadline:
                    viewer.stop()
                    raise MjfaultError(f"rerun's web viewer did not start (exit status {process.poll()})") from None
                time.sleep(0.2)
    return viewer


if __name__ == "__main__" and sys.argv[1:] == ["--decode-worker"]:
    _serve()
