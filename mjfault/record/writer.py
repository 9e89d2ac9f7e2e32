"""Writing a finished run: the .rrd, .npz and .json of one set, each atomically, and the
commit journal that makes the three one set."""

from __future__ import annotations

import glob
import json
import math
import os
import tempfile
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr

from mjfault.errors import ConfigError, MjfaultError
from mjfault.signals import BOOL_GROUPS
from mjfault.sim.result import SimResult
from mjfault.style import THRESHOLD, observer_order, run_mix, run_shade

from .blueprint import OVERLAY_ENTITY, OVERLAY_RUNS, make_blueprint
from .layout import (APPLICATION_ID, LAYOUT, META_ENTITY, SIM_TIME, STATUS_ENTITY, STEP,
                     channels_of, colour_of, envelope_bound, envelope_path, meta_json, path_of, run_meta,
                     threshold_path, thresholds_of, values_of)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temp_for(path: Path) -> Path:
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    # mkstemp makes the file private (0600); results are for sharing: honour the umask
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(name, 0o666 & ~umask)
    return Path(name)


def _index(result: SimResult) -> list:
    return [rr.TimeColumn(STEP, sequence=np.arange(result.n, dtype=np.int64)),
            rr.TimeColumn(SIM_TIME, duration=np.asarray(result.t, dtype=np.float64))]


def _stream() -> rr.RecordingStream:
    # One explicit recording id per file: rerun's default id is shared by every
    # recording of the process, which would merge runs written by one `bench`.
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=str(uuid.uuid4()))
    if not rec.is_enabled():
        raise MjfaultError(
            "record: rerun logging is disabled (environment variable RERUN set to off?); "
            "cannot write the .rrd"
        )
    return rec


def _log_run(rec, result: SimResult, meta: dict, channels, prefix: str = "", shade=lambda c: c,
             tag: str = "") -> None:
    """One run's entities (under ``prefix``: an overlay's run), each series in its colour as
    ``shade`` draws it, its name led by ``tag``."""
    index = _index(result)
    rec.log(prefix + META_ENTITY, rr.TextDocument(meta_json(meta), media_type=rr.MediaType.TEXT), static=True)
    observers = observer_order(meta["channels"])
    for ch in channels:
        step_mode = ch.group in BOOL_GROUPS
        # 0/1 series keep their maximum when zoomed out (an alarm never renders as 0.5)
        rec.log(prefix + ch.path, rr.SeriesLines(
            names=tag + ch.label, colors=[shade(colour_of(ch, observers))],
            aggregation_policy="Max" if step_mode else None,
            interpolation_mode="StepAfter" if step_mode else None), static=True)
        rec.send_columns(prefix + ch.path, indexes=index,
                         columns=rr.Scalars.columns(scalars=values_of(result, ch)))
    constants = [(threshold_path(key), f"threshold {key}", value) for key, value in thresholds_of(meta).items()]
    if meta.get("status", "ok") != "ok":
        if not prefix:
            rec.log(STATUS_ENTITY, rr.TextDocument(
                f"**{meta['status'].replace('_', ' ')}**\n\n{meta.get('status_message', '')}",
                media_type=rr.MediaType.MARKDOWN), static=True)
        group, _, name = ((meta.get("stop") or {}).get("channel") or "").partition(" ")
        for side, value in zip(("low", "high"), envelope_bound(meta, group, name) or ()):
            if math.isfinite(value):
                constants.append((envelope_path(group, name, side), f"envelope {side}", value))
    for entity, label, value in constants:
        rec.log(prefix + entity, rr.SeriesLines(names=tag + label, colors=[shade(THRESHOLD)], widths=[1.0]),
                static=True)
        rec.send_columns(prefix + entity, indexes=index,
                         columns=rr.Scalars.columns(scalars=np.full(result.n, value)))


def _write_rrd_raw(result: SimResult, path: Path, stem: str) -> None:
    meta = run_meta(result)
    channels = channels_of(meta)
    rec = _stream()
    # The context manager finalises the file sink (footer, close) on exit, also
    # when an exception leaves the block.
    with rec:
        rec.save(path, default_blueprint=make_blueprint(channels, meta))
        rec.send_recording_name(stem)
        _log_run(rec, result, meta, channels)
    rec.disconnect()
    _fsync(path)


def overlay_labels(results: list[SimResult], stems: list[str]) -> list[str]:
    """What tells overlaid runs apart, as their entity prefixes: the plant kind where it
    differs, the seed where it differs, else (or where those repeat) the file's stem."""
    labels = [[] for _ in results]
    for differs, part in ((len({r.plant for r in results}) > 1, lambda r: r.plant),
                          (len({r.seed for r in results}) > 1, lambda r: f"seed {r.seed}")):
        if differs:
            for words, r in zip(labels, results):
                words.append(part(r))
    out = [" ".join(words) for words in labels]
    if len(set(out)) < len(out):
        out = list(stems)
    if len(set(out)) < len(out):
        out = [f"{i + 1}: {stem}" for i, stem in enumerate(stems)]
    return out


