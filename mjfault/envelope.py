"""The operating envelope: where a run still counts as one that worked.

A scenario's ``[envelope]`` table bounds what the true plant may do::

    [envelope]
    outputs = { pitch = [-30.0, 30.0], alpha = [-10.0, 15.0] }   # clean sensors, their units
    states = { theta_l = [-3.2, 3.2] }                           # true states
    saturation = { elevator = 0.5 }      # at most this fraction of the window at the limit
    saturation_window = 1.0              # [s], default 1.0

A bound may be given per plant kind, ``p1 = { mujoco = [1e5, 2.5e7] }`` (a kind without it has
no such bound; a channel named for every kind must exist on every kind). At every control
instant t_k the true state and the clean outputs (before any sensor fault: the plant, not what
is measured) are held to their bounds, both ends included, and each actuator in ``saturation``
to its limit: the command the plant is handed (``u_applied``) counts as at the limit when it is
within 1e-9 of the range of the plant's ``input_limits()`` of an end or beyond it, and the run
leaves the envelope when, over the last ``saturation_window`` seconds (a whole window, so not
before t = window - control_dt), more than that fraction of the instants were at the limit. An
input the plant does not limit (the nominal plants' ideal actuators) cannot saturate.

A run that leaves the envelope stops there with status ``lost_control``
(:class:`~mjfault.errors.LostControl`: the time, the channel and the bound) and keeps what it
simulated, whose metrics are computed on the samples it has; tables, reports and recordings
show such runs apart. The gymnasium environments' safe set is the same envelope. A scenario
without the table has no envelope (only the divergence checks of the runner).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from mjfault.errors import ConfigError
from mjfault.kernels import compiled
from mjfault.kinds import PLANT_KINDS
from mjfault.limits import DIVERGENCE_BOUND

__all__ = ["ENVELOPE_KEYS", "Envelope", "as_json", "validate_envelope"]

ENVELOPE_KEYS = ("outputs", "states", "saturation", "saturation_window")
# a command within this fraction of its range of a limit sits at the limit
AT_LIMIT = 1e-9


def _per_kind(value, here: str, check):
    """``value`` or ``{kind: value}``, each checked by ``check(value, where)``."""
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(PLANT_KINDS))
        if unknown or not value:
            raise ConfigError(f"{here} = {dict(value)!r}; allowed: a value, or a table with keys among "
                              f"{', '.join(PLANT_KINDS)}")
        return {kind: check(v, f"{here}.{kind}") for kind, v in value.items()}
    return check(value, here)


def _bounds(value, here: str) -> list[float]:
    # (None: no bound on that side, as JSON writes an infinite one: a recording's meta)
    ok = (isinstance(value, list) and len(value) == 2
          and all(v is None or isinstance(v, (int, float)) and not isinstance(v, bool) for v in value))
    if ok:
        low = -math.inf if value[0] is None else float(value[0])
        high = math.inf if value[1] is None else float(value[1])
        ok = not (math.isnan(low) or math.isnan(high)) and low < high
    if not ok:
        raise ConfigError(f"{here} = {value!r}; allowed: [low, high] with low < high (numbers, in the "
                          "channel's unit; -inf or inf for no bound on that side)")
    return [low, high]


def _fraction(value, here: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
        raise ConfigError(f"{here} = {value!r}; allowed: a fraction 0 <= f < 1 of the saturation window")
    return float(value)


def validate_envelope(table, where: str) -> dict:
    """The ``[envelope]`` table checked for shape and ranges (which channels exist is the plant's,
    checked when a session is built)."""
    here = f"{where}: envelope"
    if not isinstance(table, Mapping):
        raise ConfigError(f"{here} = {table!r}; allowed: a table with keys {', '.join(ENVELOPE_KEYS)}")
    unknown = sorted(set(table) - set(ENVELOPE_KEYS))
    if unknown:
        raise ConfigError(f"{here}: unknown key {unknown[0]!r}; allowed: {', '.join(ENVELOPE_KEYS)}")
    out: dict = {}
    for group in ("outputs", "states", "saturation"):
        entries = table.get(group, {})
        if not isinstance(entries, Mapping):
            raise ConfigError(f"{here}.{group} = {entries!r}; allowed: a table channel -> "
                              + ("fraction" if group == "saturation" else "[low, high]"))
        check = _fraction if group == "saturation" else _bounds
        out[group] = {str(name): _per_kind(value, f"{here}.{group}.{name}", check)
                      for name, value in entries.items()}
    window = table.get("saturation_window", 1.0)
    if isinstance(window, bool) or not isinstance(window, (int, float)) or not (
            math.isfinite(window) and window > 0.0):
        raise ConfigError(f"{here}.saturation_window = {window!r}; allowed: a finite number of seconds > 0 "
                          "(a run shorter than it never fills a window)")
    out["saturation_window"] = float(window)
    return out


def as_json(table: dict) -> dict:
    """The validated table with an infinite bound as None (JSON has no inf)."""
    def side(v):
        return None if isinstance(v, float) and math.isinf(v) else v

    out = dict(table)
    for group in ("outputs", "states"):
        out[group] = {name: ({kind: [side(v) for v in b] for kind, b in value.items()}
                             if isinstance(value, dict) else [side(v) for v in value])
                      for name, value in table.get(group, {}).items()}
    return out


def _for_kind(value, kind: str):
    """The entry's value for ``kind``, or None where it is given for other kinds only."""
    if isinstance(value, dict):
        return value.get(kind)
    return value


