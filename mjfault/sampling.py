"""Sampled sweep axes: the question's uncertainty, not only the noise.

A shipped scenario's seed drives its sensor noise only; a robustness claim is about fault size,
sign, onset, initial state, operating point and mismatch. A sweep's ``[sample]`` table draws
them jointly from a seeded quasi-random design (``scipy.stats.qmc``)::

    [sample]
    n = 64                      # draws (a power of two for sobol)
    method = "sobol"            # or "lhs" (Latin hypercube), "random" (independent draws)
    seed = 7
    seeds_from = 0              # optional: draw i runs seed seeds_from + i (its own noise)
    [sample.axes]               # quoted dotted scenario paths, as in [grid]
    "faults.0.profile.value" = { uniform = [0.5, 2.0], signed = true }   # |size|, and a sign
    "faults.0.start" = { uniform = [8.0, 14.0] }
    "initial_state.pitch" = { normal = [1.0, 0.5] }                      # mean, sd
    "mismatch.mass" = { normal = [1.0, 0.05], clip = [0.8, 1.2] }        # truncated
    "mismatch.elevator_lag" = { loguniform = [0.02, 0.2] }
    "ftc" = { choice = ["none", "fault-disturbance"] }

Each axis takes one dimension of the design
(a ``signed`` axis two: the size, then the sign,
negative below one half) and maps it through its inverse CDF: ``uniform = [lo, hi]``,
``loguniform = [lo, hi]`` (0 < lo), ``normal = [mean, sd]`` (sd > 0; ``clip = [lo, hi]`` draws
from the normal truncated to it), ``choice = [v1, v2, ...]`` (equal weights), ``integers = [lo, hi]`` (lo <= k < hi, equal weights). ``seeds_from = S`` runs draw i on seed
S + i: each draw its own sensor noise, distinct seeds (a run's seed is the table's ``seed``). The
design is the
same for the same ``seed``, ``n`` and axes (scrambled Sobol' points, or a Latin hypercube), so a
resumed sweep runs the same cells; each row records its draw (``draw`` index, ``draw.<path>``
values). A distribution with no support is refused.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from mjfault.errors import ConfigError

__all__ = ["Axis", "SampleDesign", "parse_sample", "draws", "METHODS", "DISTRIBUTIONS"]

METHODS = ("sobol", "lhs", "random")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "choice", "integers")
_AXIS_KEYS = {*DISTRIBUTIONS, "signed", "clip"}
MAX_DRAWS = 1_000_000


@dataclass(frozen=True)
class Axis:
    path: str
    kind: str
    params: tuple
    signed: bool = False
    clip: tuple[float, float] | None = None

    @property
    def dimensions(self) -> int:
        return 2 if self.signed else 1


@dataclass(frozen=True)
class SampleDesign:
    n: int
    method: str
    seed: int
    axes: tuple[Axis, ...]
    seeds_from: int | None = None


def _fail(where: str, key: str, value: Any, allowed: str) -> ConfigError:
    shown = repr(value)
    return ConfigError(f"{where}: key {key!r} = {shown if len(shown) <= 80 else shown[:77] + '...'}; allowed: {allowed}")


def _numbers(value, n: int) -> bool:
    return (isinstance(value, list) and len(value) == n
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value))


def _axis(path: str, spec: Any, where: str) -> Axis:
    here = f"sample.axes.{path}"
    if not isinstance(spec, Mapping):
        raise _fail(where, here, spec, f"a table with one of {', '.join(DISTRIBUTIONS)}")
    unknown = sorted(set(spec) - _AXIS_KEYS)
    kinds = [k for k in DISTRIBUTIONS if k in spec]
    if unknown or len(kinds) != 1:
        raise _fail(where, here, dict(spec), f"exactly one of {', '.join(DISTRIBUTIONS)}, and optional "
                    "signed = true, clip = [lo, hi] (normal)")
    kind, value = kinds[0], spec[kinds[0]]
    if kind in ("uniform", "loguniform"):
        if not _numbers(value, 2) or not value[0] < value[1] or (kind == "loguniform" and value[0] <= 0):
            raise _fail(where, f"{here}.{kind}", value, "[lo, hi], finite, lo < hi" + (", 0 < lo" if kind == "loguniform"
                                                                                        else ""))
        params = (float(value[0]), float(value[1]))
    elif kind == "normal":
        if not _numbers(value, 2) or not value[1] > 0:
            raise _fail(where, f"{here}.normal", value, "[mean, sd], finite, sd > 0")
        params = (float(value[0]), float(value[1]))
    elif kind == "integers":
        ok = (isinstance(value, list) and len(value) == 2
              and all(isinstance(v, int) and not isinstance(v, bool) for v in value) and value[0] < value[1])
        if not ok:
            raise _fail(where, f"{here}.integers", value, "[lo, hi], integers, lo < hi (lo <= k < hi)")
        params = (int(value[0]), int(value[1]))
    else:
        if not isinstance(value, list) or not value:
            raise _fail(where, f"{here}.choice", value, "a non-empty list of values")
        params = tuple(value)
    clip = spec.get("clip")
    if clip is not None:
        if kind != "normal" or not _numbers(clip, 2) or not clip[0] < clip[1]:
            raise _fail(where, f"{here}.clip", clip, "[lo, hi] with lo < hi, on a normal axis")
        from scipy.stats import norm

        mass = norm.cdf(clip[1], *params) - norm.cdf(clip[0], *params)
        if not mass > 1e-12:
            raise _fail(where, f"{here}.clip", clip, "an interval where the normal has mass (this one has none)")
        clip = (float(clip[0]), float(clip[1]))
    signed = spec.get("signed", False)
    if not isinstance(signed, bool) or (signed and kind in ("choice", "integers")):
        raise _fail(where, f"{here}.signed", signed, "true or false, on a numeric axis")
    return Axis(path, kind, params, signed, clip)


def parse_sample(table: Any, where: str) -> SampleDesign:
    """A sweep's ``[sample]`` table, checked."""
    if not isinstance(table, Mapping):
        raise _fail(where, "sample", table, "a table with n, method, seed and axes")
    unknown = sorted(set(table) - {"n", "method", "seed", "axes", "seeds_from"})
    if unknown:
        raise _fail(where, f"sample.{unknown[0]}", table[unknown[0]], "the keys n, method, seed, seeds_from, axes")
    n, method, seed = table.get("n"), table.get("method", "sobol"), table.get("seed", 0)
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_DRAWS:
        raise _fail(where, "sample.n", n, f"an integer 1..{MAX_DRAWS}")
    if method not in METHODS:
        raise _fail(where, "sample.method", method, ", ".join(METHODS))
    if method == "sobol" and n & (n - 1):
        raise _fail(where, "sample.n", n, "a power of two for method = 'sobol' (its balance properties), or "
                    "method = 'lhs'")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise _fail(where, "sample.seed", seed, "an integer 0..2**63-1")
    seeds_from = table.get("seeds_from")
    if seeds_from is not None and (isinstance(seeds_from, bool) or not isinstance(seeds_from, int)
                                   or not 0 <= seeds_from <= 2**63 - 1 - n):
        raise _fail(where, "sample.seeds_from", seeds_from, "an integer >= 0 (draw i runs seed seeds_from + i)")
    axes = table.get("axes")
    if not isinstance(axes, Mapping) or not axes:
        raise _fail(where, "sample.axes", axes, "a non-empty table of quoted dotted paths -> distributions")
    design = SampleDesign(n, method, seed, tuple(_axis(str(p), spec, where) for p, spec in axes.items()), seeds_from)
    if seeds_from is not None and any(a.path == "seed" for a in design.axes):
        raise _fail(where, "sample.axes.seed", axes["seed"], "no seed axis beside seeds_from (one or the other)")
    return design