def overlay_meta(metas: list[dict]) -> dict:
    """The structure of an overlay: the first run's meta, its names and channels the union of
    every run's (the car's MuJoCo plant has states its nominal plant has not), its detection
    table every run's (by residual), its length the longest run's."""
    merged = json.loads(json.dumps(metas[0]))
    detection = merged.setdefault("metrics_config", {}).setdefault("detection", [])
    for m in metas[1:]:
        for key in ("state_names", "output_names", "input_names"):
            merged[key] = list(dict.fromkeys(merged[key] + m[key]))
        for group, keys in m["channels"].items():
            merged["channels"][group] = list(dict.fromkeys(merged["channels"].get(group, []) + keys))
        for group, table in (m.get("units") or {}).items():
            merged.setdefault("units", {}).setdefault(group, {}).update(table)
        merged.setdefault("fault_kinds", {}).update(m.get("fault_kinds") or {})
        known = {d["residual"] for d in detection}
        detection += [d for d in m.get("metrics_config", {}).get("detection", []) if d["residual"] not in known]
    longest = max(metas, key=lambda m: (int(m["n"]) - 1) * float(m["control_dt"]))
    merged["n"], merged["control_dt"] = longest["n"], longest["control_dt"]
    return merged


def _overlay_parts(results: list[SimResult], labels: list[str]):
    metas = [run_meta(r) for r in results]
    per_run = [channels_of(m) for m in metas]
    channels = list({c.path: c for chans in per_run for c in chans}.values())
    runs = [(path_of(OVERLAY_RUNS, label), label, {c.path for c in chans} | {threshold_path(k) for k in thresholds_of(meta)})
            for label, meta, chans in zip(labels, metas, per_run)]
    return metas, per_run, channels, overlay_meta(metas), runs


def overlay_blueprint(results: list[SimResult], labels: list[str], active_tab: str | None = None):
    """The blueprint of :func:`write_overlay`'s recording (opening on ``active_tab``)."""
    _, _, channels, merged, runs = _overlay_parts(results, labels)
    return make_blueprint(channels, merged, active_tab, runs=runs)


def write_overlay(results: list[SimResult], path: str | os.PathLike, labels: list[str],
                  blueprint=None) -> Path:
    """One recording of several runs of one scenario, each under ``/runs/<label>`` (its
    series in its shade of every colour: :func:`mjfault.style.run_shade`), with a blueprint
    (:func:`overlay_blueprint`, or ``blueprint``) whose views hold every run's copy of their
    channel, one 0/1 lane per run's alarm and episodes, and a ``/overlay`` note saying which
    run has which shade and how each ended."""
    path = Path(path)
    metas, per_run, channels, merged, runs = _overlay_parts(results, labels)
    if blueprint is None:
        blueprint = make_blueprint(channels, merged, runs=runs)

    def ended(r: SimResult) -> str:
        if r.status == "ok":
            return ""
        stop = r.stop or {}
        return f"; **{r.status.replace('_', ' ')}** at t = {stop.get('time_s', float('nan')):.4g} s"

    key = "\n".join(f"- **{label}**: {'full colour' if i == 0 else f'{run_mix(i, len(results)):.0%} lighter'}"
                    f" ({r.plant} plant, seed {r.seed}{ended(r)})" for i, (label, r) in enumerate(zip(labels, results)))

    def write(tmp: Path) -> None:
        rec = _stream()
        with rec:
            rec.save(tmp, default_blueprint=blueprint)
            rec.send_recording_name(f"{results[0].scenario}: {' against '.join(labels)}")
            rec.log(OVERLAY_ENTITY, rr.TextDocument(
                f"**{results[0].scenario}**, {len(results)} runs overlaid, each in its shade of every colour:\n\n{key}",
                media_type=rr.MediaType.MARKDOWN), static=True)
            for i, (result, meta, chans, (prefix, _, _)) in enumerate(zip(results, metas, per_run, runs)):
                _log_run(rec, result, meta, chans, prefix, lambda c, i=i: run_shade(c, i, len(results)),
                         f"{labels[i]} ")
        rec.disconnect()
        _fsync(tmp)

    return _atomic(path, write)


def _npz_arrays(result: SimResult) -> dict[str, np.ndarray]:
    meta = run_meta(result)
    out: dict[str, np.ndarray] = {
        "meta": np.array(meta_json(meta)),
        "t": np.asarray(result.t, dtype=np.float64),
        "state_names": np.array(list(result.state_names), dtype=str),
        "output_names": np.array(list(result.output_names), dtype=str),
        "input_names": np.array(list(result.input_names), dtype=str),
    }
    for group, _, kind, _ in LAYOUT:
        src = getattr(result, group)
        if kind == "matrix":
            out[group] = np.asarray(src)
        else:
            for key, a in src.items():
                out[f"{group}/{key}"] = np.asarray(a, dtype=bool if group in BOOL_GROUPS else None)
    # each thresholded residual's threshold beside its array (the meta's metrics_config has it too)
    for key, value in thresholds_of(meta).items():
        out[f"thresholds/{key}"] = np.array(value, dtype=np.float64)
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
    tmp = temp_for(path)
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
    # exactly this stem's temporaries: temp_for(X) is ".{X.name}.*.tmp" (the journal's, "..")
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
            temps[ext] = temp_for(final)
            writers[ext](temps[ext])
        moves = [[temps[ext].name, final.name] for ext, final in finals.items()]
        pending = temp_for(journal)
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
