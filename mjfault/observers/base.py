"""What every runtime observer returns, and the interface the runner relies on."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mjfault.errors import ConfigError
from mjfault.kernels import gather, scatter
from mjfault.registry import Registry
from mjfault.units import norm as norm_unit


@dataclass
class Estimate:
    """One observer's estimates at one control instant.

    Arrays are owned by the observer and overwritten at the next update: the
    runner copies them into its preallocated result arrays.

    xhat : estimate of the plant state, in the plant's ``state_names`` order
    faults : fault name (as named in the scenario, e.g. ``"fa"``) -> estimate
    disturbances : disturbance name (e.g. ``"xi"``) -> estimate
    residuals : residual name -> value (unsigned evaluation signal)
    outputs : plant output name -> estimate, for observers whose design-model
        states are measured quantities of the plant (``output_estimates``)
    """

    xhat: np.ndarray
    faults: dict[str, float] = field(default_factory=dict)
    disturbances: dict[str, float] = field(default_factory=dict)
    residuals: dict[str, float] = field(default_factory=dict)
    outputs: dict[str, float] = field(default_factory=dict)


@dataclass
class EstimateRows:
    """:class:`Estimate` of N runs at one instant, for the batched engine: ``xhat`` (N, nx), each
    dict value an (N,) array. Owned by the observer rows and overwritten at the next update."""

    xhat: np.ndarray
    faults: dict[str, np.ndarray] = field(default_factory=dict)
    disturbances: dict[str, np.ndarray] = field(default_factory=dict)
    residuals: dict[str, np.ndarray] = field(default_factory=dict)
    outputs: dict[str, np.ndarray] = field(default_factory=dict)


class Observer(ABC):
    """Runtime observer. Built from a synthesis ``Design``; no cvxpy here.

    To implement (abstract): ``reset`` and ``update``; declare ``fault_names``,
    ``disturbance_names``, ``residual_names`` (and ``output_estimates`` if any), and register
    a build function for the scenario's tables with :func:`register_observer`.

    The runner calls, at the first control instant t_0,
      ``reset(t_0, y_0)``: initialise from the first measurement; return the
      estimate at t_0;
    and at every later instant t_k = k * dt,
      ``update(t_k, u_{k-1}, y_k)``: integrate the observer over
      [t_{k-1}, t_k] with the commanded input held at u_{k-1} (zero-order
      hold, as applied to the plant) and correct with the newest measurement
      y_k; return the estimate at t_k.
    A dropped measurement reaches the observer as the channel's last finite
    value (the runner holds it).
    """

    name: str = "observer"
    fault_names: tuple[str, ...] = ()
    disturbance_names: tuple[str, ...] = ()
    residual_names: tuple[str, ...] = ()
    # plant outputs the observer estimates (Estimate.outputs), scored against the clean outputs
    output_estimates: tuple[str, ...] = ()
    # name -> unit of each fault and disturbance estimate and residual, from the design model
    # (design_units), so a run knows it where no such fault is injected and for a norm over
    # several outputs; it wins over the injected fault's (SimResult.units keeps both). Empty:
    # the run falls back to the fault, disturbance or output of the same name
    units: dict[str, str] = {}
    # indices of the plant states its xhat estimates (None: all; the others are not scored)
    estimated_states: tuple[int, ...] | None = None

    @classmethod
    def rows(cls, observers) -> Any:
        """The batched engine's form of N runs' observers (instances of this class with the same
        structure): an object with ``reset(t, Y) -> EstimateRows`` and ``update(t, U, Y) ->
        EstimateRows`` over (N, .) arrays that computes, row by row, bit for bit what each
        instance computes; or a string saying why there is none (the batch then runs its
        control instants run by run)."""
        return f"observer kind {cls.__name__} has no batched update"

    @abstractmethod
    def reset(self, t0: float, y0: np.ndarray) -> Estimate:
        """Initialise from the first measurement; the estimate at t0."""

    @abstractmethod
    def update(self, t: float, u: np.ndarray, y: np.ndarray) -> Estimate:
        """Integrate over [t_prev, t] with u held, correct with y; the estimate at t."""


class RowBacked(Observer):
    """An observer whose one run is row 0 of its own batched form, ``self._rows`` (made when it
    is built): a single run and a batch then compute the same floats by the same code. A
    subclass builds ``_rows``, writes ``reset`` and ``_fill()`` (row 0 into ``self.est``), and
    may check a measurement's shape in ``_as_row``."""

    def _as_row(self, y) -> np.ndarray:
        return np.asarray(y, dtype=float).reshape(1, -1)

    def update(self, t: float, u, y) -> Estimate:
        self._rows.update(t, np.asarray(u, dtype=float).reshape(1, -1), self._as_row(y))
        return self._fill()

    row_form: Any = None  # the class of its batched form (named by :func:`row_form_of`)

    @classmethod
    def rows(cls, observers):
        return super().rows(observers) if cls.row_form is None else cls.row_form(observers)


