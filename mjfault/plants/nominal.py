"""The nominal plant: a paper's own model x' = f(x, u) integrated as an ODE.

This is how the papers themselves were simulated. It implements the same
:class:`~mjfault.plants.base.Plant` interface as the MuJoCo plant so that a
scenario runs unchanged on either, and the difference between the two runs is
what the design model leaves out.

Speed: the state is a Python list of floats and the right-hand side works on
scalars (``math.sin``), because at 1e-4 s steps over a 20 s run (2e5 steps)
numpy's per-call overhead on 4-vectors would dominate.
A plant module may also pass ``stepper``, an unrolled n-step RK4 of its own
ODE; it must agree with the generic RK4 (:meth:`NominalPlant.rk4`) to
rounding, which its tests check (the flexible link's is several times faster than
the generic one: ``benchmarks/flexible_link_peer.py``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from mjfault.errors import ConfigError, SimulationDiverged

from .base import Plant, check_physics_dt

__all__ = ["NominalPlant"]

Rhs = Callable[[Sequence[float], Sequence[float], tuple], Sequence[float]]
Stepper = Callable[[list, list, tuple, float, int], list]


class NominalPlant(Plant):
    """Classic RK4 (fixed step ``physics_dt``) of ``x' = rhs(x, u, coef)``, y = C x.

    Parameters
    ----------
    rhs : ``rhs(x, u, coef) -> sequence of floats``, x and u in name order.
    coefficients : ``coefficients(parameters) -> coef``: folds the named
        parameters into whatever ``rhs``/``stepper`` use; called again after
        every ``set_parameter``.
    parameters : name -> value, the parameters a parameter fault may change
        (element ``"nominal"``, target = the name, field ``"value"``).
    aliases : ``(element, target, field) -> parameter name``, so that a
        parameter fault written for the MuJoCo plant (e.g. ``("dof", "link",
        "damping")``) also runs on the nominal plant.
    x_operating_point : the state ``reset(None)`` goes to (the MJCF keyframe).
    stepper : optional fast ``stepper(x, u, coef, h, n) -> x`` doing n RK4 steps.
    disturbance_inputs : names of exogenous inputs (a scenario's
        ``[[disturbances]]``); ``rhs`` and ``stepper`` receive them appended
        to u, held at their last value (0 until set).
    """

    kind = "nominal"

    def __init__(
        self,
        *,
        rhs: Rhs,
        coefficients: Callable[[Mapping[str, float]], tuple],
        parameters: Mapping[str, float],
        state_names: Sequence[str],
        input_names: Sequence[str],
        output_names: Sequence[str],
        C: np.ndarray,
        x_operating_point: Sequence[float],
        physics_dt: float,
        stepper: Stepper | None = None,
        aliases: Mapping[tuple[str, str, str], str] | None = None,
        disturbance_inputs: Sequence[str] = (),
    ):
        where = type(self).__name__
        self.physics_dt = check_physics_dt(physics_dt, where)
        self.state_names, self.input_names = tuple(state_names), tuple(input_names)
        self.output_names = tuple(output_names)
        self._C = np.array(C, dtype=float)
        if self._C.shape != (len(self.output_names), len(self.state_names)):
            raise ConfigError(f"{where}: C has shape {self._C.shape}; expected "
                              f"({len(self.output_names)}, {len(self.state_names)})")
        self._rhs = rhs
        self._stepper = stepper
        self._coefficients = coefficients
        self._params = {str(k): float(v) for k, v in parameters.items()}
        self._aliases = dict(aliases or {})
        for key, name in self._aliases.items():
            if name not in self._params:
                raise ConfigError(f"{where}: alias {key} names unknown parameter {name!r}")
        self._coef = coefficients(self._params)
        self._x_op = [float(v) for v in self._state_vector(x_operating_point, where)]
        self._x = list(self._x_op)
        self._xa = np.zeros(len(self.state_names))
        self._steps = 0
        self._nu = len(self.input_names)
        self.u_operating_point = np.zeros(self._nu)  # a plant trimmed elsewhere overrides it
        self.disturbance_inputs = tuple(disturbance_inputs)
        self._disturbance = [0.0] * len(self.disturbance_inputs)

    # -- integration ---------------------------------------------------------------------------
    def rk4(self, x: list, u: list, nsteps: int) -> list:
        """``nsteps`` classic RK4 steps of ``rhs`` from x (the reference integrator)."""
        f, c, h = self._rhs, self._coef, self.physics_dt
        h2, h6 = 0.5 * h, h / 6.0
        for _ in range(nsteps):
            k1 = f(x, u, c)
            k2 = f([a + h2 * b for a, b in zip(x, k1)], u, c)
            k3 = f([a + h2 * b for a, b in zip(x, k2)], u, c)
            k4 = f([a + h * b for a, b in zip(x, k3)], u, c)
            x = [a + h6 * (b + 2.0 * (p + q) + r) for a, b, p, q, r in zip(x, k1, k2, k3, k4)]
        return x

    # -- interface -----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self._steps * self.physics_dt

    def reset(self, x0: np.ndarray | None = None) -> None:
        if x0 is None:
            self._x = list(self._x_op)
        else:
            self._x = [float(v) for v in self._state_vector(x0, f"{type(self).__name__}.reset")]
        self._steps = 0
        self._disturbance = [0.0] * len(self.disturbance_inputs)

    def state(self, out: np.ndarray) -> None:
        out[:] = self._x

    def outputs(self, out: np.ndarray) -> None:
        self._xa[:] = self._x
        np.dot(self._C, self._xa, out=out)

    def advance(self, u: np.ndarray, nsteps: int) -> None:
        where = type(self).__name__
        if nsteps < 1:
            raise ConfigError(f"{where}.advance: nsteps = {nsteps!r}; allowed: >= 1")
        if len(u) != self._nu:
            raise ConfigError(f"{where}.advance: u has {len(u)} values; inputs: {', '.join(self.input_names)}")
        uu = [float(v) for v in u]
        for name, v in zip(self.input_names, uu):
            if not math.isfinite(v):
                raise SimulationDiverged(f"{where}: non-finite input {name} = {v} at t = {self.time:.6g} s",
                                         time=self.time, channel=name)
        uu += self._disturbance
        try:
            if self._stepper is not None:
                x = self._stepper(self._x, uu, self._coef, self.physics_dt, nsteps)
            else:
                x = self.rk4(self._x, uu, nsteps)
        except (ValueError, OverflowError):  # e.g. math.sin(inf)
            self._diverged(uu, nsteps)
        if not math.isfinite(sum(x)):  # overflow of the sum itself also means divergence
            self._diverged(uu, nsteps)
        self._x = x
        self._steps += nsteps

    def set_disturbance_inputs(self, values) -> None:
        if len(values) != len(self.disturbance_inputs):
            raise ConfigError(f"{type(self).__name__}.set_disturbance_inputs: {len(values)} values; "
                              f"inputs: {', '.join(self.disturbance_inputs) or 'none'}")
        self._disturbance = [float(v) for v in values]

    def _diverged(self, u: list, nsteps: int) -> None:
        """Replay the hold one step at a time and raise at the first bad step."""
        where = type(self).__name__
        x = self._x
        for k in range(nsteps):
            t = (self._steps + k + 1) * self.physics_dt
            try:
                x_new = self.rk4(x, u, 1)
            except (ValueError, OverflowError) as exc:
                # the RHS failed inside the step: blame the largest state entering it
                big = max(range(len(x)), key=lambda i: abs(x[i]))
                raise SimulationDiverged(
                    f"{where}: simulation diverged at t = {t:.6g} s (physics step {k + 1} of "
                    f"{nsteps}): {exc} in the right-hand side, largest state "
                    f"{self.state_names[big]} = {x[big]:.3g}", time=t,
                    channel=self.state_names[big]) from None
            bad = [n for n, v in zip(self.state_names, x_new) if not math.isfinite(v)]
            if bad:
                raise SimulationDiverged(
                    f"{where}: simulation diverged at t = {t:.6g} s (physics step {k + 1} of "
                    f"{nsteps}): non-finite {', '.join(bad)}", time=t, channel=bad[0])
            x = x_new
        t = (self._steps + nsteps) * self.physics_dt  # only the stepper failed: report the end
        raise SimulationDiverged(f"{where}: non-finite state at t = {t:.6g} s (stepper only)",
                                 time=t, channel=self.state_names[0])

    def linearize(self, x0=None, u0=None, eps: float = 1e-6):
        """(A, B, C, D) of the ODE at (x0, u0) by central differences of ``rhs``, as a LinearModel."""
        x = np.array(self._x_op if x0 is None else self._state_vector(x0, "linearize"), dtype=float)
        u = np.zeros(self._nu) if u0 is None else np.array(u0, dtype=float).reshape(-1)
        if u.shape[0] != self._nu:
            raise ConfigError(f"linearize: u0 has {u.shape[0]} values; inputs: {', '.join(self.input_names)}")
        d = self._disturbance
        f = lambda xv, uv: np.array(self._rhs(list(xv), [*uv, *d], self._coef), dtype=float)  # noqa: E731
        # steps relative for large coordinates (as MujocoPlant.linearize)
        hx = eps * np.maximum(1.0, np.abs(x))
        hu = eps * np.maximum(1.0, np.abs(u))
        A = np.column_stack([(f(x + e, u) - f(x - e, u)) / (2 * h) for e, h in zip(np.diag(hx), hx)])
        B = np.column_stack([(f(x, u + e) - f(x, u - e)) / (2 * h) for e, h in zip(np.diag(hu), hu)])
        return self.linear_model(A, B, self._C.copy(), np.zeros((self._C.shape[0], self._nu)))

    # -- parameters ----------------------------------------------------------------------------
    def _parameter_name(self, element: str, target: str | None, field: str) -> str:
        if element == "nominal" and field == "value" and target in self._params:
            return target
        name = self._aliases.get((element, target, field))
        if name is not None:
            return name
        allowed = [f"('nominal', {p!r}, 'value')" for p in self._params]
        allowed += [f"{k!r} (= {v})" for k, v in self._aliases.items()]
        raise ConfigError(
            f"{type(self).__name__}: parameter element={element!r} target={target!r} field={field!r} "
            f"does not exist on the nominal plant; allowed: {', '.join(allowed)}")

    @property
    def parameters(self) -> dict[str, float]:
        return dict(self._params)

    def get_parameter(self, element: str, target: str | None, field: str) -> np.ndarray:
        return np.array([self._params[self._parameter_name(element, target, field)]])

    def set_parameter(self, element: str, target: str | None, field: str, value) -> None:
        name = self._parameter_name(element, target, field)
        here = f"{type(self).__name__}: parameter {name!r}"
        try:
            v = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ConfigError(f"{here}: value {value!r} is not numeric") from None
        if v.size != 1 or not math.isfinite(v[0]):
            raise ConfigError(f"{here}: value {v.tolist()}; allowed: one finite number")
        trial = {**self._params, name: float(v[0])}
        self._coef = self._coefficients(trial)  # raises on a value the model rejects: nothing changed
        self._params = trial
