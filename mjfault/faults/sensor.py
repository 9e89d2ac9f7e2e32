"""Sensor-port fault kinds.

They act between ``data.sensordata`` (the clean output y) and what the
observers and the controller see. MuJoCo adds no sensor noise itself: noise is
one of these faults.

============ ===============================================================
bias         y + w f(t)
drift        y + w rate (t - start), ``rate`` > 0
gain         y w f(t)
noise        y + w std n, n ~ N(0, 1) drawn independently per channel and sample
stuck        y at the first active instant, held
dropout      with ``probability`` (default 1) per channel and sample the sample
             is lost: ``mode = "nan"`` delivers NaN, ``"hold"`` repeats the
             last delivered value
delay        the value ``samples`` (N >= 1) control steps earlier; while fewer
             than N earlier samples exist, the earliest one
quantization q round(y / q), ``step`` q > 0 (round half to even, as numpy)
spikes       with ``probability`` per channel and sample, y + w amplitude s,
             s = +1 or -1 with equal probability
============ ===============================================================

Random kinds draw only from the fault's own generator (given by ``reset``),
a fixed number of variates per active sample (one per channel; two for
spikes; none for dropout with probability 1), so their stream depends on
nothing but the seed and the fault's position among the declared faults.

``delay`` and ``dropout(hold)`` record their input at every call, active or
not, so that at onset the earlier samples exist; they still leave the
vector untouched while inactive.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.errors import ConfigError
from mjfault.limits import MAX_CONTROL_STEPS
from mjfault.spec import get_float, get_int, get_str

from .actuator import Bias, ChannelFault, Drift, FaultCommon, FaultRows, Freeze, Gain
from .registry import PORTS, register_fault

__all__ = ["Noise", "Dropout", "Delay", "Quantization", "Spikes", "SENSOR_KINDS"]


NOISE_BLOCK = 256  # samples of noise drawn at once


class Noise(ChannelFault):
    """White Gaussian measurement noise, std ``w * std`` on each channel."""

    keys = frozenset({"std"})
    required = ("std",)
    uses_weights = True

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        self.std = get_float(spec, "std", common.where, lo=0.0, lo_open=True)
        self._scale = tuple((i, w * self.std) for i, w in self._iw)
        self._clear()

    def _clear(self) -> None:
        self._block: list = []  # the next samples' draws, drawn NOISE_BLOCK samples at a time
        self._next = 0

    @classmethod
    def rows(cls, faults, times):
        # the draws of a whole run at once: its generator gives the same numbers as one
        # standard_normal(channels) per active sample (the single run's order)
        n, nch = len(times), len(faults[0].index)
        draws = np.zeros((len(faults), n, nch))
        for j, f in enumerate(faults):
            on = [f.start <= t < f.end for t in times]
            draws[j, on] = f._rng.standard_normal((sum(on), nch))
        return FaultRows(faults, times, _noise_row, draws, [[w * f.std for _, w in f._iw] for f in faults])

    def _act(self, signal: np.ndarray, t: float) -> float:
        # a generator fills an array in order, so a block of samples is the same numbers as
        # one standard_normal(channels) per sample; the fault's generator serves nothing else
        k = self._next
        if k == len(self._block):
            self._block = self._rng.standard_normal((NOISE_BLOCK, len(self.index))).tolist()
            k = 0
        self._next = k + 1
        # Python floats: element access on a list is ~5x cheaper than on an ndarray.
        draw = self._block[k]
        clean0 = signal[self._i0]
        for (i, s), n in zip(self._scale, draw):
            signal[i] += s * n
        return float(signal[self._i0] - clean0)


def _noise_row(col, scale, n):
    return col + scale * n


class Dropout(ChannelFault):
    """Lost samples: NaN, or the last delivered value (``hold``)."""

    keys = frozenset({"mode", "probability"})
    required = ("mode",)

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        where = common.where
        self.mode = get_str(spec, "mode", where, choices=("nan", "hold"))
        self.probability = get_float(spec, "probability", where, 1.0, lo=0.0, lo_open=True, hi=1.0)
        self._draw = np.empty(len(self.index))
        self._all_lost = [True] * len(self.index)
        self._clear()

    def _clear(self) -> None:
        self._last: list | None = None

    def _act(self, signal: np.ndarray, t: float) -> float:
        index = self.index
        hold = self.mode == "hold"
        last = self._last
        if hold and last is None:
            # Nothing was delivered before the first sample: "holding" it keeps it.
            last = self._last = [signal[i] for i in index]
        clean0 = signal[self._i0]
        p = self.probability
        if p < 1.0:
            self._rng.random(out=self._draw)
            lost = [u < p for u in self._draw.tolist()]
        else:
            lost = self._all_lost
        for c, i in enumerate(index):
            if lost[c]:
                signal[i] = last[c] if hold else math.nan
            elif hold:
                last[c] = signal[i]
        # NaN - clean is NaN: a NaN dropout records NaN, as specified.
        return float(signal[self._i0] - clean0)

    def _idle(self, signal: np.ndarray, t: float) -> None:
        # ``hold`` delivers the last sample seen, also one seen before the fault started.
        if self.mode == "hold":
            last = self._last
            if last is None:
                self._last = [signal[i] for i in self.index]
            else:
                for c, i in enumerate(self.index):
                    last[c] = signal[i]


class Delay(ChannelFault):
    """Transport delay of ``samples`` control steps (a ring buffer per channel)."""

    keys = frozenset({"samples"})
    required = ("samples",)

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        self.samples = get_int(spec, "samples", common.where, lo=1)
        if self.samples > MAX_CONTROL_STEPS:  # (its buffer is allocated with the fault)
            raise ConfigError(f"{common.where}: key 'samples' = {self.samples}; allowed: 1..{MAX_CONTROL_STEPS} "
                              "control steps (the longest run)")
        self._size = self.samples + 1
        self._clear()

    def _clear(self) -> None:
        self._hist = [[0.0] * self._size for _ in self.index]
        self._count = 0

    def _act(self, signal: np.ndarray, t: float) -> float:
        k = self._count
        size = self._size
        slot = k % size
        # Slot (k - N) mod (N + 1) = (k + 1) mod (N + 1) is the oldest kept sample;
        # before N samples exist the buffer has not wrapped and slot 0 is the earliest.
        src = (k + 1) % size if k >= self.samples else 0
        self._count = k + 1
        clean0 = signal[self._i0]
        hist = self._hist
        for c, i in enumerate(self.index):
            h = hist[c]
            h[slot] = signal[i]
            signal[i] = h[src]
        return float(signal[self._i0] - clean0)

    def _idle(self, signal: np.ndarray, t: float) -> None:
        # Every control step is recorded, so that at onset the earlier samples exist.
        k = self._count
        slot = k % self._size
        self._count = k + 1
        hist = self._hist
        for c, i in enumerate(self.index):
            hist[c][slot] = signal[i]


class Quantization(ChannelFault):
    """Finite resolution, q round(y / q)."""

    keys = frozenset({"step"})
    required = ("step",)

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        self.step = get_float(spec, "step", common.where, lo=0.0, lo_open=True)

    def _act(self, signal: np.ndarray, t: float) -> float:
        q = self.step
        clean0 = signal[self._i0]
        for i in self.index:
            # round(x, 0) keeps NaN/Inf (round(x) would raise on them).
            signal[i] = q * round(float(signal[i]) / q, 0)
        return float(signal[self._i0] - clean0)


class Spikes(ChannelFault):
    """Random outliers of size w amplitude and random sign."""

    keys = frozenset({"probability", "amplitude"})
    required = ("probability", "amplitude")
    uses_weights = True

    def __init__(self, common: FaultCommon, spec: dict):
        super().__init__(common, spec)
        where = common.where
        self.probability = get_float(spec, "probability", where, lo=0.0, lo_open=True, hi=1.0)
        self.amplitude = get_float(spec, "amplitude", where, lo=0.0, lo_open=True)
        n = len(self.index)
        self._n = n
        # First n variates decide whether each channel spikes, the next n its sign.
        self._draw = np.empty(2 * n)
        self._scale = tuple((i, w * self.amplitude) for i, w in self._iw)

    def _act(self, signal: np.ndarray, t: float) -> float:
        self._rng.random(out=self._draw)
        draw = self._draw.tolist()
        p, n = self.probability, self._n
        clean0 = signal[self._i0]
        for c, (i, a) in enumerate(self._scale):
            if draw[c] < p:
                signal[i] += a if draw[n + c] < 0.5 else -a
        return float(signal[self._i0] - clean0)


register_fault("sensor", "bias")(Bias)
register_fault("sensor", "drift")(Drift)
register_fault("sensor", "gain")(Gain)
register_fault("sensor", "noise")(Noise)
register_fault("sensor", "stuck")(Freeze)
register_fault("sensor", "dropout")(Dropout)
register_fault("sensor", "delay")(Delay)
register_fault("sensor", "quantization")(Quantization)
register_fault("sensor", "spikes")(Spikes)
SENSOR_KINDS = PORTS["sensor"]  # (kind -> class; the injector reads PORTS)
