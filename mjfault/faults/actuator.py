"""Fault objects on a signal vector, and the actuator-port kinds.

The base classes live here because most formulas are port-independent: the
same ``Bias``, ``Gain``, ``Drift`` and ``Freeze`` objects serve the sensor port
(see :mod:`mjfault.faults.sensor`); only the registry of allowed kinds differs.

A channel fault acts on the whole port vector (``data.ctrl``-sized for the
actuator port, ``sensordata``-sized for the sensor port) in place, on its own
channels only, once per control step:

* active (``start <= t < end``): the kind's formula below;
* inactive: the vector is not touched at all (bit-for-bit identity) and
  ``true_value = 0``.

This window logic is written once, in ``ChannelFault.apply``; a kind supplies
``_act(signal, t) -> true_value`` (its formula, called while active) and, if
it must record its input while inactive (``delay``, ``dropout(hold)``),
``_idle(signal, t)``.

``true_value`` is the paper's scalar fault signal at the last ``apply``: the
profile value f(t) before the channel weights for profiled kinds (``fa``,
``fs``), ``rate * (t - start)`` for drift, ``magnitude`` or 0 for
intermittent, and for the kinds without a scalar signal the deviation
(faulted - clean) on the first channel.

Actuator kinds (u: this channel's input as it reaches the fault, w: its weight,
f = profile(t)), the weights being the fault distribution of the papers (the
D / E column, e.g. seed 004 eq. (1)):

===================== ==================================================
bias                  u + w f
loss_of_effectiveness u (1 - w f)          (f: the lost fraction)
gain                  u w f                (f: the gain)
lock                  u at the first active instant, held
float                 0
hard_over             from u at onset towards ``limit`` at ``rate`` > 0, then ``limit``
drift                 u + w rate (t - start), ``rate`` > 0 (negative weight: downward)
intermittent          u + w magnitude while on: ``period``/``duty`` (on for the
                      first duty*period of every period after start) or
                      ``windows`` = [[on, off], ...] in absolute time
===================== ==================================================

No method allocates numpy arrays: channels and weights are kept as tuples of
Python scalars, because for the 1-4 channels of these plants a Python loop
over scalar element access is faster than fancy indexing (which allocates).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass

import numpy as np

from mjfault.errors import ConfigError
from mjfault.spec import as_float, get_float

from .profiles import make_profile
from .registry import PORTS, register_fault

__all__ = [
    "FaultCommon", "Fault", "ChannelFault", "ProfiledFault", "Bias", "LossOfEffectiveness", "Gain",
    "Drift", "Freeze", "Float", "HardOver", "Intermittent", "ACTUATOR_KINDS", "FaultRows",
]


@dataclass(frozen=True)
class FaultCommon:
    """The keys every fault table shares, validated by ``make_fault``."""

    name: str
    port: str
    kind: str
    start: float
    end: float
    plants: tuple[str, ...]
    where: str
    channels: tuple[str, ...] = ()
    index: tuple[int, ...] = ()  # position of each channel in the port vector
    weights: tuple[float, ...] = ()


class Fault:
    """What every fault has. Subclasses declare their own keys.

    keys : kind-specific keys allowed in the table
    required : the subset of ``keys`` that must be present
    uses_weights : whether ``weights`` means something for this kind
    """

    keys: frozenset[str] = frozenset()
    required: tuple[str, ...] = ()
    uses_weights = False
    trigger = None  # a Trigger (mjfault.faults.triggers) moves start/end/episode during a run

    def __init__(self, common: FaultCommon, spec: dict):
        self.name = common.name
        self.port = common.port
        self.kind = common.kind
        self.start = common.start
        self.end = common.end
        self.plants = common.plants
        self.where = common.where
        self.active = False
        self.true_value = 0.0
        self._rng: np.random.Generator | None = None

    def reset(self, rng: np.random.Generator) -> None:
        """Forget the episode state; ``rng`` is this fault's own generator."""
        self._rng = rng
        self.active = False
        self.true_value = 0.0
        self._clear()

    def _clear(self) -> None:
        pass

    def restart(self) -> None:
        """A triggered fault's next episode begins (a re-armed trigger fired again): forget what
        the last episode held at its onset. The default keeps everything (a kind that records
        history while idle, ``delay``, needs it at the new onset too)."""

    def is_active(self, t: float) -> bool:
        return self.start <= t < self.end

    @classmethod
    def rows(cls, faults, times) -> "FaultRows | str":
        """The batched engine's form of this fault in N runs (one instance per run, the same
        kind and channels), over the control instants ``times`` (Python floats); or why
        there is none (the batch then runs its control instants run by run)."""
        return f"fault kind {cls.__name__} has no batched form"

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(name={self.name!r}, port={self.port!r}, kind={self.kind!r}, "
                f"start={self.start!r}, end={self.end!r})")