class Envelope:
    """The envelope of one run on one plant (its channels resolved to columns). ``check(k, ...)``
    runs the compiled check of instant k over a batch's rows (a single run is one row)."""

    def __init__(self, table: dict | None, where: str, plant, control_dt: float):
        table = table or {"outputs": {}, "states": {}, "saturation": {}, "saturation_window": 1.0}
        kind = plant.kind
        self.table = table
        self.labels: list[tuple[str, str, float, float]] = []  # (group, name, low, high) per bound
        columns = {"states": [], "outputs": []}
        for group, names in (("states", plant.state_names), ("outputs", plant.output_names)):
            for name, value in table[group].items():
                bound = _for_kind(value, kind)
                if bound is None:
                    continue
                if name not in names:
                    raise ConfigError(f"{where}: envelope.{group}.{name}: plant {plant.plant_name!r} ({kind}) "
                                      f"has no such {group[:-1]}; its {group}: {', '.join(names)} (give the "
                                      f"bound per kind, {{{kind} = ...}}, where the kinds differ)")
                columns[group].append((names.index(name), bound))
                self.labels.append((group[:-1], name, bound[0], bound[1]))
        self.state_idx = np.array([c for c, _ in columns["states"]], dtype=np.int64)
        self.state_lo = np.array([b[0] for _, b in columns["states"]], dtype=float)
        self.state_hi = np.array([b[1] for _, b in columns["states"]], dtype=float)
        self.output_idx = np.array([c for c, _ in columns["outputs"]], dtype=np.int64)
        self.output_lo = np.array([b[0] for _, b in columns["outputs"]], dtype=float)
        self.output_hi = np.array([b[1] for _, b in columns["outputs"]], dtype=float)
        low, high = plant.input_limits()
        sat = []
        for name, value in table["saturation"].items():
            fraction = _for_kind(value, kind)
            if fraction is None:
                continue
            if name not in plant.input_names:
                raise ConfigError(f"{where}: envelope.saturation.{name}: plant {plant.plant_name!r} ({kind}) "
                                  f"has no such input; its inputs: {', '.join(plant.input_names)}")
            j = plant.input_names.index(name)
            if not (math.isfinite(low[j]) and math.isfinite(high[j])):
                continue  # an ideal actuator (no limit) cannot sit at one
            sat.append((j, float(low[j]), float(high[j]), fraction))
        self.sat_idx = np.array([s[0] for s in sat], dtype=np.int64)
        tol = [AT_LIMIT * (s[2] - s[1]) for s in sat]
        self.sat_lo = np.array([s[1] + t for s, t in zip(sat, tol)], dtype=float)
        self.sat_hi = np.array([s[2] - t for s, t in zip(sat, tol)], dtype=float)
        self.window_s = table["saturation_window"]
        self.window = max(1, int(round(self.window_s / control_dt)))
        # more than this many instants of the window at the limit leave the envelope
        self.sat_max = np.array([math.floor(s[3] * self.window + 1e-9) for s in sat], dtype=np.int64)
        self.sat_names = [plant.input_names[s[0]] for s in sat]
        self.sat_fraction = [s[3] for s in sat]
        self.active = bool(self.labels or sat)

    def describe(self, units: Mapping[str, str]) -> str:
        """One line: the bounds and the saturation limits, with units."""
        def bound(lo, hi):
            if math.isinf(hi):
                return f">= {lo:g}"
            return f"<= {hi:g}" if math.isinf(lo) else f"in [{lo:g}, {hi:g}]"

        parts = [f"{name} {bound(lo, hi)}" + (f" {units[name]}" if units.get(name) else "")
                 for _, name, lo, hi in self.labels]
        parts += [f"{name} at its limit for at most {f:.0%} of any {self.window_s:g} s"
                  for name, f in zip(self.sat_names, self.sat_fraction)]
        return "; ".join(parts) or "none"

    @property
    def bounded(self) -> bool:
        return bool(self.labels)

    @property
    def saturating(self) -> bool:
        return bool(self.sat_names)

    def rows(self, n: int, N: int):
        """The per-run arrays of the checks: at-limit flags (n, N, saturating inputs), counts in the
        window (N, ...), the verdict per run (N,)."""
        return (np.zeros((n, N, self.sat_idx.shape[0]), dtype=np.bool_),
                np.zeros((N, self.sat_idx.shape[0]), dtype=np.int64), np.zeros(N, dtype=np.int64))

    def check_bounds(self, k: int, state, y_clean, out) -> None:
        """Instant k's sensed state and clean outputs over the rows of (n, N, .) arrays: ``out[r]``
        = 1 where run r is outside a bound (a NaN is left to the divergence checks)."""
        bounds_rows(k, state, y_clean, self.state_idx, self.state_lo, self.state_hi, self.output_idx,
                    self.output_lo, self.output_hi, out)

    def check_saturation(self, k: int, u_applied, flags, counts, out) -> None:
        """Instant k's applied inputs over the rows: ``out[r]`` = 2 where an actuator of run r sat at
        its limit for too much of the window."""
        saturation_rows(k, u_applied, self.sat_idx, self.sat_lo, self.sat_hi, self.window, self.sat_max,
                        flags, counts, out)

    def why(self, k: int, t: float, state, y_clean, u_applied, flags, units: Mapping[str, str]):
        """(channel, message) of a run that left the envelope at instant k (its (n, .) arrays and
        at-limit flags (n, m)), the first bound in the table's order, then the actuators."""
        for (group, name, lo, hi), j, values in self._bound_columns(state, y_clean, k):
            if abs(values[j]) <= DIVERGENCE_BOUND and (values[j] < lo or values[j] > hi):
                unit = f" {units[name]}" if units.get(name) else ""
                return (f"{group} {name}", f"{group} {name} = {float(values[j])!r}{unit} is outside "
                        f"[{lo:g}, {hi:g}]{unit}")
        start = max(0, k - self.window + 1)
        for c, name in enumerate(self.sat_names):
            count = int(flags[start:k + 1, c].sum())
            if count > self.sat_max[c]:
                return (f"input {name}", f"input {name} was at its limit for {count} of the last "
                        f"{self.window} instants ({count / self.window:.1%}; allowed: at most "
                        f"{self.sat_fraction[c]:.0%})")
        return None

    def _bound_columns(self, state, y_clean, k):
        s = o = 0
        for label in self.labels:
            if label[0] == "state":
                yield label, int(self.state_idx[s]), state[k]
                s += 1
            else:
                yield label, int(self.output_idx[o]), y_clean[k]
                o += 1