def row_form_of(observer_class: type):
    """Class decorator: the decorated class is ``observer_class``'s batched form (its ``rows``)."""
    def mark(rows_class: type) -> type:
        observer_class.row_form = rows_class
        return rows_class

    return mark


# -- registration ------------------------------------------------------------------------------

COMMON_KEYS = frozenset({"name", "kind", "enabled"})

# build(spec, where, context) -> Observer: checks its keys' values, designs (cached), builds
Build = Callable[[dict, str, Any], Observer]
# design(spec, where, plant_kind, identify) -> (design variant, Design or None): what `mjfault
# design` shows; identify as ObserverContext.identify (None: no plant at hand)
DesignOf = Callable[[dict, str, str, Any], tuple]


@dataclass(frozen=True)
class ObserverKind:
    plant: str  # the plant whose design model it is built on
    keys: frozenset  # its keys besides COMMON_KEYS
    build: Build
    design: DesignOf | None
    baseline: bool = False  # a comparison the paper does not make (left out of timed pipelines)


OBSERVERS = Registry("observer kind", "mjfault.observers")


def register_observer(kind: str, plant: str, keys, design: DesignOf | None = None,
                      baseline: bool = False):
    """Decorator of a build function ``(spec, where, context) -> Observer``.

    ``context`` is :class:`mjfault.sim.runner.ObserverContext` (the plant's names and the
    control period, never its true state). ``design`` gives the LMI design a table asks for
    without building the observer (None for observers without one, e.g. a Kalman filter).
    """
    if not isinstance(kind, str) or not kind or "/" in kind:
        raise ValueError(f"register_observer: kind = {kind!r}; allowed: a non-empty name without '/'")
    if not isinstance(plant, str) or not plant:
        raise ValueError(f"register_observer({kind!r}): plant = {plant!r}; allowed: a plant's name")
    keys = frozenset(keys)
    if not all(isinstance(k, str) and k for k in keys):
        raise ValueError(f"register_observer({kind!r}): keys = {sorted(map(repr, keys))}; allowed: names (strings)")
    if keys & COMMON_KEYS:
        raise ValueError(f"register_observer({kind!r}): keys {sorted(keys & COMMON_KEYS)} are every observer's "
                         f"own ({', '.join(sorted(COMMON_KEYS))}); allowed: the kind's other keys")
    if design is not None and not callable(design):
        raise ValueError(f"register_observer({kind!r}): design = {design!r}; allowed: a function or None")

    def entry(build):
        if not callable(build):
            raise ValueError(f"register_observer({kind!r}) decorates {build!r}; allowed: a build function "
                             "(spec, where, context) -> Observer")
        return ObserverKind(plant, keys, build, design, baseline)

    return OBSERVERS.register(kind, entry)


def spec_number(spec: dict, key: str, default: float, where: str, positive: bool = True) -> float:
    """``spec[key]`` (or ``default``) as a float, or ConfigError naming the key."""
    value = spec.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: key {key!r} = {value!r}: expected a number")
    if positive and not value > 0:
        raise ConfigError(f"{where}: key {key!r} = {value!r}: must be > 0")
    return float(value)


