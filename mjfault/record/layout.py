"""Where a run's signals live in a recording: entity paths, the ``/meta`` document, and the
channels derived from it. The groups themselves are :mod:`mjfault.signals`'s.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
import rerun as rr

from mjfault.envelope import as_json
from mjfault.errors import ConfigError
from mjfault.metrics_config import detection_thresholds
from mjfault.signals import DICT_GROUPS, GROUPS
from mjfault.signals import group as signal_group
from mjfault.sim.result import SimResult
from mjfault.style import (ALARM, APPLIED, COMMANDED, CONTROLLER, EPISODE, MEASURED, TRUTH,
                           observer_colour)

APPLICATION_ID = "mjfault"
FORMAT_VERSION = 1
META_ENTITY = "/meta"
STEP = "step"
SIM_TIME = "sim_time"
SCALARS_COLUMN = "Scalars:scalars"
TEXT_COLUMN = "TextDocument:text"

# (group, entity prefix, kind, name list) of every signal group, in recording order
LAYOUT = tuple((g.field, g.entity, g.kind, g.names) for g in GROUPS)


def path_of(*parts: str) -> str:
    return "/" + "/".join(rr.escape_entity_path_part(p) for p in parts)


def split_key(group: str, key: str) -> tuple[str, str]:
    observer, sep, name = key.partition("/")
    if not sep or not observer or not name:
        raise ConfigError(
            f"record: key {key!r} of {group} is not of the form '<observer>/<name>'"
        )
    return observer, name


@dataclass(frozen=True)
class Channel:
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
        "channels": {g: list(getattr(result, g)) for g in DICT_GROUPS},
        "run_id": result.run_id,
        # group -> name -> unit (SimResult.units; absent in recordings before it: no units)
        "units": result.units,
        "fault_kinds": result.fault_kinds,
    }


def meta_json(meta: dict) -> str:
    try:
        return json.dumps(meta, allow_nan=False, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"record: run metadata is not JSON-serialisable ({exc}); metrics_config = "
            f"{meta.get('metrics_config')!r} must hold only strings, numbers, booleans, "
            "lists and tables of finite values"
        ) from exc


def channels_of(meta: dict) -> list[Channel]:
    """Every scalar entity of a run, derived from the names in ``meta`` alone."""
    names = {**meta["channels"], **{k: meta[k] for k in
                                    ("state_names", "output_names", "input_names")}}
    out: list[Channel] = []
    for group, prefix, kind, name_list in LAYOUT:
        if kind == "matrix":
            for j, nm in enumerate(names[name_list]):
                out.append(Channel(path_of(*prefix, nm), group, None, j, f"{prefix[-1]} {nm}"))
        elif kind == "dict":
            for nm in names[group]:
                out.append(Channel(path_of(*prefix, nm), group, nm, None, f"{prefix[-1]} {nm}"))
        elif kind == "observer_dict":
            for key in names[group]:
                obs, nm = split_key(group, key)
                out.append(Channel(path_of(*prefix, obs, nm), group, key, None, f"{obs} {nm}"))
        else:  # observer_matrix
            for obs in names[group]:
                for j, nm in enumerate(names[name_list]):
                    out.append(
                        Channel(path_of(*prefix, obs, nm), group, obs, j, f"{obs} {nm}")
                    )
    paths = [c.path for c in out]
    if len(set(paths)) != len(paths):
        dup = sorted({p for p in paths if paths.count(p) > 1})
        raise ConfigError(f"record: channel names collide on entity path(s) {dup}")
    return out


def values_of(result: SimResult, ch: Channel) -> np.ndarray:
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




THRESHOLDS = "thresholds"  # /thresholds/<observer>/<residual>: each detection threshold as a series


def colour_of(ch: Channel, observers: list[str]) -> tuple[int, int, int]:
    g = signal_group(ch.group)
    if g.truth:
        return TRUTH
    if g.per_observer and not g.boolean:
        return observer_colour(observers, ch.key.partition("/")[0])
    return {"y_meas": MEASURED, "u_cmd": COMMANDED, "u_applied": APPLIED, "faults_active": EPISODE,
            "alarms": ALARM}.get(ch.group, CONTROLLER)


def thresholds_of(meta: dict) -> dict[str, float]:
    """residual key -> its detection threshold (the residuals the run has)."""
    return detection_thresholds(meta["metrics_config"], meta["channels"].get("residuals", []))


def threshold_path(key: str) -> str:
    observer, _, name = key.partition("/")
    return path_of(THRESHOLDS, observer, name)


STATUS_ENTITY = "/status"
ENVELOPE = "envelope"  # /envelope/<group>/<name>/low|high: the bound a stopped run's channel left
# the groups whose channel a stopped run names ("output pitch": the clean sensor)
_STOP_GROUPS = {"state": signal_group("state"), "output": signal_group("y_clean"),
                "input": signal_group("u_applied")}


def stopped_channel_path(meta: dict) -> str | None:
    """The entity of the channel a stopped run left its envelope on ("output pitch": the clean
    sensor), or None."""
    kind, _, name = ((meta.get("stop") or {}).get("channel") or "").partition(" ")
    if kind not in _STOP_GROUPS or name not in meta.get(_STOP_GROUPS[kind].names, []):
        return None
    return path_of(*_STOP_GROUPS[kind].entity, name)


def envelope_bound(meta: dict, group: str, name: str):
    """[low, high] of a state or output in the run's envelope (for its plant kind), or None."""
    if group not in ("state", "output"):
        return None
    value = meta.get("envelope", {}).get(f"{group}s", {}).get(name)
    value = value.get(meta["plant"]) if isinstance(value, dict) else value
    return None if value is None else [(-math.inf if value[0] is None else value[0]),
                                       (math.inf if value[1] is None else value[1])]


def envelope_path(group: str, name: str, side: str) -> str:
    return path_of(ENVELOPE, group, name, side)
