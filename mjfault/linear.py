"""Named continuous-time linear models, and the one discretiser every observer uses.

A :class:`LinearModel` is what ``Plant.linearize()`` returns and what each plant's design
model exposes as ``.linear``: the matrices with the name and unit of every state, input,
output, fault and disturbance, so a model can be checked against another by name rather than
by position.

.. math::

    \\dot x = A x + B u + E f + G d, \\qquad y = C x + D u + F f

:func:`discretize` is the exact sampled solution over one step with some inputs held (zero-order
hold) and others linear between their two samples (first-order hold), from one matrix
exponential of the block matrix that carries both (Van Loan's construction).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from mjfault.errors import ConfigError

__all__ = ["Signal", "LinearModel", "Discrete", "discretize", "signals"]


@dataclass(frozen=True)
class Signal:
    name: str
    unit: str


def signals(names, units: dict[str, str]) -> tuple[Signal, ...]:
    """``Signal``s for ``names``, units looked up in ``units`` ("" where it has none: the
    contract tests require a unit for every name a plant declares)."""
    return tuple(Signal(n, units.get(n, "")) for n in names)


def _empty(rows: int) -> np.ndarray:
    return np.zeros((rows, 0))


@dataclass(frozen=True)
class LinearModel:
    """x' = A x + B u + E f + G d, y = C x + D u + F f, with every signal named.

    ``E``/``F`` (faults) and ``G`` (disturbances) default to no columns. The matrices keep the
    design model's own units (a paper's degrees stay degrees); ``states`` etc. say which.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    E: np.ndarray | None = None
    F: np.ndarray | None = None
    G: np.ndarray | None = None
    faults: tuple[Signal, ...] = ()
    disturbances: tuple[Signal, ...] = ()
    notes: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        nx, nu, ny = len(self.states), len(self.inputs), len(self.outputs)
        nf, nd = len(self.faults), len(self.disturbances)
        for key, rows, cols in (("E", nx, nf), ("F", ny, nf), ("G", nx, nd)):
            if getattr(self, key) is None:
                object.__setattr__(self, key, np.zeros((rows, cols)))
        for key, shape in (("A", (nx, nx)), ("B", (nx, nu)), ("C", (ny, nx)), ("D", (ny, nu)),
                           ("E", (nx, nf)), ("F", (ny, nf)), ("G", (nx, nd))):
            value = np.asarray(getattr(self, key), dtype=float)
            if value.shape != shape:
                raise ConfigError(f"LinearModel: {key} has shape {value.shape}; the names give {shape}")
            object.__setattr__(self, key, value)

    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    @property
    def ny(self) -> int:
        return len(self.outputs)

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.outputs)

    def sample(self, dt: float, method: str = "zoh") -> "Discrete":
        """The inputs ``[u, f, d]`` held (``"zoh"``) or linear between samples (``"foh"``)."""
        W = np.hstack([self.B, self.E, self.G])
        if method == "zoh":
            return discretize(self.A, dt, zoh=W)
        if method == "foh":
            return discretize(self.A, dt, foh=W)
        raise ConfigError(f"LinearModel.sample: method = {method!r}; allowed: 'zoh', 'foh'")


class Discrete(NamedTuple):
    """x_k = Phi x_{k-1} + Gamma w_{k-1} + Gamma0 z_{k-1} + Gamma1 (z_k - z_{k-1})."""

    Phi: np.ndarray
    Gamma: np.ndarray  # held inputs w
    Gamma0: np.ndarray  # ramped inputs z, at the step's start
    Gamma1: np.ndarray  # their change over the step


def discretize(A: np.ndarray, dt: float, zoh: np.ndarray | None = None,
               foh: np.ndarray | None = None) -> Discrete:
    """Exact discretisation of x' = A x + B_zoh w + B_foh z over one step of length ``dt``,
    w held and z linear between its samples.

    One ``expm`` of the block matrix with rows (x, w, z0, dz/dt); the ramp block is scaled by
    1/dt so that ``Gamma1`` multiplies the change of z itself. Inputs of one kind only leave
    the other's blocks empty, which gives the same bits as the two-block construction.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    Bw = _empty(n) if zoh is None else np.asarray(zoh, dtype=float)
    Bz = _empty(n) if foh is None else np.asarray(foh, dtype=float)
    nw, nz = Bw.shape[1], Bz.shape[1]
    N = n + nw + 2 * nz
    M = np.zeros((N, N))
    M[:n, :n] = A
    M[:n, n:n + nw] = Bw
    M[:n, n + nw:n + nw + nz] = Bz
    M[n + nw:n + nw + nz, n + nw + nz:] = np.eye(nz) / dt
    E = expm(M * dt)
    return Discrete(E[:n, :n].copy(), E[:n, n:n + nw].copy(), E[:n, n + nw:n + nw + nz].copy(),
                    E[:n, n + nw + nz:].copy())
