"""The fault distribution an environment draws each episode's faults from.

An episode draws, from the environment's generator (seeded by ``reset(seed=...)``):

1. healthy or not: no fault with probability ``healthy``;
2. otherwise one candidate (uniformly): a named fault at a port and on channels (the other
   candidates are in the episode too, never acting: every episode has the same faults by name);
3. its shape (uniformly over ``shapes``): ``"abrupt"``, a step of the magnitude from the
   onset on, or ``"incipient"``, ``m (1 - exp(-(t - onset) / tau))`` with tau uniform in
   ``tau`` (both ``kind = "bias"`` faults of :mod:`mjfault.faults`);
4. its magnitude: uniform in the candidate's [low, high], with a random sign where ``signed``;
5. its onset: uniform in ``onset`` [s]; the fault then lasts to the end of the episode.

The drawn fault becomes a ``[[faults]]`` table of the scenario (validated like the file), next
to the scenario's sensor noise (``keep`` kinds), so it acts on the plant exactly as a scenario's
fault does. ``faults = "scenario"`` keeps the scenario's own faults instead (no draw).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from mjfault.errors import ConfigError

__all__ = ["FaultCandidate", "FaultDistribution"]


@dataclass(frozen=True)
class FaultCandidate:
    """One fault an episode may get: its ``name`` (the name the observers estimate it by),
    ``port`` (``"actuator"`` or ``"sensor"``), ``channels`` (the plant's input or output names;
    a mapping plant kind -> channels where the kinds differ, e.g. the paper's fault input of
    a nominal plant) and its magnitude range (the channels' units)."""

    name: str
    port: str
    channels: tuple[str, ...] | Mapping[str, tuple[str, ...]]
    low: float
    high: float
    signed: bool = True
    # the fault's direction over its channels (the ``weights`` of a fault table), per kind like
    # ``channels``; None: 1 on every channel
    weights: tuple[float, ...] | Mapping[str, tuple[float, ...]] | None = None

    def channels_for(self, plant_kind: str) -> list[str]:
        if isinstance(self.channels, Mapping):
            return list(self.channels[plant_kind])
        return list(self.channels)

    def weights_for(self, plant_kind: str) -> list[float] | None:
        if isinstance(self.weights, Mapping):
            return [float(w) for w in self.weights[plant_kind]]
        return None if self.weights is None else [float(w) for w in self.weights]

    def describe(self, units: Mapping[str, str] | None = None) -> str:
        channels = self.channels_for("mujoco")
        weights = self.weights_for("mujoco")
        unit = ((units or {}).get(channels[0], "") if weights is None
                else f"x weights ({', '.join(f'{w:g}' for w in weights)})")
        size = f"{'±' if self.signed else ''}[{self.low:g}, {self.high:g}] {unit}".rstrip()
        return f"{self.name}: {self.port} {'/'.join(channels)}, {size}"


@dataclass(frozen=True)
class FaultDistribution:
    """Module docstring. ``onset`` and ``tau`` in seconds."""

    candidates: tuple[FaultCandidate, ...]
    onset: tuple[float, float]
    healthy: float = 0.2
    shapes: tuple[str, ...] = ("abrupt", "incipient")
    tau: tuple[float, float] = (0.2, 2.0)
    keep: tuple[str, ...] = field(default=("noise",))

    def __post_init__(self):
        if not self.candidates:
            raise ConfigError("FaultDistribution: candidates is empty; allowed: at least one FaultCandidate")
        if not 0.0 <= self.healthy <= 1.0:
            raise ConfigError(f"FaultDistribution: healthy = {self.healthy!r}; allowed: a probability in [0, 1]")
        bad = [s for s in self.shapes if s not in ("abrupt", "incipient")]
        if bad or not self.shapes:
            raise ConfigError(f"FaultDistribution: shapes = {self.shapes!r}; allowed: 'abrupt', 'incipient'")
        for what, (lo, hi) in (("onset", self.onset), ("tau", self.tau)):
            if not 0.0 <= lo <= hi:
                raise ConfigError(f"FaultDistribution: {what} = {(lo, hi)!r}; allowed: 0 <= low <= high")
        for c in self.candidates:
            if c.port not in ("actuator", "sensor") or not 0.0 <= c.low <= c.high:
                raise ConfigError(f"FaultDistribution: candidate {c.name!r}: port {c.port!r}, range "
                                  f"[{c.low!r}, {c.high!r}]; allowed: actuator or sensor, 0 <= low <= high")

    def draw(self, rng: np.random.Generator, plant_kind: str, duration: float) -> list[dict]:
        """This episode's fault tables, in the draw order of the module docstring (the same
        generator state gives the same tables): one per candidate, in candidate order, the
        drawn one acting from its onset, the others never (their start is past the run), so
        every episode has the same faults by name and channel (``info["faults"]`` has the same
        keys, and the runs of a batch share their structure)."""
        tables = [self._table(c, plant_kind, duration + 1.0, {"kind": "step", "value": 0.0})
                  for c in self.candidates]
        if rng.random() < self.healthy:
            return tables
        i = int(rng.integers(len(self.candidates)))
        c = self.candidates[i]
        shape = self.shapes[int(rng.integers(len(self.shapes)))]
        magnitude = float(rng.uniform(c.low, c.high))
        if c.signed and rng.random() < 0.5:
            magnitude = -magnitude
        onset = min(float(rng.uniform(*self.onset)), duration)
        if shape == "abrupt":
            profile = {"kind": "step", "value": magnitude}
        else:
            profile = {"kind": "exponential", "value": magnitude, "tau": float(rng.uniform(*self.tau)),
                       "t0": onset}
        tables[i] = self._table(c, plant_kind, onset, profile)
        return tables

    @staticmethod
    def shape_of(table: dict) -> str | None:
        """The shape of a fault table in the words of ``shapes``: ``"abrupt"`` (its profile
        kind ``step``), ``"incipient"`` (kind ``exponential``); None for a candidate not drawn (a
        zero step after the episode's end) and for a scenario's own fault of another profile kind
        (``faults="scenario"``: sine, piecewise, ...)."""
        profile = table.get("profile") or {}
        if profile.get("kind") == "exponential":
            return "incipient"
        return "abrupt" if profile.get("kind") == "step" and profile.get("value") else None

    @staticmethod
    def _table(c: FaultCandidate, plant_kind: str, start: float, profile: dict) -> dict:
        # (this episode's plant kind only: its channels may be that kind's, the nominal fault input)
        table = {"name": c.name, "port": c.port, "kind": "bias", "channels": c.channels_for(plant_kind),
                 "start": start, "profile": profile, "plants": [plant_kind]}
        weights = c.weights_for(plant_kind)
        if weights is not None:
            table["weights"] = weights
        return table

    @staticmethod
    def acting(tables: list[dict], duration: float) -> list[dict]:
        """The tables of ``draw`` that act within a run of ``duration``."""
        return [t for t in tables if t["start"] <= duration]

    def describe(self, units: Mapping[str, str] | None = None) -> str:
        """One line for the README's table (``units``: channel -> unit)."""
        faults = "; ".join(c.describe(units) for c in self.candidates)
        return (f"healthy with p = {self.healthy:g}, else one of {faults}; {' or '.join(self.shapes)}; "
                f"onset uniform in [{self.onset[0]:g}, {self.onset[1]:g}] s")