def design_units(linear, estimates: dict[str, str], norms: dict | None = None) -> dict[str, str]:
    """``Observer.units`` from the design model it was built on (a ``LinearModel``), so a run
    knows the unit of every estimate even where the scenario injects no such fault.

    ``estimates``: the observer's name of an estimate -> the model's fault or disturbance it
    estimates (a residual named after a fault is |its estimate| and shares the key);
    ``norms``: residual name -> the model outputs it is a norm over (None: all of them).
    """
    of = {s.name: s.unit for s in (*linear.faults, *linear.disturbances)}
    out = {name: of[model_name] for name, model_name in estimates.items()}
    outputs = {s.name: s.unit for s in linear.outputs}
    for residual, over in (norms or {}).items():
        out[residual] = norm_unit(outputs[n] for n in (outputs if over is None else over))
    return out


def require_input(context, name: str, where: str) -> int:
    """Where the plant input ``name`` the design model drives sits, or ConfigError."""
    if name not in context.input_names:
        raise ConfigError(f"{where}: the plant has no {name!r} input ({', '.join(context.input_names)})")
    return context.input_names.index(name)


class Selecting(Observer):
    """Hands an observer built for a design model only that model's input and outputs out of the
    plant's vectors, and widens its state estimate to the plant's states (the others NaN).

    The nominal plant also has the paper's fault_input pseudo input; MuJoCo plants measure
    more than a paper's observer uses (the hydraulic chamber pressures).
    """

    def __init__(self, observer, input_index: int, context, outputs, states, where: str):
        missing = [name for name in outputs if name not in context.output_names]
        missing += [name for name in states if name not in context.state_names]
        if missing:
            raise ConfigError(f"{where}: the plant has no {missing} ({', '.join(context.output_names)})")
        self.observer = observer
        self.index = input_index
        self.outputs = np.asarray([context.output_names.index(n) for n in outputs], dtype=int)
        self.estimated_states = tuple(context.state_names.index(n) for n in states)
        self._states = np.asarray(self.estimated_states, dtype=int)
        self.fault_names = observer.fault_names
        self.disturbance_names = observer.disturbance_names
        self.residual_names = observer.residual_names
        self.units = observer.units
        self._u = np.zeros(1)
        self._y = np.zeros(len(self.outputs))
        self._xhat = np.full(len(context.state_names), np.nan)
        self.est = None
        self.design = observer.design

    def _widen(self, inner):
        """Our own Estimate over the plant's states; the fault and residual dicts are the
        inner observer's, which it updates in place."""
        if self.est is None or self.est.faults is not inner.faults:
            self.est = Estimate(xhat=self._xhat, faults=inner.faults,
                                disturbances=inner.disturbances, residuals=inner.residuals)
        scatter(inner.xhat, self._states, self._xhat)
        return self.est

    def reset(self, t0, y0):
        gather(np.asarray(y0, dtype=float), self.outputs, self._y)
        return self._widen(self.observer.reset(t0, self._y))

    def update(self, t, u, y):
        self._u[0] = u[self.index]
        gather(np.asarray(y, dtype=float), self.outputs, self._y)
        return self._widen(self.observer.update(t, self._u, self._y))

    @classmethod
    def rows(cls, observers):
        inner = type(observers[0].observer).rows([o.observer for o in observers])
        return inner if isinstance(inner, str) else SelectingRows(observers, inner)


class SelectingRows:
    """:class:`Selecting` over rows: the inner observers' rows on the design model's input and
    outputs, the state estimate widened to the plant's states."""

    def __init__(self, selecting, inner):
        s0 = selecting[0]
        for s in selecting:
            if s.index != s0.index or not np.array_equal(s.outputs, s0.outputs) or s._states.tolist() != \
                    s0._states.tolist() or s._xhat.shape != s0._xhat.shape:
                raise ConfigError("Selecting rows: the runs' observers differ in structure")
        N = len(selecting)
        self.inner, self.index, self.outputs, self.states = inner, [s0.index], s0.outputs, s0._states
        self.xhat = np.full((N, s0._xhat.shape[0]), np.nan)
        self.est = None

    def _widen(self, e):
        if self.est is None:
            self.est = EstimateRows(xhat=self.xhat, faults=e.faults, disturbances=e.disturbances,
                                    residuals=e.residuals)
        self.xhat[:, self.states] = e.xhat[:, :len(self.states)]
        return self.est

    def reset(self, t0, Y):
        return self._widen(self.inner.reset(t0, Y[:, self.outputs]))

    def update(self, t, U, Y):
        return self._widen(self.inner.update(t, U[:, self.index], Y[:, self.outputs]))
