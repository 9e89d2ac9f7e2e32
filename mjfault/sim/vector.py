"""The control instants of a batch over (N, .) arrays: the batched engine's control half.

``Session._control`` does steps 1-5 of :mod:`mjfault.sim.runner` for one run, through its
Python objects, which costs several times what MuJoCo needs to step the plant over the
period (``benchmarks/batch_speed.py``). Here the same steps run for all N runs at once, each
component in its batched form (``rows``), defined next to it: the plant's I/O
(``MujocoPlant.rows``), each fault (``Fault.rows``), observer (``Observer.rows``) and
controller (``Controller.rows``). A row
form computes, run by run, the same float operations as the single object (shared compiled
row kernels, :mod:`mjfault.kernels`, where there is linear algebra or a C library function;
elementwise numpy, which rounds as Python does, elsewhere), so run i still equals the single
run bit for bit (``tests/test_batch.py``).

A batch gets this control only if every component of its runs has a row form and the runs
share their structure (the same plant, observers, controller, faults and disturbances by
kind, name and channel; numbers such as seeds, fault sizes and times, design gains,
thresholds and mismatch may differ); otherwise :func:`vector_control` says why and the
batch runs each run's ``Session._control``. Parameter faults change a run's model at a time
and are not batched.

The arrays are (n, N, .) over the run's n control instants; a run's session gets its rows
copied in when it ends (:meth:`VectorControl.finish`), or when it fails, so that the
session's own checks and ``result()`` produce the single run's status and partial result.
"""

from __future__ import annotations

import numpy as np

from mjfault.errors import ConfigError
from mjfault.sim.runner import DIVERGENCE_BOUND, worst_rows

__all__ = ["VectorControl", "vector_control", "why_not_vectorised"]


def _signature(s) -> tuple:
    """What every run of a vectorised batch must share."""
    inj = s.injector
    return (type(s.plant), tuple(s.plant.input_names), tuple(s.plant.output_names),
            tuple((type(o), o.name, o.fault_names, o.disturbance_names, o.residual_names,
                   o.output_estimates, o.estimated_states) for o in s.observers),
            type(s.controller), s.scenario.get("ftc", "none"), s.view.controller_signal_names,
            tuple((type(f), f.name, f.port, getattr(f, "index", ())) for f in inj.faults),
            tuple(s.thresholds), s.disturbances.names, s.disturbances.active, s.disturbance_names,
            repr(s.envelope.table))


def vector_control(sessions, physics) -> "VectorControl | str":
    """The batched control of ``sessions`` (reset) stepped by ``physics``, or why not."""
    parts = _parts(sessions, physics)
    return parts if isinstance(parts, str) else VectorControl(sessions, physics, parts)


def why_not_vectorised(sessions) -> str | None:
    """Why ``sessions`` cannot run their control vectorised, or None (resets them; no engine needed)."""
    for s in sessions:
        s.reset()
    parts = _parts(sessions, None)
    return parts if isinstance(parts, str) else None


def _parts(sessions, physics) -> "dict | str":
    """Every component's batched form (the plant's I/O on ``physics``), or why there is none."""
    s0 = sessions[0]
    sig = _signature(s0)
    for j, s in enumerate(sessions):
        if _signature(s) != sig:
            return f"run {j} differs from run 0 in its plant, observers, controller, faults or disturbances"
    if s0.injector._parameter:
        return "a parameter fault changes a run's model at a time"
    for j, s in enumerate(sessions):  # (a healthy twin beside its faulted run has no trigger)
        if s.injector.triggered:
            return f"run {j}: fault {s.injector.triggered[0].name!r} starts on a trigger of its own run's signals"
    plants = [s.plant for s in sessions]
    times = s0.view.times
    parts = {"plant": type(s0.plant).rows(plants, physics)}
    for j, o in enumerate(s0.observers):
        parts[f"observer {o.name}"] = type(o).rows([s.observers[j] for s in sessions])
    parts["controller"] = type(s0.controller).rows([s.controller for s in sessions], times)
    for j, f in enumerate(s0.injector.faults):
        parts[f"fault {f.name}"] = type(f).rows([s.injector.faults[j] for s in sessions], times)
    for name, part in parts.items():
        if isinstance(part, str):
            return f"{name}: {part}"
    return parts