class ChannelFault(Fault):
    """A fault on some channels of the actuator or sensor vector."""

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        self.channels = common.channels
        self.index = common.index
        self.weights = common.weights
        self._iw = tuple(zip(common.index, common.weights))
        self._i0 = common.index[0]

    def __init_subclass__(cls, **kwargs):
        # A kind without an ``_idle`` of its own keeps the ``apply`` that does not call it (the
        # call of the no-op would cost ~30 ns per inactive control step); one with it gets
        # ``_apply_recording``. A kind that writes its own ``apply`` is left alone.
        super().__init_subclass__(**kwargs)
        templates = (ChannelFault.apply, ChannelFault._apply_recording)
        if cls.apply in templates:
            cls.apply = templates[cls._idle is not ChannelFault._idle]

    def apply(self, signal: np.ndarray, t: float) -> None:
        """Act on ``signal`` in place at time ``t`` (once per control step).

        Active (``start <= t < end``): ``true_value = self._act(signal, t)``;
        inactive: ``signal`` untouched (unless the kind's ``_idle`` records
        it), ``true_value = 0``. ``active`` says which, after the call; if
        ``_act`` raises, neither attribute changes.
        """
        if self.start <= t < self.end:
            self.true_value = self._act(signal, t)
            self.active = True
        else:
            self.active = False
            self.true_value = 0.0

    def _apply_recording(self, signal: np.ndarray, t: float) -> None:
        """``apply`` of the kinds with an ``_idle`` (see ``__init_subclass__``): the same, and
        ``_idle(signal, t)`` while inactive."""
        if self.start <= t < self.end:
            self.true_value = self._act(signal, t)
            self.active = True
        else:
            self._idle(signal, t)
            self.active = False
            self.true_value = 0.0

    def _act(self, signal: np.ndarray, t: float) -> float:  # pragma: no cover - interface
        """The kind's formula on its channels of ``signal`` (in place); returns ``true_value``."""
        raise NotImplementedError

    def _idle(self, signal: np.ndarray, t: float) -> None:
        """Called instead of ``_act`` while inactive; must not change ``signal``.

        For kinds that record history at every step (``delay``,
        ``dropout(hold)``); the default does nothing.
        """

    def __repr__(self) -> str:
        return super().__repr__()[:-1] + f", channels={self.channels!r})"


class ProfiledFault(ChannelFault):
    keys = frozenset({"profile"})
    required = ("profile",)
    uses_weights = True

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        self.profile = make_profile(spec["profile"], f"{common.where}.profile")


    @classmethod
    def rows(cls, faults, times):
        if getattr(cls, "_row", None) is None:
            return super().rows(faults, times)
        values = [f.profile.sample(times, f.start, f.end) for f in faults]
        return FaultRows(faults, times, cls._row, values, [f.weights for f in faults])


