"""Building faults from TOML tables, and the injector the runner drives.

Every fault table has the common keys

name      str, required: the true fault signal's name (``fa``, ``fs``, ...), unique per plant
port      "actuator" | "sensor" | "parameter"
kind      one of the port's kinds (``mjfault.faults.registry.PORTS``)
channels  actuator/sensor: list of channel names of that port (required)
weights   actuator/sensor kinds with a scalar signal: one float per channel,
          default 1.0 each (the paper's distribution column, e.g. D of seed 004 eq. (1))
start     [s], default 0; end [s], default +inf; active for start <= t < end
episode   [t0, t1] [s], default [start, end]: when the fault counts as present for the
          detection metrics (``FaultInjector.active``), if that differs from when it acts
plants    list of "mujoco" / "nominal", default both: the plants the fault exists on
shift     [s], default 0: the whole fault that much later (start, end, episode, and a profile
          evaluated at t - shift): a sampled onset that keeps the shape a paper gives in absolute t
scale     a factor on a profiled fault's signal, default 1 (a sampled size, its sign negative)
enabled   bool, default true; false: the fault is validated and keeps its random stream but
          never acts and is never present (a run's healthy twin: :func:`healthy_twin`)
trigger   table: the fault starts and stops on conditions over the run's signals instead of at
          ``start``/``end`` (:mod:`mjfault.faults.triggers`; not with start, end, episode, shift)
profile   table, for the profiled kinds (see :mod:`mjfault.faults.profiles`)

plus the kind's own keys (see the port modules). Anything else is a
ConfigError naming the fault, the key, the value and what is allowed.

Random streams
--------------
``FaultInjector.reset(rng)`` spawns one child generator per *declared* fault
(``rng.spawn(len(specs))``, declaration order, including the faults filtered
out for this plant kind), so that a noise fault draws the same numbers on the
MuJoCo and on the nominal plant. Child i depends only on the parent's seed and
on i: appending a fault leaves the streams of the faults declared before it
unchanged, but inserting one shifts the streams of every fault after it.
``spawn`` advances the parent's spawn counter: pass a generator reserved for
the injector (e.g. a child of the run's generator), the same one at every
reset of a reproducible run.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from mjfault.errors import ConfigError
from mjfault.kinds import PLANT_KINDS
from mjfault.spec import as_float, check_keys, get_float, get_str

from . import sensor  # noqa: F401 (its kinds register)
from .actuator import ChannelFault, Fault, FaultCommon
from .parameter import ParameterAccess, ParameterFault
from .profiles import ScaledProfile, ShiftedProfile
from .registry import COMMON_KEYS, PORTS
from .triggers import OnsetProfile, parse_trigger

__all__ = ["make_fault", "FaultInjector", "PORTS", "PLANT_KINDS", "healthy_twin", "has_twin"]

_COMMON_KEYS = COMMON_KEYS


def _channels(spec: dict, where: str, port: str, available: Sequence[str]) -> tuple[tuple[str, ...], tuple[int, ...]]:
    raw = spec["channels"]
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{where}: key 'channels' = {raw!r} must be a non-empty list of {port} "
                          f"channel names; available: {', '.join(available)}")
    names: list[str] = []
    for k, ch in enumerate(raw):
        if not isinstance(ch, str):
            raise ConfigError(f"{where}: key 'channels[{k}]' = {ch!r} must be a channel name (string)")
        if ch not in available:
            raise ConfigError(f"{where}: key 'channels': unknown {port} channel {ch!r}; "
                              f"available: {', '.join(available)}")
        if ch in names:
            raise ConfigError(f"{where}: key 'channels' = {raw!r} names {ch!r} twice")
        names.append(ch)
    return tuple(names), tuple(list(available).index(ch) for ch in names)


def _plants(spec: dict, where: str) -> tuple[str, ...]:
    if "plants" not in spec:
        return PLANT_KINDS
    raw = spec["plants"]
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{where}: key 'plants' = {raw!r} must be a non-empty list; "
                          f"allowed entries: {', '.join(PLANT_KINDS)}")
    for k, p in enumerate(raw):
        if p not in PLANT_KINDS:
            raise ConfigError(f"{where}: key 'plants[{k}]' = {p!r} is not allowed; allowed: {', '.join(PLANT_KINDS)}")
    if len(set(raw)) != len(raw):
        raise ConfigError(f"{where}: key 'plants' = {raw!r} lists a plant twice")
    return tuple(raw)


def make_fault(spec: Any, where: str, channel_names_by_port: dict[str, Sequence[str]],
               plant: ParameterAccess | None = None) -> Fault:
    """Validate one fault table and build its fault object.

    ``where`` prefixes every error (e.g. ``"scenario.toml: faults[2]"``).
    ``channel_names_by_port`` maps "actuator" and "sensor" to the port's
    channel names in vector order. A parameter fault is bound to ``plant``
    (and its element/field checked) when one is given.
    """
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: a fault must be a table, got {spec!r}")
    name = get_str(spec, "name", where)
    if not name:
        raise ConfigError(f"{where}: key 'name' = '' must not be empty")
    port = get_str(spec, "port", where, choices=tuple(PORTS))
    kinds = PORTS[port]
    kind = get_str(spec, "kind", where, choices=None if "kind" in spec else tuple(kinds))
    if kind not in kinds:
        raise ConfigError(f"{where}: key 'kind' = {kind!r} is not supported on port {port!r}; "
                          f"allowed: {', '.join(kinds)}")
    cls = kinds[kind]
    channelled = issubclass(cls, ChannelFault)
    allowed = set(_COMMON_KEYS | cls.keys)
    required = ["name", "port", "kind", *cls.required]
    if channelled:
        allowed.add("channels")
        required.append("channels")
        if cls.uses_weights:
            allowed.add("weights")
        elif "weights" in spec:
            raise ConfigError(f"{where}: key 'weights' = {spec['weights']!r} has no meaning for kind "
                              f"{kind!r} (it has no scalar signal to distribute); remove it")
    check_keys(spec, where, allowed, required)
    trigger = parse_trigger(spec, where, name)

    start = get_float(spec, "start", where, 0.0)
    end = math.inf if "end" not in spec else as_float(spec["end"], "end", where, lo=start, lo_open=True,
                                                       allow_inf=True)
    plants = _plants(spec, where)
    enabled = spec.get("enabled", True)
    if not isinstance(enabled, bool):
        raise ConfigError(f"{where}: key 'enabled' = {enabled!r}; allowed: true or false")
    channels: tuple[str, ...] = ()
    index: tuple[int, ...] = ()
    weights: tuple[float, ...] = ()
    if channelled:
        if port not in channel_names_by_port:
            raise ConfigError(f"{where}: no {port} channels are known for this plant")
        channels, index = _channels(spec, where, port, tuple(channel_names_by_port[port]))
        if "weights" in spec:
            raw = spec["weights"]
            if not isinstance(raw, list) or len(raw) != len(channels):
                raise ConfigError(f"{where}: key 'weights' = {raw!r} must be a list of {len(channels)} "
                                  f"number(s), one per channel of {list(channels)!r}")
            weights = tuple(as_float(w, f"weights[{k}]", where) for k, w in enumerate(raw))
        else:
            weights = (1.0,) * len(channels)
    episode = _episode(spec, where, start, end)
    shift = get_float(spec, "shift", where, 0.0)
    if shift:
        start, end, episode = start + shift, end + shift, (episode[0] + shift, episode[1] + shift)
    if not enabled:  # (checked like any fault above; from here on it never starts)
        start = end = math.inf
        episode = (math.inf, math.inf)
    common = FaultCommon(name=name, port=port, kind=kind, start=start, end=end, plants=plants,
                         where=where, channels=channels, index=index, weights=weights)
    fault = cls(common, spec)
    scale = get_float(spec, "scale", where, 1.0)
    if scale != 1.0 and getattr(fault, "profile", None) is None:
        raise ConfigError(f"{where}: key 'scale' = {spec['scale']!r} scales a profiled fault's signal; kind "
                          f"{kind!r} has no profile (set its own size keys instead)")
    if scale != 1.0:
        fault.profile = ScaledProfile(fault.profile, scale)
    if shift and getattr(fault, "profile", None) is not None:
        fault.profile = ShiftedProfile(fault.profile, shift)
    fault.enabled = enabled
    fault.episode = episode
    fault.trigger = trigger  # (a disabled fault's is checked by the session and never fires)
    if trigger is not None and enabled:
        fault.start = fault.end = math.inf
        fault.episode = (math.inf, math.inf)
        if getattr(fault, "profile", None) is not None:
            fault.profile = OnsetProfile(fault.profile, fault)
    if isinstance(fault, ParameterFault) and plant is not None:
        fault.bind(plant)
    return fault


def _episode(spec: dict, where: str, start: float, end: float) -> tuple[float, float]:
    """When the fault counts as present for detection metrics (key ``episode``).

    Default: while it acts, [start, end). A paper may call part of an injected
    signal "no fault" (seed 004: fs = 0.1 sin 20t for t <= 5 "i.e. no sensor
    fault"); ``episode = [5.0, inf]`` says so without changing the signal.
    """
    if "episode" not in spec:
        return (start, end)
    raw = spec["episode"]
    if not isinstance(raw, list) or len(raw) != 2:
        raise ConfigError(f"{where}: key 'episode' = {raw!r}: expected [t0, t1] in seconds")
    t0 = as_float(raw[0], "episode[0]", where)
    t1 = as_float(raw[1], "episode[1]", where, lo=t0, lo_open=True, allow_inf=True)
    return (t0, t1)


def healthy_twin(scenario: dict) -> dict:
    """The scenario's healthy twin: the same run with every fault but measurement noise disabled
    (``enabled = false``): the same seed, mismatch, manoeuvre and noise draws (each fault keeps
    its random stream), no fault to detect. Its residuals are a fault run's negatives: its false
    alarms and its ROC's fault-free samples. ``scenario`` (a validated dict) is not changed."""
    twin = dict(scenario)
    twin["faults"] = [f if not isinstance(f, dict) or f.get("kind") == "noise" else {**f, "enabled": False}
                      for f in scenario.get("faults", [])]
    return twin


def has_twin(scenario: dict) -> bool:
    """Whether a scenario has faults its twin would disable (a healthy scenario is its own twin)."""
    return any(isinstance(f, dict) and f.get("kind") != "noise" and f.get("enabled", True)
               for f in scenario.get("faults", []))


def _applies_to(spec, plant_kind: str, where: str) -> bool:
    if not isinstance(spec, dict):
        raise ConfigError(f"{where}: a fault must be a table, got {spec!r}")
    return plant_kind in _plants(spec, where)


class FaultInjector:
    """All faults of one run on one plant kind, applied at the three ports.

    The runner calls, once per control step at t_k (never inside integrator
    stages): ``apply_parameters(t)`` before stepping the physics,
    ``apply_actuators(t, u_cmd, u_applied)`` on the controller output and
    ``apply_sensors(t, y_clean, y_meas)`` on the sensor readings. Faults on
    the same channel compose in declaration order (each sees the output of
    the ones before). ``true_values`` / ``active`` hold, in ``names`` order,
    what the last call of each port recorded.
    """

    def __init__(self, specs: list[dict], where: str, *, input_names: Sequence[str],
                 output_names: Sequence[str], plant: ParameterAccess | None = None, plant_kind: str):
        if plant_kind not in PLANT_KINDS:
            raise ConfigError(f"{where}: plant kind {plant_kind!r} is not allowed; allowed: {', '.join(PLANT_KINDS)}")
        if not isinstance(specs, list):
            raise ConfigError(f"{where}: key 'faults' = {specs!r} must be an array of tables")
        by_port = {"actuator": tuple(input_names), "sensor": tuple(output_names)}
        first_index: dict[str, int] = {}
        kept: list[tuple[int, Fault]] = []
        for i, spec in enumerate(specs):
            fwhere = f"{where}: faults[{i}]"
            # A fault for the other plant kind may name channels this plant does
            # not have (the nominal plant's fault_input): it is validated when
            # that plant is built, and may share its name with this plant's
            # version of the same fault.
            if not _applies_to(spec, plant_kind, fwhere):
                continue
            fault = make_fault(spec, fwhere, by_port)
            if fault.name in first_index:
                raise ConfigError(f"{fwhere}: key 'name' = {fault.name!r} is already used by "
                                  f"faults[{first_index[fault.name]}] on the {plant_kind} plant; "
                                  "fault names must be unique per plant")
            first_index[fault.name] = i
            if isinstance(fault, ParameterFault):
                if plant is None:
                    raise ConfigError(f"{fwhere}: parameter fault {fault.name!r} needs a plant, none given")
                fault.bind(plant)
            kept.append((i, fault))

        self.plant_kind = plant_kind
        self.n_declared = len(specs)
        self.faults: tuple[Fault, ...] = tuple(f for _, f in kept)
        self.names: tuple[str, ...] = tuple(f.name for f in self.faults)
        self.ports: tuple[str, ...] = tuple(f.port for f in self.faults)
        self.kinds: tuple[str, ...] = tuple(f.kind for f in self.faults)
        self._declared_index = tuple(i for i, _ in kept)
        by = {p: tuple((k, f) for k, f in enumerate(self.faults) if f.port == p) for p in PORTS}
        self._actuator = by["actuator"]
        self._sensor = by["sensor"]
        self._parameter = by["parameter"]
        self.true_values = np.zeros(len(self.faults))
        self.active = np.zeros(len(self.faults), dtype=bool)
        self.triggered = tuple(f for f in self.faults if f.trigger is not None and f.enabled)

    def __len__(self) -> int:
        return len(self.faults)

    def reset(self, rng: np.random.Generator) -> None:
        """Restore changed parameters and start every fault afresh with its own child generator."""
        self.restore_parameters()
        children = rng.spawn(self.n_declared)
        for fault, i in zip(self.faults, self._declared_index):
            fault.reset(children[i])
        for fault in self.triggered:
            fault.trigger.reset(fault)
        self.true_values[:] = 0.0
        self.active[:] = False

    def update_triggers(self, k: int) -> None:
        """At control instant k, before any port acts: each trigger fires, starts or stops its
        fault (:mod:`mjfault.faults.triggers`)."""
        for fault in self.triggered:
            fault.trigger.update(k, fault)

    def restore_parameters(self) -> None:
        """Undo parameter changes still in place, latest first (so stacked changes unwind)."""
        for _, fault in reversed(self._parameter):
            fault.restore()

    def apply_parameters(self, t: float) -> None:
        tv, act = self.true_values, self.active
        for k, fault in self._parameter:
            fault.apply(t)
            tv[k] = fault.true_value
            act[k] = fault.episode[0] <= t < fault.episode[1]

    def apply_actuators(self, t: float, u_cmd: np.ndarray, out: np.ndarray) -> None:
        out[...] = u_cmd
        self._apply_channels(self._actuator, t, out)

    def apply_sensors(self, t: float, y_clean: np.ndarray, out: np.ndarray) -> None:
        out[...] = y_clean
        self._apply_channels(self._sensor, t, out)

    def _apply_channels(self, faults, t: float, out: np.ndarray) -> None:
        tv, act = self.true_values, self.active
        for k, fault in faults:
            fault.apply(out, t)
            tv[k] = fault.true_value
            act[k] = fault.episode[0] <= t < fault.episode[1]

    def __repr__(self) -> str:
        body = ", ".join(f"{n}:{p}/{k}" for n, p, k in zip(self.names, self.ports, self.kinds))
        return f"FaultInjector({self.plant_kind}: {body})"
