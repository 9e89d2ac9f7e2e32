"""Faults that start, and stop, on a condition: a fault table's ``trigger``.

A triggered fault has no fixed window: it is armed from t = 0, *fires* when its start condition
holds, acts from its *onset* (``delay`` after the firing) and stops after ``duration``, when a
stop condition holds, or at the end of the run. Re-armed (``rearm = true``), it fires again once
its start condition has released and holds anew. ::

    [faults.trigger]
    start = { signal = "output_measured.y_L", above = 0.2, for = 0.1, release = 0.15 }
    delay = 0.5          # [s] from the firing to the onset, default 0
    duration = 2.0       # [s] how long each episode acts; or stop = <condition> | "release"
    rearm = true         # default false: one episode at most

Keys of ``trigger``: ``start`` (required), at most one of ``duration`` (> 0) and ``stop``,
``delay`` (>= 0, default 0), ``rearm`` (default false). ``stop = "release"``: an episode lasts
while its start condition holds (a fault in an altitude band: ``start = { signal = "state.h",
between = [100, 200] }``).

A condition is a table, or a list of tables that must all hold:

signal    ``"<group>.<name>"``; the groups are the tidy table's (:mod:`mjfault.signals`):
          numbers ``state``, ``output_clean``, ``output_measured``, ``input_commanded``,
          ``input_applied``, ``fault`` (a fault's true value), ``residual`` (``observer/name``)
          and ``time`` (alone, no name); 0/1 flags ``alarm`` (``observer/name``, a residual with a
          threshold) and ``fault_active`` (another fault's episode: "0.5 s after fa's onset" is
          ``start = { signal = "fault_active.fa" }`` with ``delay = 0.5``)
above     x > above;  below: x < below;  between = [a, b]: a <= x < b; a number needs exactly
          one of them, a flag none (it holds while on)
release   hysteresis of ``above`` / ``below``: once on, the comparison stays on until x < release
          (``above``, release <= above) or x > release (``below``, release >= below)
for       [s], default 0: holds once the comparison has been on at consecutive control instants
          spanning at least this long (a dwell: "y_L > 0.2 for 0.1 s")

When things happen. A trigger decides at control instant t_k, before any port acts there, from
what the run recorded at t_{k-1} (its true states, sensors, commands, alarms and faults): a
supervisor sampling the loop, one instant late, so that no fault's decision depends on the
order the faults are declared in or on its own effect at the same instant. ``time`` is t_k
itself (a band [a, b] is acted on from the first instant >= a). Delays, dwells and durations
count whole control instants (rounded up). An episode acts at least at its onset instant; its
stop condition is read from the next one. The fault's ``start``/``end``/``episode`` follow the
firing, so the ground truth (``faults_active``) and the detection metrics follow it too; a
profile is evaluated at the time since the episode's onset (t = 0 at the onset; a kind's own absolute times, ``intermittent``'s
``windows``, stay absolute). Each firing is
recorded (``Session.triggers``; a run's JSON ``triggers``): fired, onset and stop times [s].

A batch runs the control of triggered faults run by run (each run's window depends on its own
signals), bit for bit the single run.
"""

from __future__ import annotations

import math
from typing import Any, Callable

from mjfault.errors import ConfigError
from mjfault.spec import as_float, check_keys

from .profiles import Profile

__all__ = ["Trigger", "Condition", "NUMBER_GROUPS", "FLAG_GROUPS", "OnsetProfile", "parse_trigger"]

NUMBER_GROUPS = ("state", "output_clean", "output_measured", "input_commanded", "input_applied", "fault",
                 "residual", "time")
FLAG_GROUPS = ("alarm", "fault_active")
_TRIGGER_KEYS = {"start", "stop", "duration", "delay", "rearm"}
_CONDITION_KEYS = {"signal", "above", "below", "between", "release", "for"}
_EPS = 1e-9  # instants: a delay of exactly m control periods is m instants, not m + 1


def _instants(seconds: float, dt: float) -> int:
    return max(0, math.ceil(seconds / dt - _EPS))