class FaultRows:
    """A fault of N runs as rows: ``apply(k, signal)`` on (N, channels) arrays at instant k.

    What a run's fault does at each instant is fixed before the run: whether it acts
    (``start <= t < end``), the value ``f`` it applies there (a profile of t, or a draw
    of its own generator, in the single run's order) and its weights; ``op(column, w, f)``
    is the kind's formula on one channel, the same float operations as its ``_act``.
    """

    def __init__(self, faults, times, op, values, weights):
        f0 = faults[0]
        for f in faults:
            if type(f) is not type(f0) or f.index != f0.index:
                raise ValueError("the runs' faults differ in kind or channels")
        self.index, self.i0, self.op = f0.index, f0._i0, op
        self.on = np.array([[f.start <= t < f.end for f in faults] for t in times])
        self.episode = np.array([[f.episode[0] <= t < f.episode[1] for f in faults] for t in times])
        v = np.asarray(values, dtype=float)
        self.values = v.T if v.ndim == 2 else np.moveaxis(v, 0, 1)  # (n, N) or (n, N, channels)
        self.w = np.array(weights, dtype=float)  # (N, channels)
        self.true_value = np.zeros(len(faults))
        # channels once each: all of them in one operation (elementwise, so the same numbers)
        idx = list(self.index)
        self._cols = None if len(set(idx)) != len(idx) else (
            slice(idx[0], idx[-1] + 1) if idx == list(range(idx[0], idx[0] + len(idx))) else idx)
        self.values_2d = self.values if self.values.ndim == 3 else self.values[:, :, None]
        self.any_on, self.all_on = self.on.any(axis=1), self.on.all(axis=1)

    def apply(self, k: int, signal: np.ndarray) -> None:
        if not self.any_on[k]:  # acting in no run: nothing changes
            self.true_value[:] = 0.0
            return
        on, f = self.on[k], self.values[k]
        clean0 = signal[:, self.i0].copy()
        if self._cols is None:
            for c, i in enumerate(self.index):
                col = signal[:, i]
                fc = f if f.ndim == 1 else f[:, c]
                signal[:, i] = np.where(on, self.op(col, self.w[:, c], fc), col)
        else:
            cols = signal[:, self._cols]
            new = self.op(cols, self.w, self.values_2d[k])
            signal[:, self._cols] = new if self.all_on[k] else np.where(on[:, None], new, cols)
        self.true_value[:] = np.where(on, self._true(signal, clean0, f), 0.0)

    def _true(self, signal, clean0, f):
        return f if f.ndim == 1 else signal[:, self.i0] - clean0


class Bias(ProfiledFault):
    """Additive fault, signal + w f(t) (seed 000 eq. (88)-(89), seed 004 section 4)."""

    @staticmethod
    def _row(col, w, f):
        return col + w * f

    def _act(self, signal: np.ndarray, t: float) -> float:
        f = self.profile(t)
        for i, w in self._iw:
            signal[i] += w * f
        return f


class LossOfEffectiveness(ProfiledFault):
    """Multiplicative loss, signal (1 - w f(t)); f is the lost fraction."""

    @staticmethod
    def _row(col, w, f):
        return col * (1.0 - w * f)

    def _act(self, signal: np.ndarray, t: float) -> float:
        f = self.profile(t)
        for i, w in self._iw:
            signal[i] *= 1.0 - w * f
        return f


class Gain(ProfiledFault):
    """Multiplicative gain, signal * (w f(t)); f is the gain."""

    @staticmethod
    def _row(col, w, f):
        return col * (w * f)

    def _act(self, signal: np.ndarray, t: float) -> float:
        f = self.profile(t)
        for i, w in self._iw:
            signal[i] *= w * f
        return f


def _rate_with_hint(spec: dict, where: str, hint: str) -> float:
    try:
        return get_float(spec, "rate", where, lo=0.0, lo_open=True)
    except ConfigError as e:
        raise ConfigError(f"{e}; {hint}") from None


class Drift(ChannelFault):
    """Linear drift from the fault's start, signal + w rate (t - start)."""

    keys = frozenset({"rate"})
    required = ("rate",)
    uses_weights = True

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        self.rate = _rate_with_hint(spec, common.where, "for a decreasing drift give a negative weight")

    def _act(self, signal: np.ndarray, t: float) -> float:
        f = self.rate * (t - self.start)
        for i, w in self._iw:
            signal[i] += w * f
        return f


class Freeze(ChannelFault):
    """``lock`` (actuator) / ``stuck`` (sensor): the value at the first active instant, held."""

    def _clear(self) -> None:
        self._held: list | None = None

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        self._clear()

    def restart(self) -> None:
        self._clear()  # a new episode holds the value at its own onset

    def _act(self, signal: np.ndarray, t: float) -> float:
        clean0 = signal[self._i0]
        held = self._held
        if held is None:
            held = self._held = [signal[i] for i in self.index]
        for c, i in enumerate(self.index):
            signal[i] = held[c]
        return float(signal[self._i0] - clean0)


class Float(ChannelFault):
    """Floating actuator (disconnected): the plant receives 0."""

    def _act(self, signal: np.ndarray, t: float) -> float:
        clean0 = signal[self._i0]
        for i in self.index:
            signal[i] = 0.0
        return float(0.0 - clean0)