@compiled
def bounds_rows(k, state, y, s_idx, s_lo, s_hi, y_idx, y_lo, y_hi, out):
    """``out[r]`` = 1 where run r is outside a bound at instant k, else 0. A NaN, an Inf or a
    value past the divergence bound is no loss of control but a divergence: the runner's own
    check reports it at the same instant."""
    for r in range(state.shape[1]):
        code = 0
        for j in range(s_idx.shape[0]):
            v = state[k, r, s_idx[j]]
            if abs(v) <= DIVERGENCE_BOUND and (v < s_lo[j] or v > s_hi[j]):
                code = 1
        for j in range(y_idx.shape[0]):
            v = y[k, r, y_idx[j]]
            if abs(v) <= DIVERGENCE_BOUND and (v < y_lo[j] or v > y_hi[j]):
                code = 1
        out[r] = code


@compiled
def saturation_rows(k, u, a_idx, a_lo, a_hi, window, a_max, flags, counts, out):
    """``out[r]`` = 2 where an actuator of run r sat at its limit for more than ``a_max`` of the
    last ``window`` instants (a whole window: from k = window - 1), else 0. ``flags[k]`` and
    ``counts`` carry the saturation over instants (exact integers, the same whatever the batch)."""
    for r in range(u.shape[1]):
        code = 0
        for j in range(a_idx.shape[0]):
            v = u[k, r, a_idx[j]]
            at = v >= a_hi[j] or v <= a_lo[j]
            flags[k, r, j] = at
            counts[r, j] += 1 if at else 0
            if k >= window and flags[k - window, r, j]:
                counts[r, j] -= 1
            if k >= window - 1 and counts[r, j] > a_max[j]:
                code = 2
        out[r] = code