class Comparison:
    """One table of a condition: a signal compared (with hysteresis and a dwell)."""

    def __init__(self, spec: Any, where: str):
        check_keys(spec, where, _CONDITION_KEYS, required=("signal",))
        signal = spec["signal"]
        if not isinstance(signal, str) or not signal:
            raise ConfigError(f"{where}: key 'signal' = {signal!r}; allowed: \"<group>.<name>\" or \"time\" "
                              f"(groups {', '.join(NUMBER_GROUPS + FLAG_GROUPS)})")
        group, _, name = signal.partition(".")
        if group not in NUMBER_GROUPS + FLAG_GROUPS:
            raise ConfigError(f"{where}: key 'signal' = {signal!r}: unknown group {group!r}; allowed: "
                              f"{', '.join(NUMBER_GROUPS + FLAG_GROUPS)}")
        if group == "time" and name:
            raise ConfigError(f"{where}: key 'signal' = {signal!r}; allowed: \"time\" alone (no name)")
        if group != "time" and not name:
            raise ConfigError(f"{where}: key 'signal' = {signal!r}; allowed: \"{group}.<name>\" with a name")
        self.signal, self.group, self.name, self.where = signal, group, name, where
        given = [k for k in ("above", "below", "between") if k in spec]
        self.flag = group in FLAG_GROUPS
        if self.flag and given:
            raise ConfigError(f"{where}: key {given[0]!r} = {spec[given[0]]!r}: {signal!r} is a 0/1 flag, it "
                              "holds while on; allowed: no comparison")
        if not self.flag and len(given) != 1:
            raise ConfigError(f"{where}: signal {signal!r} needs exactly one of 'above', 'below', 'between' "
                              f"(got {', '.join(given) or 'none'})")
        self.op = given[0] if given else "flag"
        self.lo, self.hi = -math.inf, math.inf
        if self.op == "above":
            self.lo = as_float(spec["above"], "above", where)
        elif self.op == "below":
            self.hi = as_float(spec["below"], "below", where)
        elif self.op == "between":
            band = spec["between"]
            if not isinstance(band, list) or len(band) != 2:
                raise ConfigError(f"{where}: key 'between' = {band!r}; allowed: [a, b] with a < b")
            self.lo = as_float(band[0], "between[0]", where, allow_inf=True)
            self.hi = as_float(band[1], "between[1]", where, lo=self.lo, lo_open=True, allow_inf=True)
        self.release = None
        if "release" in spec:
            if self.op not in ("above", "below"):
                raise ConfigError(f"{where}: key 'release' = {spec['release']!r} is the hysteresis of 'above' or "
                                  f"'below'; allowed only with one of them")
            if self.op == "above":
                self.release = as_float(spec["release"], "release", where, hi=self.lo)
            else:
                self.release = as_float(spec["release"], "release", where, lo=self.hi)
        self.dwell = as_float(spec.get("for", 0.0), "for", where, lo=0.0)
        self.read: Callable[[int], float] | None = None

    def bind(self, read: Callable[[int], Any], dt: float) -> None:
        """``read(k)``: this signal as a trigger at instant k sees it (module docstring)."""
        self.read = read
        self._needed = 1 + _instants(self.dwell, dt)
        self.reset()

    def reset(self) -> None:
        self._latched = False
        self._count = 0
        self.holds = False

    def update(self, k: int) -> None:
        x = self.read(k)
        if self.op == "flag":
            on = bool(x)
        elif self.op == "between":
            on = self.lo <= x < self.hi
        elif self.op == "above":  # (a NaN, a dropped sample, is never on)
            on = x > self.lo or (self._latched and self.release is not None and x >= self.release)
        else:
            on = x < self.hi or (self._latched and self.release is not None and x <= self.release)
        self._latched = on
        self._count = self._count + 1 if on else 0
        self.holds = self._count >= self._needed


class Condition:
    """A condition: every one of its comparisons holds."""

    def __init__(self, spec: Any, where: str):
        tables = spec if isinstance(spec, list) else [spec]
        if not tables:
            raise ConfigError(f"{where} = []; allowed: a condition table or a non-empty list of them")
        self.parts = tuple(Comparison(t, f"{where}[{i}]" if isinstance(spec, list) else where)
                           for i, t in enumerate(tables))
        self.holds = False

    def reset(self) -> None:
        for p in self.parts:
            p.reset()
        self.holds = False

    def update(self, k: int) -> None:
        for p in self.parts:
            p.update(k)
        self.holds = all(p.holds for p in self.parts)


_IDLE, _WAITING, _ACTIVE, _DONE = range(4)


