"""Reading a run back from its .npz or .rrd. Every file is untrusted: its meta is checked key
by key and every array against the shape the meta declares; any failure is one ConfigError
naming the file."""

from __future__ import annotations

import json
import math
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjfault.errors import ConfigError
from mjfault.limits import MAX_CHANNELS, MAX_NAME_LENGTH, MAX_RECORDED_STEPS, MAX_SEED
from mjfault.metrics import compute_metrics
from mjfault.metrics_config import validate_config as validate_metrics_config
from mjfault.signals import BOOL_GROUPS, DICT_GROUPS, GROUPS, NAME_LISTS
from mjfault.sim.result import SimResult

from .decoder import DECODER, unreadable
from .layout import FORMAT_VERSION, LAYOUT, META_ENTITY, channels_of


def result_from(meta: dict, t: np.ndarray, arrays: dict[str, Any]) -> SimResult:
    return SimResult(
        scenario=meta["scenario"], plant=meta["plant"], seed=int(meta["seed"]),
        physics_dt=float(meta["physics_dt"]), control_dt=float(meta["control_dt"]), t=t,
        **{key: tuple(meta[key]) for key in NAME_LISTS}, **{g.field: arrays[g.field] for g in GROUPS},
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


def check_meta(meta: Any, source: Path) -> dict:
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
    if not isinstance(channels, dict) or set(channels) - set(DICT_GROUPS):
        raise _meta_error(source, "channels", channels, f"a table of {', '.join(DICT_GROUPS)}")
    # groups added within version 1 (controller signals, output estimates): absent = none
    for group in DICT_GROUPS:
        channels.setdefault(group, [])
        _meta_names(meta, f"channels.{group}", source, channels[group])
    for group, _, kind, _ in LAYOUT:
        if kind in ("observer_dict", "observer_matrix"):
            for key in channels[group]:
                observer, sep, name = key.partition("/")
                if kind == "observer_dict" and not (sep and observer and name):
                    raise _meta_error(source, f"channels.{group}", key, "'<observer>/<name>' keys")
    return meta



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
            raise ConfigError(unreadable(path, exc)) from None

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
        meta = check_meta(meta, path)
        n = meta["n"]
        names = {**meta, **meta["channels"]}
        arrays: dict[str, Any] = {}
        for group, _, kind, name_list in LAYOUT:
            bools = "b" if group in BOOL_GROUPS else "fiu"
            if kind == "matrix":
                arrays[group] = _npz_array(z, group, (n, len(names[name_list])), path, "fiu")
            elif kind == "observer_matrix":
                arrays[group] = {key: _npz_array(z, f"{group}/{key}", (n, len(meta["state_names"])),
                                                 path, "fiu") for key in names[group]}
            else:
                arrays[group] = {key: _npz_array(z, f"{group}/{key}", (n,), path, bools + "fiu")
                                 for key in names[group]}
        t = _npz_array(z, "t", (n,), path, "f")
    return result_from(meta, t, arrays)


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


# every array of the SimResult, readable on the RecordedRun too
for _name in ("t", *NAME_LISTS, *(g.field for g in GROUPS)):
    setattr(RecordedRun, _name, property(lambda self, _n=_name: getattr(self.result, _n)))
del _name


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
    decoded = DECODER.decode(path)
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
    meta = check_meta(meta, path)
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
    for group, _, kind, name_list in LAYOUT:
        if kind == "matrix":
            arrays[group] = np.full((n, len(names[name_list])), np.nan)
        elif kind == "observer_matrix":
            arrays[group] = {o: np.full((n, len(names[name_list])), np.nan)
                             for o in names[group]}
        else:
            arrays[group] = {}
    for ch in channels_of(meta):
        v = series.get(ch.path)
        if v is None:
            v = np.full(n, np.nan)
        if ch.group in BOOL_GROUPS:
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
        series=series, result=result_from(meta, t, arrays),
    )