class HardOver(ChannelFault):
    """Runaway: from the value at onset towards ``limit`` at ``rate`` [unit/s], then held there.

    ``limit`` is one number or one per channel. The ramp starts at the first
    active instant t_on: v = u_on + sign(limit - u_on) min(rate (t - t_on), |limit - u_on|).
    """

    keys = frozenset({"limit", "rate"})
    required = ("limit", "rate")

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        where = common.where
        self.rate = _rate_with_hint(spec, where, "hard_over moves towards 'limit' at this speed")
        limit = spec["limit"]
        if isinstance(limit, list):
            if len(limit) != len(self.index):
                raise ConfigError(f"{where}: key 'limit' = {limit!r} has {len(limit)} entries but "
                                  f"'channels' has {len(self.index)}")
            self.limit = tuple(as_float(v, f"limit[{k}]", where) for k, v in enumerate(limit))
        else:
            self.limit = (as_float(limit, "limit", where),) * len(self.index)
        self._clear()

    def _clear(self) -> None:
        self._onset: list | None = None
        self._t_on = 0.0

    def restart(self) -> None:
        self._clear()  # a new episode runs away from the value at its own onset

    def _act(self, signal: np.ndarray, t: float) -> float:
        clean0 = signal[self._i0]
        if self._onset is None:
            self._onset = [float(signal[i]) for i in self.index]
            self._t_on = t
        travel = self.rate * (t - self._t_on)
        for c, i in enumerate(self.index):
            u0, lim = self._onset[c], self.limit[c]
            signal[i] = min(u0 + travel, lim) if u0 <= lim else max(u0 - travel, lim)
        return float(signal[self._i0] - clean0)


class Intermittent(ChannelFault):
    """On/off additive fault, signal + w magnitude while on.

    Either ``period`` and ``duty`` (on during the first duty*period of every
    period counted from ``start``) or ``windows`` = [[on, off], ...] (absolute
    times, increasing, not overlapping; on for on <= t < off).
    """

    keys = frozenset({"magnitude", "period", "duty", "windows"})
    required = ("magnitude",)
    uses_weights = True

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        where = common.where
        self.magnitude = get_float(spec, "magnitude", where)
        periodic = "period" in spec or "duty" in spec
        if periodic == ("windows" in spec):
            raise ConfigError(f"{where}: give either 'period' and 'duty' or 'windows' "
                              f"(got period = {spec.get('period')!r}, duty = {spec.get('duty')!r}, "
                              f"windows = {spec.get('windows')!r})")
        if periodic:
            self.period = get_float(spec, "period", where, lo=0.0, lo_open=True)
            self.duty = get_float(spec, "duty", where, lo=0.0, lo_open=True, hi=1.0)
            self._on_time = self.duty * self.period
            self._edges: list[float] | None = None
        else:
            windows = spec["windows"]
            if not isinstance(windows, list) or not windows:
                raise ConfigError(f"{where}: key 'windows' = {windows!r} must be a non-empty list of [on, off] pairs")
            edges: list[float] = []
            for k, pair in enumerate(windows):
                if not isinstance(pair, list) or len(pair) != 2:
                    raise ConfigError(f"{where}: key 'windows[{k}]' = {pair!r} must be a pair [on, off]")
                for j, v in enumerate(pair):
                    x = as_float(v, f"windows[{k}][{j}]", where)
                    if edges and x <= edges[-1]:
                        raise ConfigError(f"{where}: key 'windows' = {windows!r} must be increasing and "
                                          f"not overlapping (windows[{k}][{j}] = {v!r} <= {edges[-1]!r})")
                    edges.append(x)
            self._edges = edges
            self.period = self.duty = math.nan

    def is_on(self, t: float) -> bool:
        if self._edges is not None:
            # An odd count of edges <= t means t is inside an [on, off) window.
            return bisect_right(self._edges, t) % 2 == 1
        return (t - self.start) % self.period < self._on_time

    def _act(self, signal: np.ndarray, t: float) -> float:
        if not self.is_on(t):
            return 0.0
        f = self.magnitude
        for i, w in self._iw:
            signal[i] += w * f
        return f


register_fault("actuator", "bias")(Bias)
register_fault("actuator", "loss_of_effectiveness")(LossOfEffectiveness)
register_fault("actuator", "gain")(Gain)
register_fault("actuator", "lock")(Freeze)
register_fault("actuator", "float")(Float)
register_fault("actuator", "hard_over")(HardOver)
register_fault("actuator", "drift")(Drift)
register_fault("actuator", "intermittent")(Intermittent)
ACTUATOR_KINDS = PORTS["actuator"]  # (kind -> class; the injector reads PORTS)