class Trigger:
    """A fault's ``trigger`` table (module docstring), driving the fault's window."""

    def __init__(self, spec: Any, where: str, fault_name: str):
        check_keys(spec, where, _TRIGGER_KEYS, required=("start",))
        self.where, self.fault_name = where, fault_name
        self.start = Condition(spec["start"], f"{where}.start")
        if "stop" in spec and "duration" in spec:
            raise ConfigError(f"{where}: key 'stop' = {spec['stop']!r} and key 'duration' = {spec['duration']!r}; "
                              "allowed: at most one of them")
        stop = spec.get("stop")
        if isinstance(stop, str) and stop != "release":
            raise ConfigError(f"{where}: key 'stop' = {stop!r}; allowed: \"release\" or a condition table")
        self.stop_on_release = stop == "release"
        self.stop = None if stop is None or self.stop_on_release else Condition(stop, f"{where}.stop")
        self.duration = (None if "duration" not in spec
                         else as_float(spec["duration"], "duration", where, lo=0.0, lo_open=True))
        self.delay = as_float(spec.get("delay", 0.0), "delay", where, lo=0.0)
        self.rearm = spec.get("rearm", False)
        if not isinstance(self.rearm, bool):
            raise ConfigError(f"{where}: key 'rearm' = {self.rearm!r}; allowed: true or false")
        for c in self.comparisons():
            if c.name == fault_name and c.group in ("fault", "fault_active"):
                raise ConfigError(f"{c.where}: key 'signal' = {c.signal!r} is this fault's own; allowed: "
                                  "another fault's")
        self.firings: list[dict] = []

    def comparisons(self):
        for cond in (self.start, self.stop):
            if cond is not None:
                yield from cond.parts

    def bind(self, readers: Callable[[Any], Callable[[int], Any]], times, dt: float) -> None:
        """``readers(comparison)``: its ``read(k)`` (the session's recorded arrays); per reset."""
        for c in self.comparisons():
            c.bind(readers(c), dt)
        self._times = times
        self._delay = _instants(self.delay, dt)
        self._length = None if self.duration is None else max(1, _instants(self.duration, dt))

    def reset(self, fault) -> None:
        """Before a run: disarmed window, no firing yet."""
        for cond in (self.start, self.stop):
            if cond is not None:
                cond.reset()
        self._phase, self._onset_k = _IDLE, 0
        self.firings = []
        _set_window(fault, math.inf, math.inf)

    def update(self, k: int, fault) -> None:
        """At instant k, before the ports act: fire, start or stop ``fault``'s episode."""
        self.start.update(k)
        if self.stop is not None:
            self.stop.update(k)
        t = self._times[k]
        phase = self._phase
        if phase == _DONE and self.rearm and not self.start.holds:
            phase = _IDLE
        if phase == _IDLE and self.start.holds:
            self.firings.append({"fired_s": t, "onset_s": None, "stop_s": None})
            self._onset_k, phase = k + self._delay, _WAITING
        if phase == _WAITING and k >= self._onset_k:
            if len(self.firings) > 1:
                fault.restart()
            self._onset_k = k
            self.firings[-1]["onset_s"] = t
            _set_window(fault, t, math.inf)
            if self.stop is not None:  # its dwell counts from the onset, not from before it
                self.stop.reset()
            phase = _ACTIVE
        elif phase == _ACTIVE and self._stops(k):
            self.firings[-1]["stop_s"] = t
            _set_window(fault, fault.start, t)
            # re-armed and already released (stop = "release" ends on the release itself): the
            # next instant the start condition holds fires again
            phase = _IDLE if self.rearm and not self.start.holds else _DONE
        self._phase = phase

    def _stops(self, k: int) -> bool:
        if self._length is not None:
            return k - self._onset_k >= self._length
        if self.stop_on_release:
            return not self.start.holds
        return self.stop is not None and self.stop.holds


def _set_window(fault, start: float, end: float) -> None:
    fault.start, fault.end, fault.episode = start, end, (start, end)


class OnsetProfile(Profile):
    """A triggered fault's profile: evaluated at the time since its episode's onset."""

    __slots__ = ("inner", "fault")
    kind = "onset"

    def __init__(self, inner: Profile, fault):
        self.inner, self.fault = inner, fault
        self.key = None  # its values depend on the run's firing: never shared between runs

    def __call__(self, t: float) -> float:
        return self.inner(t - self.fault.start)


def parse_trigger(spec: dict, where: str, name: str) -> Trigger | None:
    """The fault table's trigger, checked against the keys it replaces; None without one."""
    if "trigger" not in spec:
        return None
    clash = [k for k in ("start", "end", "episode", "shift") if k in spec]
    if clash:
        raise ConfigError(f"{where}: key {clash[0]!r} = {spec[clash[0]]!r} with a 'trigger': the trigger sets "
                          "when the fault acts and counts as present; allowed: one of them (a time band is "
                          "start = { signal = \"time\", between = [a, b] }, stop = \"release\")")
    return Trigger(spec["trigger"], f"{where}.trigger", name)