class VectorControl:
    """Steps 1-5 of the runner for N runs at once (module docstring)."""

    def __init__(self, sessions, physics, parts):
        self.sessions, self.physics = sessions, physics
        s0 = sessions[0]
        plant = s0.plant
        N, n = len(sessions), s0.n
        self.N, self.n = N, n
        self.times = s0.view.times
        self.plant_rows = parts["plant"]
        self.observer_rows = [parts[f"observer {o.name}"] for o in s0.observers]
        self.controller_rows = parts["controller"]
        self.fault_rows = [parts[f"fault {f.name}"] for f in s0.injector.faults]
        ports = s0.injector.ports
        self.sensor_rows = [(j, r) for j, r in enumerate(self.fault_rows) if ports[j] == "sensor"]
        self.actuator_rows = [(j, r) for j, r in enumerate(self.fault_rows) if ports[j] == "actuator"]
        self.delay = np.array([s._delay for s in sessions])
        nx, ny, nu = len(plant.state_names), len(plant.output_names), len(plant.input_names)
        self.state_at = physics.qpos_start + plant._state_idx  # state entries in the FULLPHYSICS vector
        self.state = np.full((n, N, nx), np.nan)
        self.y_clean = np.full((n, N, ny), np.nan)
        self.y_meas = np.full((n, N, ny), np.nan)
        self.u_cmd = np.full((n, N, nu), np.nan)
        self.u_applied = np.full((n, N, nu), np.nan)
        nf = len(s0.injector.names)
        self.fault_values = np.zeros((n, N, nf))
        self.fault_active = np.zeros((n, N, nf), dtype=bool)
        # the scenario's disturbances: recorded values and the plant's inputs, every instant
        self.dist_signals = np.stack([s.disturbances._values for s in sessions], axis=1)
        self.dist_inputs = None
        if s0.disturbances.active:
            self.dist_inputs = np.stack([s.disturbances.input_table() for s in sessions], axis=1)
            for i, s in enumerate(sessions):
                bad = ~np.isfinite(self.dist_inputs[:, i])
                if bad.any():  # the single run's own error (set_disturbance_inputs checks), before any step
                    s.plant.set_disturbance_inputs(self.dist_inputs[np.flatnonzero(bad.any(axis=1))[0], i])
        self.ns = self.dist_signals.shape[2]
        self.disturbance_values = np.full((n, N, len(s0.disturbance_names)), np.nan)
        self._plant_dist = np.zeros((N, len(s0.disturbance_names) - self.ns))
        # what the checks read in the blocks of the single run (Session), with a batch axis: the
        # state estimates (n, N, observers, nx) and the scalar estimates (n, N, m), whose slices
        # are the per-observer and per-name arrays
        self._xhat_block = np.full((n, N, len(s0.observers), nx), np.nan)
        self.est_state = [self._xhat_block[:, :, j] for j in range(len(s0.observers))]
        self._estimated_mask = s0.view.estimated_mask.copy()  # (a writable array: one compiled signature)
        self._scalar_block = np.full((n, N, len(s0.view.scalar_columns)), np.nan)
        self.est = [{"faults": {}, "disturbances": {}, "outputs": {},
                     "residuals": {key: np.full((n, N), np.nan) for key in o.residual_names}} for o in s0.observers]
        for c, (j, group, key) in enumerate(s0.view.scalar_columns):
            self.est[j][group][key] = self._scalar_block[:, :, c]
        self.thresholds = {key: np.array([s.thresholds[key] for s in sessions]) for key in s0.thresholds}
        self.alarms = {key: np.zeros((n, N), dtype=bool) for key in s0.thresholds}
        self.signals = {key: np.full((n, N), np.nan) for key in s0.view.controller_signal_names}
        self._worst = np.zeros(N)
        self.envelope = s0.envelope  # (the same table in every run: _signature)
        self._env_flags, self._env_counts, self._env_out = self.envelope.rows(n, N)
        self._pending: dict = {}  # runs that left the envelope at the last sensing
        self.held = np.full((N, ny), np.nan)
        self.alive = np.ones(N, dtype=bool)
        self.k = 0
        self.estimates: dict = {}
        self._sensed = False  # instant k sensed, its command not yet taken

    # -- one instant ---------------------------------------------------------------------------
    def control(self, u_outside=None):
        """Steps 1-5 at t_k for every live run; (failed runs {i: SimulationDiverged}, the inputs
        (N, nu) the plants hold next, or None after the last instant). ``u_outside`` (N, nu):
        the commands of a controller outside the sessions, in place of the scenario's."""
        if not self._sensed:
            self.sense()
        self._sensed = False
        return self._act(u_outside)

    def sense(self) -> None:
        """Steps 1-4 at t_k for every live run (``Session.observe`` over rows), once per instant."""
        k, t, ph = self.k, self.times[self.k], self.physics
        s0 = self.sessions[0]
        self._live = alive = np.flatnonzero(self.alive)
        self.state[k] = ph.S[:, self.state_at]
        yc = self.y_clean[k]
        self.plant_rows.outputs(alive, yc)
        ym = self.y_meas[k]
        ym[:] = yc
        self._apply_faults(k, self.sensor_rows, ym)
        y = self._observed(ym)
        first = k == 0
        for o, rows, xhat, est in zip(s0.observers, self.observer_rows, self.est_state, self.est):
            e = rows.reset(t, y) if first else rows.update(t, self.u_cmd[k - 1], y)
            self.estimates[o.name] = e
            xhat[k] = e.xhat
            for group, arrays in est.items():
                values = getattr(e, group)
                for key, arr in arrays.items():
                    arr[k] = values[key]
            for key, arr in est["residuals"].items():
                full = f"{o.name}/{key}"
                if full in self.alarms:
                    self.alarms[full][k] = arr[k] > self.thresholds[full]
        self._y = y
        self._sensed = True
        if self.envelope.bounded:  # Session._sense's check over rows
            out = self._env_out
            self.envelope.check_bounds(k, self.state, self.y_clean, out)
            if out.any():
                for i in alive:
                    if out[i]:
                        self._pending[i] = self.fail(i, lambda s: s.envelope_failed(k, t), upto=k + 1)
                self._live = np.flatnonzero(self.alive)

    def pending(self) -> dict:
        """The runs that left the batch while sensing (their LostControl), handed over once."""
        out, self._pending = self._pending, {}
        return out

    def _act(self, u_outside):
        k, t, alive = self.k, self.times[self.k], self._live  # (the runs sensed are the runs acting)
        uc = self.u_cmd[k]
        if u_outside is None:
            self.controller_rows.command(k, t, self._y, self.estimates, uc)
            for key, arr in self.signals.items():
                arr[k] = self.controller_rows.signals[key]
        else:
            uc[:] = u_outside
        ua = self.u_applied[k]
        ua[:] = uc
        self._apply_faults(k, self.actuator_rows, ua)
        dv = self.disturbance_values[k]
        dv[:, :self.ns] = self.dist_signals[k]
        if self.dist_inputs is not None:
            self.plant_rows.set_disturbance_inputs(self.dist_inputs[k])
        if self._plant_dist.shape[1]:
            self.plant_rows.disturbances(self._plant_dist)
            dv[:, self.ns:] = self._plant_dist
        failed = self._check_finite(k, t, alive)
        if self.envelope.saturating:
            self._check_saturation(k, t, alive, failed)
        failed.update(self.pending())
        self.k = k + 1
        if self.k >= self.n:
            return failed, None
        # an actuator delay (mismatch) hands the plant an older command
        rows = np.maximum(k - self.delay, 0)
        return failed, self.u_applied[rows, np.arange(self.N)]

    def _apply_faults(self, k: int, port, signal: np.ndarray) -> None:
        """One port's faults on ``signal`` (N, channels) in declaration order, recorded."""
        for j, rows in port:
            rows.apply(k, signal)
            self.fault_values[k, :, j] = rows.true_value
            self.fault_active[k, :, j] = rows.episode[k]

    def _observed(self, ym: np.ndarray) -> np.ndarray:
        """Session._observed over rows: a dropped (NaN) sample holds the channel's last finite value."""
        held = self.held
        finite = np.isfinite(ym)
        if finite.all():
            held[:] = ym
        else:
            held[finite] = ym[finite]
        return held

    def _check_finite(self, k: int, t: float, alive) -> dict:
        """Session._check_finite over rows: a run with a NaN/Inf or |value| > DIVERGENCE_BOUND
        is handed to its session, whose own check raises the single run's error."""
        worst_rows(k, self.state, self.u_cmd, self.u_applied, self._xhat_block, self._estimated_mask,
                   self._scalar_block, self._worst)
        with np.errstate(invalid="ignore"):
            bad = ~(self._worst <= DIVERGENCE_BOUND)  # NaN fails the bound too
        failed = {}
        if bad.any():
            for i in alive:
                if bad[i]:
                    failed[i] = self.fail(i, lambda s: s._check_finite(k, t), upto=k + 1)
        return failed

    def _check_saturation(self, k: int, t: float, alive, failed: dict) -> None:
        """Session._control's saturation check over rows: a run whose actuator sat at its limit too
        long is handed to its session, which raises the single run's LostControl."""
        out = self._env_out
        self.envelope.check_saturation(k, self.u_applied, self._env_flags, self._env_counts, out)
        if out.any():
            for i in alive:
                if out[i] and i not in failed:
                    failed[i] = self.fail(i, lambda s: s.envelope_failed(k, t), upto=k + 1)

    def fail(self, i: int, check, upto: int):
        """Run i's session, with its rows through instant upto - 1, does ``check``, which raises its
        RunStopped (SimulationDiverged, LostControl); the run leaves the batch."""
        from mjfault.errors import RunStopped

        self.alive[i] = False
        s = self.sessions[i]
        self._sync(i, upto)
        try:
            check(s)
        except RunStopped as exc:
            return exc
        raise ConfigError(f"batch run {i}: the vectorised check failed, the run's own passed")  # pragma: no cover

    # -- ends ----------------------------------------------------------------------------------
    def _sync(self, i: int, upto: int) -> None:
        """Run i's rows of instants [0, upto) into its session's arrays."""
        s, r = self.sessions[i], slice(0, upto)
        for name in ("state", "y_clean", "y_meas", "u_cmd", "u_applied", "fault_values", "fault_active",
                     "disturbance_values"):
            getattr(s, name)[r] = getattr(self, name)[r, i]
        for o, xhat, est in zip(s.observers, self.est_state, self.est):
            s.state_est[o.name][r] = xhat[r, i]
            for group, target in (("faults", s.faults_est), ("disturbances", s.disturbances_est),
                                  ("outputs", s.outputs_est), ("residuals", s.residuals)):
                for key, arr in est[group].items():
                    target[f"{o.name}/{key}"][r] = arr[r, i]
        for key, arr in self.alarms.items():
            s.alarms[key][r] = arr[r, i]
        for key, arr in self.signals.items():
            s.controller_signals[key][r] = arr[r, i]
        s._env_flags[r] = self._env_flags[r, i:i + 1]
        s.k = upto
        s._started = upto > 0
        s.physics_steps = s.substeps * max(0, upto - 1)

    def stop(self, i: int, upto: int, reason: str):
        """Run i leaves the batch after instant upto - 1 for a reason outside the physics (an
        outside controller's safe set); its result so far, with ``reason`` as its status."""
        self.alive[i] = False
        self._sync(i, upto)
        return self.sessions[i].stop(reason)

    def result_of(self, i: int, upto: int):
        """Run i's result through instant upto - 1 (its rows copied into its session)."""
        self._sync(i, upto)
        return self.sessions[i].result()

    def finish(self, i: int):
        """Run i's result once it has done every instant."""
        return self.result_of(i, self.n)