def _value(axis: Axis, u: float, u_sign: float | None):
    if axis.kind == "choice":
        return axis.params[min(int(u * len(axis.params)), len(axis.params) - 1)]
    if axis.kind == "integers":
        lo, hi = axis.params
        return min(lo + int(u * (hi - lo)), hi - 1)
    if axis.kind == "uniform":
        lo, hi = axis.params
        x = lo + u * (hi - lo)
    elif axis.kind == "loguniform":
        lo, hi = axis.params
        x = math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
    else:
        from scipy.stats import norm

        mean, sd = axis.params
        lo, hi = (0.0, 1.0) if axis.clip is None else (norm.cdf(axis.clip[0], mean, sd), norm.cdf(axis.clip[1], mean, sd))
        p = min(max(lo + u * (hi - lo), 1e-15), 1.0 - 1e-15)  # (a Sobol' point may be 0 exactly)
        x = float(norm.ppf(p, mean, sd))
        if axis.clip is not None:
            x = min(max(x, axis.clip[0]), axis.clip[1])
    x = float(x)
    if axis.signed and u_sign is not None and u_sign < 0.5:
        x = -x
    return x


def draws(design: SampleDesign) -> list[tuple[tuple[str, Any], ...]]:
    """The design's n draws, each ((path, value), ...) in axis order."""
    from scipy.stats import qmc

    d = sum(a.dimensions for a in design.axes)
    if design.method == "sobol":
        points = qmc.Sobol(d, scramble=True, seed=design.seed).random_base2(int(math.log2(design.n)))
    elif design.method == "lhs":
        points = qmc.LatinHypercube(d, seed=design.seed).random(design.n)
    else:
        import numpy as np

        points = np.random.default_rng(design.seed).random((design.n, d))
    out = []
    for row in points.tolist():
        values, j = [], 0
        for axis in design.axes:
            u = row[j]
            u_sign = row[j + 1] if axis.signed else None
            j += axis.dimensions
            values.append((axis.path, _value(axis, u, u_sign)))
        if design.seeds_from is not None:
            values.append(("seed", design.seeds_from + len(out)))
        out.append(tuple(values))
    return out
