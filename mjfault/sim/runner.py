"""The closed loop, one control instant at a time.

At control instant ``t_k = k * control_dt`` (k = 0 .. n-1):

1. parameter faults due at t_k change the plant;
2. the clean sensors y_k are read and sensor faults give the measured y_k;
3. each observer integrates over [t_{k-1}, t_k] with u_{k-1} and corrects
   with the measured y_k (``Observer.update``); a dropped (NaN) sample holds
   the channel's last finite value for the observers and the controller;
4. residuals above their thresholds raise alarms;
5. the controller commands u_k, actuator faults turn it into the applied
   input, which the plant holds for ``control_dt / physics_dt`` physics steps.

Everything is written into arrays preallocated at ``reset()``; a divergence
(NaN/Inf anywhere, or a MuJoCo warning) stops the run with
:class:`SimulationDiverged` carrying the result up to that instant.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mjfault.control import ControllerContext, make_controller
from mjfault.disturbances import Disturbances
from mjfault.envelope import Envelope
from mjfault.errors import ConfigError, LostControl, RunStopped, SimulationDiverged
from mjfault.faults.injector import FaultInjector
from mjfault.kernels import compiled
from mjfault.kinds import PLANT_KINDS, per_plant_value
from mjfault.limits import DIVERGENCE_BOUND, MAX_RUN_BYTES, MAX_SEED
from mjfault.mismatch import apply_mismatch
from mjfault.plants import make_plant
from mjfault.signals import GROUPS
from mjfault.sim.result import SimResult, signal_arrays
from mjfault.sim.wall import check_wall
from mjfault.units import joint as joint_unit



@dataclass(frozen=True)
class ObserverContext:
    """What an observer factory may know: the design side of the plant, never its truth.

    ``identify(kind, **params)``: a design model identified from the *unperturbed* true plant
    (a fresh plant of the scenario's kind and options, no mismatch, no faults, linearized at
    its operating point: :meth:`mjfault.plants.base.Plant.identified_design_model`), for an
    observer's ``design_model = "identified"``.
    """

    plant: str
    plant_kind: str
    control_dt: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    state_names: tuple[str, ...]
    identify: Callable[..., Any] | None = None


@dataclass(frozen=True)
class Observation:
    """What a controller at control instant ``k`` (time ``t``) may know: ``y``, the measured
    outputs (sensor faults applied; a dropped sample holds its last finite value, as the
    scenario's controller sees them), and ``estimates``, observer name -> its
    :class:`~mjfault.observers.base.Estimate`. The arrays are the session's own."""

    k: int
    t: float
    y: np.ndarray
    estimates: dict


def identifier(scenario: dict, plant_kind: str) -> Callable[..., Any]:
    """``identify(kind, **params)`` of :class:`ObserverContext` for a scenario and plant kind."""
    from mjfault.config import plant_options_for

    def identify(kind: str, **params):
        # the unperturbed plant of the same kind and options: what identification experiments
        # on the real machine would see, with no mismatch or fault in it
        fresh = make_plant(scenario["plant"], plant_kind, scenario["physics_dt"],
                           **plant_options_for(scenario, plant_kind))
        return fresh.identified_design_model(kind, **params)

    return identify


def _read_only(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


class SessionView:
    """A read-only window on a Session's arrays as they fill: what the envs and the batched
    engine read of a run (refreshed by every ``reset()``).

    Every signal group of :mod:`mjfault.signals` under its field name (a matrix, or a read-only
    mapping of arrays); ``t`` and ``times`` (the instants as Python floats); ``scalar_columns``
    ((observer index, "faults" | "disturbances" | "outputs", name) per column of
    ``estimate_rows``); ``estimate_rows``, ``residual_rows``, ``alarm_rows`` (one row an
    instant, columns in the order of the groups' keys); ``estimated_mask`` (observers x states:
    which states each observer estimates); ``held_outputs`` (what the observers see now, the
    last reading held through a dropout); ``controller_signal_names``.
    """

    def __init__(self, session: "Session"):
        from types import MappingProxyType

        for g in GROUPS:
            value = getattr(session, g.field)
            setattr(self, g.field, _read_only(value) if g.kind == "matrix" else
                    MappingProxyType({k: _read_only(v) for k, v in value.items()}))
        self.t = _read_only(session.t)
        self.times = session._times
        self.scalar_columns = tuple(session._scalar_columns)
        self.estimate_rows = _read_only(session._scalar_block)
        self.residual_rows = _read_only(session._residual_block)
        self.alarm_rows = _read_only(session._alarm_block)
        self.estimated_mask = _read_only(session._estimated_mask)
        self.held_outputs = _read_only(session._y_held)
        self.controller_signal_names = tuple(session._controller_signals)


class Session:
    """A steppable closed-loop run of one scenario on one plant kind.

    >>> session = Session(load_scenario("flexible-link-paper"), plant_kind="nominal")
    >>> session.reset()
    >>> while session.step(): pass
    >>> result = session.result()

    With a controller of your own: ``seen = session.observe()`` (the measured outputs and the
    observers' estimates at t_k), then ``session.step(u)`` (u: the commanded inputs, which the
    actuator faults act on and the plant holds until t_{k+1}).
    """

    def __init__(self, scenario: dict, plant_kind: str = "mujoco", seed: int | None = None, *,
                 check_only: bool = False):
        """``check_only``: the session is built only to check the scenario for a run on another
        plant kind (:func:`mjfault.pipeline.check_every_plant_kind`): a mismatch knob given for
        every kind that this kind lacks is that kind's, and left out."""
        from mjfault.observers.registry import make_observer

        if hasattr(scenario, "resolved"):  # an mjfault.Scenario (the API's, validated)
            scenario = scenario.resolved()
        if plant_kind not in PLANT_KINDS:
            raise ConfigError(f"plant kind {plant_kind!r}; allowed: {', '.join(PLANT_KINDS)}")
        where = scenario.get("_where", scenario["name"])
        self.scenario = scenario
        self.plant_kind = plant_kind
        self.seed = scenario["seed"] if seed is None else int(seed)
        if not 0 <= self.seed <= MAX_SEED:
            raise ConfigError(f"seed = {self.seed}; allowed: 0..2**63-1")
        self.control_dt = scenario["control_dt"]
        self.physics_dt = scenario["physics_dt"]
        self.substeps = int(round(self.control_dt / self.physics_dt))
        self.n = int(round(scenario["duration"] / self.control_dt)) + 1

        from mjfault.config import plant_options_for

        try:
            self.plant = make_plant(scenario["plant"], plant_kind, self.physics_dt,
                                    **plant_options_for(scenario, plant_kind))
        except ConfigError as exc:
            raise ConfigError(f"{where}: plant_options: {exc}") from None
        plant = self.plant
        # the true plant's mismatch, before the parameter faults read their originals
        self.mismatch, self._delay, faults = apply_mismatch(
            plant, scenario.get("mismatch", {}), where, self.control_dt, scenario["faults"],
            skip_foreign=check_only)
        self.injector = FaultInjector(
            faults, where, input_names=plant.input_names,
            output_names=plant.output_names, plant=plant, plant_kind=plant_kind,
        )
        self.envelope = Envelope(scenario.get("envelope"), where, plant, self.control_dt)
        self.disturbances = Disturbances(scenario.get("disturbances", []), where, plant, plant_kind)
        clash = set(self.disturbances.names) & set(plant.disturbances())
        if clash:
            raise ConfigError(f"{where}: disturbance name(s) {sorted(clash)} are taken by the plant's own "
                              f"disturbances ({', '.join(plant.disturbances())})")
        self.controller = make_controller(scenario["controller"], where, ControllerContext(
            tuple(plant.input_names), tuple(plant.output_names), scenario.get("ftc", "none"), plant_kind))
        self.controller.bind(self.control_dt)
        context = ObserverContext(
            scenario["plant"], plant_kind, self.control_dt, plant.input_names,
            plant.output_names, plant.state_names, identifier(scenario, plant_kind),
        )
        self.observers = []
        disabled = set()
        for i, spec in enumerate(scenario["observers"]):
            observer = make_observer(spec, f"{where}: observers[{i}]", context)
            if observer is None:  # enabled = false
                disabled.add(spec["name"])
            else:
                self.observers.append(observer)
        names = [o.name for o in self.observers]
        if len(set(names)) != len(names):
            raise ConfigError(f"{where}: observer names must be unique, got {names}")
        try:
            self.controller.check_references(self.observers)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        # the wall (mjfault.sim.wall): what the observers and the controller were handed and kept
        check_wall(context, f"{where}: the observers' context")
        for o in self.observers:
            check_wall(o, f"{where}: observer {o.name!r}")
        check_wall(self.controller, f"{where}: the controller")
        self.wall_checked = True
        tracking = scenario["metrics"].get("tracking")
        if tracking is not None:
            key = "state" if "state" in tracking else "output"
            names = plant.state_names if key == "state" else plant.output_names
            if tracking[key] not in names:
                raise ConfigError(f"{where}: key 'metrics.tracking.{key}' = {tracking[key]!r}; "
                                  f"the plant's {key}s: {', '.join(names)}")
        # A disabled observer (a baseline left out) takes its residuals with it.
        self.metrics_config = dict(scenario["metrics"])
        self.metrics_config["detection"] = [
            dict(d, threshold=per_plant_value(d["threshold"], plant_kind))
            for d in scenario["metrics"]["detection"] if d["residual"].split("/", 1)[0] not in disabled
        ]
        # calibrated thresholds (mjfault.calibration): the alarms' at the selected level, and every
        # level of the file for the scores at matched false-alarm rates
        from mjfault.thresholds import resolve_thresholds

        specs = [spec for spec in scenario["observers"] if spec.get("name") in {o.name for o in self.observers}]
        calibrated, self.calibration, self.thresholds_record = resolve_thresholds(
            scenario.get("thresholds"), scenario, plant_kind, self.observers, specs, where, other_kind=check_only)
        if calibrated is not None:
            missing = [d["residual"] for d in self.metrics_config["detection"] if d["residual"] not in calibrated]
            if missing:
                raise ConfigError(f"{where}: thresholds file {self.thresholds_record['file']} has no threshold "
                                  f"for residual {missing[0]!r} on the {plant_kind} plant")
            self.metrics_config["detection"] = [dict(d, threshold=calibrated[d["residual"]])
                                                for d in self.metrics_config["detection"]]
        self.thresholds = {d["residual"]: d["threshold"] for d in self.metrics_config["detection"]}
        known = {f"{o.name}/{r}" for o in self.observers for r in o.residual_names}
        for residual in self.thresholds:
            if residual not in known:
                raise ConfigError(
                    f"{where}: metrics.detection residual {residual!r} is produced by no "
                    f"observer; available: {', '.join(sorted(known)) or 'none'}"
                )
        windows = scenario["metrics"]
        for key, known in (("disturbance_windows", (*self.disturbances.names, *plant.disturbances())),
                           ("output_windows", plant.output_names)):
            for name in windows.get(key, {}):
                if name not in known:
                    raise ConfigError(f"{where}: key 'metrics.{key}.{name}': no such "
                                      f"{key.split('_')[0]}; known: {', '.join(known) or 'none'}")
        if tracking is not None:  # every mode must be one the controller takes, before the run
            for mode in tracking["modes"]:
                make_controller(scenario["controller"], f"{where}: metrics.tracking.modes", ControllerContext(
                    tuple(plant.input_names), tuple(plant.output_names), mode, plant_kind))
        # (a fault of the other plant kind only is checked in full by that kind's session)
        declared = {f.get("name") for f in scenario["faults"]
                    if isinstance(f, dict) and isinstance(f.get("name"), str)}
        referenced = [(f"metrics.detection[{i}].fault", d["fault"])
                      for i, d in enumerate(scenario["metrics"]["detection"])]
        referenced += [(f"metrics.fault_windows.{name}", name) for name in scenario["metrics"]["fault_windows"]]
        # a healthy scenario may name a fault it does not inject (its residual's target)
        estimated = {f for o in self.observers for f in o.fault_names}
        for key, name in referenced:
            if name not in declared and name not in estimated:
                raise ConfigError(
                    f"{where}: key {key!r} names fault {name!r}, which the scenario does not declare "
                    f"and no observer estimates; known: {', '.join(sorted(declared | estimated)) or 'none'}"
                )
        self._check_triggers(where)
        x0 = scenario.get("initial_state")
        if isinstance(x0, dict):
            x0 = plant.initial_state(x0, where)
        if x0 is not None and len(x0) != len(plant.state_names):
            raise ConfigError(
                f"{where}: key 'initial_state' has {len(x0)} values; the plant has "
                f"{len(plant.state_names)} states ({', '.join(plant.state_names)})"
            )
        self._x0 = None if x0 is None else np.array(x0, dtype=float)
        self.k = 0
        self._check_size(where)

    def _trigger_names(self) -> dict[str, tuple[str, ...]]:
        """The names a trigger's signal may take per group (mjfault.faults.triggers)."""
        plant = self.plant
        residuals = tuple(f"{o.name}/{r}" for o in self.observers for r in o.residual_names)
        return {"state": tuple(plant.state_names), "output_clean": tuple(plant.output_names),
                "output_measured": tuple(plant.output_names), "input_commanded": tuple(plant.input_names),
                "input_applied": tuple(plant.input_names), "fault": self.injector.names,
                "fault_active": self.injector.names, "residual": residuals, "alarm": tuple(self.thresholds),
                "time": ("",)}

    def _check_triggers(self, where: str) -> None:
        names = self._trigger_names()
        for fault in self.injector.faults:
            for c in (fault.trigger.comparisons() if fault.trigger is not None else ()):
                known = names[c.group]
                if c.name not in known:
                    what = "residuals with a threshold" if c.group == "alarm" else f"{c.group} names"
                    raise ConfigError(f"{c.where}: key 'signal' = {c.signal!r}: no {c.group} {c.name!r} on the "
                                      f"{self.plant_kind} plant; {what}: {', '.join(known) or 'none'}")

    def _trigger_reader(self, c):
        """What comparison ``c`` reads at instant k: the value recorded at t_{k-1} (t_k for time)."""
        if c.group == "time":
            times = self._times
            return lambda k: times[k]
        if c.group in ("residual", "alarm"):
            column = (self.residuals if c.group == "residual" else self.alarms)[c.name]
            start = False if c.group == "alarm" else math.nan
            return lambda k: column[k - 1] if k else start
        array = {"state": self.state, "output_clean": self.y_clean, "output_measured": self.y_meas,
                 "input_commanded": self.u_cmd, "input_applied": self.u_applied, "fault": self.fault_values,
                 "fault_active": self.fault_active}[c.group]
        j = self._trigger_names()[c.group].index(c.name)  # (the columns are in the names' order)
        start = False if c.group == "fault_active" else math.nan
        return lambda k: array[k - 1, j] if k else start

    def triggers(self) -> dict:
        """Each triggered fault's firings so far: fault name -> [{fired_s, onset_s, stop_s}, ...]
        (onset None while its delay runs, stop None while it acts)."""
        return {f.name: [dict(e) for e in f.trigger.firings] for f in self.injector.triggered}

    def _check_size(self, where: str) -> None:
        """Refuse a run whose arrays would not fit, before anything is allocated: each control
        instant holds every channel once in the session and once more in the result."""
        plant = self.plant
        nx, ny, nu = len(plant.state_names), len(plant.output_names), len(plant.input_names)
        per_observer = sum(nx + len(o.fault_names) + len(o.disturbance_names) + len(o.residual_names)
                           + len(o.output_estimates) for o in self.observers)
        channels = (nx + 2 * ny + 2 * nu + 2 * len(self.injector.names) + len(self.disturbances.names)
                    + len(plant.disturbances()) + per_observer + len(self.thresholds) + 8)
        need = 2 * 8 * self.n * channels
        if need > MAX_RUN_BYTES:
            raise ConfigError(
                f"{where}: key 'duration' = {self.scenario['duration']!r}: {self.n} control instants x "
                f"{channels} channels need {need / 2**30:.1f} GiB; allowed: at most "
                f"{MAX_RUN_BYTES / 2**30:.0f} GiB (shorten the run or raise control_dt)")

    # -- lifecycle ---------------------------------------------------------------------------
    def reset(self) -> None:
        plant, n = self.plant, self.n
        plant.reset(self._x0)
        # One child per random consumer, spawned in a fixed order, so that adding a
        # fault never shifts another consumer's stream.
        fault_rng, self.controller_rng = np.random.default_rng(self.seed).spawn(2)
        self.injector.reset(fault_rng)
        self.controller.reset()
        nx, ny, nu = len(plant.state_names), len(plant.output_names), len(plant.input_names)
        self.t = np.arange(n) * self.control_dt
        self.state = np.full((n, nx), np.nan)
        self.y_clean = np.full((n, ny), np.nan)
        self.y_meas = np.full((n, ny), np.nan)
        self.u_cmd = np.full((n, nu), np.nan)
        self.u_applied = np.full((n, nu), np.nan)
        self.fault_values = np.zeros((n, len(self.injector.names)))
        self.fault_active = np.zeros((n, len(self.injector.names)), dtype=bool)
        self.disturbances.reset(self.t)
        self.disturbance_names = self._disturbance_names()
        self.disturbance_values = np.full((n, len(self.disturbance_names)), np.nan)
        # the truth's groups by name (mjfault.signals): columns of the blocks written per instant
        names = self.injector.names
        self.faults_true = {f: self.fault_values[:, j] for j, f in enumerate(names)}
        self.faults_active = {f: self.fault_active[:, j] for j, f in enumerate(names)}
        self.disturbances_true = {d: self.disturbance_values[:, j] for j, d in enumerate(self.disturbance_names)}
        # every estimate the divergence checks read, in two blocks (one compiled check per
        # instant): the observers' state estimates (n, observers, nx), and the scalar estimates
        # (n, m), whose columns are the per-name arrays
        # (the batch keeps its rows in the same blocks, mjfault.sim.vector)
        self._xhat_block = np.full((n, len(self.observers), nx), np.nan)
        self.state_est = {o.name: self._xhat_block[:, j] for j, o in enumerate(self.observers)}
        # (observer position, group, name) of each scalar estimate, in the block's column order
        self._scalar_columns = [(j, group, key) for j, o in enumerate(self.observers)
                                for group, keys in (("faults", o.fault_names), ("disturbances", o.disturbance_names),
                                                    ("outputs", o.output_estimates)) for key in keys]
        self._scalar_block = np.full((n, len(self._scalar_columns)), np.nan)
        self.faults_est, self.disturbances_est, self.outputs_est = {}, {}, {}
        for c, (j, group, key) in enumerate(self._scalar_columns):
            {"faults": self.faults_est, "disturbances": self.disturbances_est,
             "outputs": self.outputs_est}[group][f"{self.observers[j].name}/{key}"] = self._scalar_block[:, c]
        # the residuals and alarms as columns of one block each: an instant's are one row (an
        # outside controller, the gymnasium env, reads them so)
        residual_keys = [f"{o.name}/{r}" for o in self.observers for r in o.residual_names]
        self._residual_block = np.full((n, len(residual_keys)), np.nan)
        self.residuals = {key: self._residual_block[:, j] for j, key in enumerate(residual_keys)}
        self._alarm_block = np.zeros((n, len(self.thresholds)), dtype=bool)
        self.alarms = {key: self._alarm_block[:, j] for j, key in enumerate(self.thresholds)}
        # a controller may publish internal signals (dict ``signals``, fixed keys)
        self._controller_signals = self.controller.signals
        self.controller_signals = {key: np.full(n, np.nan) for key in self._controller_signals}
        self._times = tuple(self.t.tolist())  # Python floats for the scalar code of faults and profiles
        for fault in self.injector.triggered:
            fault.trigger.bind(self._trigger_reader, self._times, self.control_dt)
        self._u_prev = np.zeros(nu)
        self._y_held = np.full(ny, np.nan)  # what the observers see through a dropout
        # (array, key-or-None, threshold, alarm array) per estimate value, resolved once
        self._slots = []
        for o in self.observers:
            slots = [(self.faults_est[f"{o.name}/{f}"], "faults", f) for f in o.fault_names]
            slots += [(self.disturbances_est[f"{o.name}/{d}"], "disturbances", d) for d in o.disturbance_names]
            slots += [(self.outputs_est[f"{o.name}/{y}"], "outputs", y) for y in o.output_estimates]
            residuals = [(self.residuals[f"{o.name}/{r}"], r, self.thresholds.get(f"{o.name}/{r}"),
                          self.alarms.get(f"{o.name}/{r}")) for r in o.residual_names]
            self._slots.append((o, self.state_est[o.name], slots, residuals))
        self._estimates = {}
        # an observer may estimate only some plant states (its design model's); the rest stay NaN
        self._estimated = {o.name: list(range(nx) if o.estimated_states is None else o.estimated_states)
                           for o in self.observers}
        self._estimated_mask = np.zeros((len(self.observers), nx), dtype=bool)
        for j, o in enumerate(self.observers):
            self._estimated_mask[j, self._estimated[o.name]] = True
        # the checked arrays as one run's rows of a batch, (n, 1, .), for worst_rows
        self._checked = tuple(a[:, None] for a in (self.state, self.u_cmd, self.u_applied, self._xhat_block,
                                                   self._scalar_block))
        self._y_rows = self.y_clean[:, None]
        self._worst = np.zeros(1)
        self._env_flags, self._env_counts, self._env_out = self.envelope.rows(n, 1)
        self._units = None
        self.view = SessionView(self)
        self.k = 0
        self.physics_steps = 0
        self._wall = 0.0
        self._status, self._status_message, self._stop = "ok", "", None
        self._started = False
        self._sensed = False  # instant k sensed, its command not yet taken
        self._seen = None  # its Observation, once observe() asked for it

    def step(self, u=None) -> bool:
        """Simulate one control instant; False once the run is complete.

        ``u``: the commanded inputs at this instant (``input_names`` order) from a controller
        outside the session, in place of the scenario's own; it goes through the actuator
        faults like the scenario controller's command. Read what such a controller may know at
        this instant with :meth:`observe` first."""
        if self.k >= self.n:
            return False
        wall0 = _time.perf_counter()
        u = self._control(u)
        if u is not None:
            try:
                self.plant.advance(u, self.substeps)
            except SimulationDiverged as exc:
                self._wall += _time.perf_counter() - wall0
                self._diverged(exc)
            self._advanced()
        self._wall += _time.perf_counter() - wall0
        return self.k < self.n

    def observe(self) -> "Observation":
        """Steps 1-4 at the current instant t_k (parameter faults, sensors, sensor faults,
        observers, alarms), done once per instant: what a controller at t_k may know. The next
        :meth:`step` takes its command. The arrays are the session's own, valid until that step."""
        if self.k >= self.n:
            raise ConfigError(f"Session.observe: the run is complete ({self.n} instants)")
        if not self._sensed:
            wall0 = _time.perf_counter()
            self._sense()
            self._wall += _time.perf_counter() - wall0
        if self._seen is None:  # (built for an outside controller only: not in a run's own loop)
            self._seen = Observation(self.k, self._times[self.k], self._y_held, self._estimates)
        return self._seen

    def _diverged(self, exc: SimulationDiverged) -> None:
        """The plant failed over the last interval: the run ends with what it has."""
        self._stopped(type(exc), str(exc), exc.time, exc.channel)

    def _advanced(self) -> None:
        """Bookkeeping once the plant has held the last input over the interval."""
        self.physics_steps += self.substeps
        self._u_prev[:] = self.u_cmd[self.k - 1]

    def _sense(self) -> None:
        """Steps 1-4 of the module docstring at t_k."""
        k, t, plant, injector = self.k, self._times[self.k], self.plant, self.injector
        if injector.triggered:
            injector.update_triggers(k)
        injector.apply_parameters(t)
        plant.state(self.state[k])
        plant.outputs(self.y_clean[k])
        injector.apply_sensors(t, self.y_clean[k], self.y_meas[k])
        y = self._observed(self.y_meas[k])
        estimates = self._estimates
        for observer, xhat, slots, residuals in self._slots:
            if self._started:
                estimate = observer.update(t, self._u_prev, y)
            else:
                estimate = observer.reset(t, y)
                self._check_first_estimate(observer, estimate)
            estimates[observer.name] = estimate
            xhat[k] = estimate.xhat
            for array, group, key in slots:
                array[k] = getattr(estimate, group)[key]
            for array, key, threshold, alarm in residuals:
                value = estimate.residuals[key]
                array[k] = value
                if threshold is not None:
                    alarm[k] = value > threshold
        self._sensed = True
        if self.envelope.bounded:  # the true plant at t_k: inside its bounds?
            self.envelope.check_bounds(k, self._checked[0], self._y_rows, self._env_out)
            if self._env_out[0]:
                self.envelope_failed(k, t)

    def _check_first_estimate(self, observer, estimate) -> None:
        """An observer's first estimate has the plant's state shape and is finite where it says
        it estimates: a one-line error naming what to set, not a divergence at t = 0."""
        nx = len(self.plant.state_names)
        xhat = np.asarray(getattr(estimate, "xhat", None), dtype=float)
        where = f"{self.scenario.get('_where', self.scenario['name'])}: observer {observer.name!r}"
        if xhat.shape != (nx,):
            raise ConfigError(f"{where}: its Estimate.xhat has shape {xhat.shape}; allowed: ({nx},), the plant's "
                              f"states {', '.join(self.plant.state_names)} (NaN where it estimates none)")
        bad = [self.plant.state_names[i] for i in self._estimated[observer.name] if not math.isfinite(xhat[i])]
        if bad:
            raise ConfigError(f"{where}: its first state estimate is not finite on {', '.join(bad)}; an observer "
                              "that does not estimate every plant state sets estimated_states (the indices of "
                              "those it does, () for none)")

    def injection(self) -> dict:
        """Whether each fault the run accepted acted on its port while active (module docstring of
        :mod:`mjfault.faults.injector`): fault name -> active instants, instants on which its port
        differed (applied from commanded, measured from clean, the field from its original) and
        ``acted``. Several faults active on one channel at once share its difference."""
        n = self.k
        out = {}
        for j, f in enumerate(self.injector.faults):
            active = self.fault_active[:n, j]
            count = int(active.sum())
            if f.port == "parameter":
                acting = count if getattr(f, "field_changed", False) else 0
            else:
                a, b = (self.u_cmd, self.u_applied) if f.port == "actuator" else (self.y_clean, self.y_meas)
                idx = list(f.index)
                x, y = a[:n, idx], b[:n, idx]
                differ = ~((x == y) | (np.isnan(x) & np.isnan(y)))
                acting = int((differ.any(axis=1) & active).sum())
            out[f.name] = {"port": f.port, "kind": f.kind, "active_instants": count, "acting_instants": acting,
                           "acted": acting > 0}
        return out

    def _control(self, u_outside=None):
        """Steps 1-5 of the module docstring at t_k; the input the plant is to hold next (None
        after the last instant). Everything but the physics, which the batched engine steps
        for many runs at once. ``u_outside``: the command of a controller outside the session."""
        if not self._sensed:
            self._sense()
        k, t, plant, injector = self.k, self._times[self.k], self.plant, self.injector
        if u_outside is None:
            self.controller.command(t, self._y_held, self._estimates, self.u_cmd[k])
            for key, value in self._controller_signals.items():
                self.controller_signals[key][k] = value
        else:
            self._command(u_outside, self.u_cmd[k])  # (a bad command raises: t_k stays sensed)
        self._sensed, self._seen = False, None
        injector.apply_actuators(t, self.u_cmd[k], self.u_applied[k])
        self.fault_values[k] = injector.true_values
        self.fault_active[k] = injector.active
        # the scenario's disturbances, held over [t_k, t_k+1) like u_k, then the plant's own
        signals = self.disturbances.apply(k)
        ns = signals.shape[0]
        self.disturbance_values[k, :ns] = signals
        for j, value in enumerate(plant.disturbances().values()):
            self.disturbance_values[k, ns + j] = value
        self._check_finite(k, t)
        if self.envelope.saturating:
            self.envelope.check_saturation(k, self._checked[2], self._env_flags, self._env_counts, self._env_out)
            if self._env_out[0]:
                self.envelope_failed(k, t)
        self._started = True
        self.k = k + 1
        if self.k >= self.n:
            return None
        # an actuator delay (mismatch) hands the plant an older command
        return self.u_applied[k - self._delay if k >= self._delay else 0]

    def _command(self, u, out: np.ndarray) -> None:
        """An outside controller's command into ``out``: exactly one number per input (no
        broadcasting: a nominal plant's fault input would silently get the command too); a NaN
        or Inf is the run's divergence, found by the checks like the scenario controller's."""
        if np.shape(u) != out.shape:
            raise ConfigError(f"Session.step: u of shape {np.shape(u)}; allowed: {out.shape[0]} numbers "
                              f"({', '.join(self.plant.input_names)})")
        try:
            out[:] = u
        except (TypeError, ValueError):
            raise ConfigError(f"Session.step: u = {u!r}; allowed: {out.shape[0]} numbers "
                              f"({', '.join(self.plant.input_names)})") from None

    def _observed(self, y_meas: np.ndarray) -> np.ndarray:
        """The measurement the observers get: a dropped (NaN) sample holds the
        channel's last finite value, as a sample-and-hold input stage would;
        the recorded y_meas keeps the NaN."""
        held = self._y_held
        if math.isfinite(math.fsum(y_meas.tolist())):
            held[:] = y_meas
            return held
        finite = np.isfinite(y_meas)
        held[finite] = y_meas[finite]
        return held

    def _check_finite(self, k: int, t: float) -> None:
        """Stop on NaN/Inf or |value| > DIVERGENCE_BOUND (MuJoCo's own bound) in the
        state, the inputs or any estimate, so both plants fail alike."""
        # fast path: the largest |value| in one compiled call (NaN kept); only past the bound
        # are the values looked at one by one
        state, u_cmd, u_applied, xhat, scalars = self._checked
        worst_rows(k, state, u_cmd, u_applied, xhat, self._estimated_mask, scalars, self._worst)
        if self._worst.item(0) <= DIVERGENCE_BOUND:  # also False for NaN
            return
        estimates = {**self.faults_est, **self.disturbances_est, **self.outputs_est}
        checks = [("plant state", self.plant.state_names, self.state[k]),
                  ("control/commanded", self.plant.input_names, self.u_cmd[k]),
                  ("control/applied", self.plant.input_names, self.u_applied[k])]
        checks += [(f"estimate {name}", [self.plant.state_names[i] for i in self._estimated[name]],
                    arr[k, self._estimated[name]]) for name, arr in self.state_est.items()]
        checks += [(f"estimate {key}", ("value",), arr[k:k + 1]) for key, arr in estimates.items()]
        for label, names, vals in checks:
            bad = ~(np.abs(vals) <= DIVERGENCE_BOUND)
            if bad.any():
                name = names[int(np.flatnonzero(bad)[0])]
                self._fail(k, t, f"{label}/{name}",
                           f"value {float(vals[bad][0])!r} is NaN, Inf or larger than {DIVERGENCE_BOUND:g}")

    def envelope_failed(self, k: int, t: float) -> None:
        """Raise the LostControl of instant k: the true plant left the scenario's operating
        envelope (:mod:`mjfault.envelope`; its state and outputs are checked when they are
        sensed, its actuators' saturation when the command is applied). The batch calls it for
        a row its check flagged, once the row is copied in."""
        why = self.envelope.why(k, t, self.state, self.y_clean, self.u_applied, self._env_flags[:, 0],
                                self._unit_table())
        if why is None:  # pragma: no cover - the compiled check and the explanation disagree
            raise ConfigError(f"envelope: instant {k} flagged, but no bound is exceeded")
        channel, what = why
        self.k = k + 1
        self._stopped(LostControl, f"lost control at t = {t:.6g} s: {what}", float(t), channel)

    def _unit_table(self) -> dict:
        if self._units is None:
            self._units = dict(self.plant.units)
        return self._units

    def _fail(self, k: int, t: float, channel: str, what: str) -> None:
        self.k = k + 1
        self._stopped(SimulationDiverged, f"simulation diverged at t = {t:.6g} s on {channel}: {what}",
                      float(t), channel)

    def _stopped(self, kind: type, message: str, t: float, channel: str) -> None:
        """End the run with ``kind`` (a RunStopped) carrying what it simulated."""
        self._status, self._status_message = kind.status, message
        self._stop = {"time_s": t, "channel": channel}
        raise kind(message, time=t, channel=channel, partial=self.result()) from None

    # -- results -----------------------------------------------------------------------------
    def result(self) -> SimResult:
        """The run so far (all of it once ``step()`` returned False)."""
        n = self.k
        plant = self.plant
        return SimResult(
            scenario=self.scenario["name"], plant=self.plant_kind, seed=self.seed,
            physics_dt=self.physics_dt, control_dt=self.control_dt, t=self.t[:n].copy(),
            state_names=tuple(plant.state_names), output_names=tuple(plant.output_names),
            input_names=tuple(plant.input_names), **signal_arrays(self, n),
            physics_steps=self.physics_steps, control_steps=n, wall_time_s=self._wall,
            status=self._status, status_message=self._status_message, stop=self._stop,
            metrics_config=self.metrics_config, envelope=self.scenario.get("envelope", {}),
            thresholds=self.thresholds_record,
            designs=design_records(self.observers), units=self.units(),
            fault_kinds={f.name: f"{f.port} {f.kind}" for f in self.injector.faults},
        )

    def units(self) -> dict[str, dict[str, str]]:
        """The unit of every channel of the run (``SimResult.units``): the plant's table for its
        states, outputs and inputs; a fault's is its channels' unit (``1`` for a multiplicative
        kind, ``mixed: a, b`` where its channels differ); an estimate's or residual's is the
        observer's own (``Observer.units``) or that of the fault, disturbance or output it is
        named after."""
        plant = self.plant
        table = plant.units
        out = {"state": {n: table.get(n, "") for n in plant.state_names},
               "output": {n: table.get(n, "") for n in plant.output_names},
               "input": {n: table.get(n, "") for n in plant.input_names}}
        faults = {}
        for f in self.injector.faults:
            names = plant.input_names if f.port == "actuator" else plant.output_names
            if f.kind in ("loss_of_effectiveness", "gain"):
                faults[f.name] = "1"
            else:
                faults[f.name] = joint_unit(table.get(names[i], "") for i in getattr(f, "index", ()))
        out["fault"] = {n: faults.get(n, "") for n in self.injector.names}
        out["disturbance"] = {n: table.get(n, "") for n in self._disturbance_names()}
        estimates = {}
        for o in self.observers:
            own = o.units
            for name in (*o.fault_names, *o.disturbance_names, *o.output_estimates, *o.residual_names):
                estimates[f"{o.name}/{name}"] = own.get(name) or faults.get(name) or table.get(name, "")
        out["estimate"] = estimates
        return out

    def _disturbance_names(self) -> tuple[str, ...]:
        """The scenario's disturbances, then the plant's own signals (known before reset())."""
        return (*self.disturbances.names, *self.plant.disturbances())

    def stop(self, reason: str) -> SimResult:
        """End the run early (an error outside the physics); the result so far, status
        ``stopped`` with ``reason`` as its message."""
        self._status, self._status_message = "stopped", reason
        self._stop = {"time_s": float(self.t[self.k - 1]) if self.k else 0.0, "channel": ""}
        return self.result()

    def run(self, progress=None) -> SimResult:
        """Reset and step to the end. ``progress(k, n)``, if given, is called every ~1 % of
        the control steps (a progress bar), never inside a step."""
        self.reset()
        if progress is None:
            while self.step():
                pass
        else:
            every = max(1, self.n // 100)
            while self.step():
                if self.k % every == 0:
                    progress(self.k, self.n)
            progress(self.n, self.n)
        return self.result()


@compiled
def worst_rows(k, state, u_cmd, u_applied, xhat, estimated, scalars, out):
    """``out[r]`` = the largest |value| of run r at instant k over the checked arrays (n, N, .)
    (of ``xhat`` (n, N, observers, nx) the ``estimated`` states only); a NaN, once met, stays
    (nothing compares greater than it). A single run is a batch of one."""
    for r in range(state.shape[1]):
        worst = 0.0
        for arr in (state, u_cmd, u_applied, scalars):
            for j in range(arr.shape[2]):
                v = abs(arr[k, r, j])
                if v > worst or v != v:
                    worst = v
        for o in range(xhat.shape[2]):
            for j in range(xhat.shape[3]):
                if estimated[o, j]:
                    v = abs(xhat[k, r, o, j])
                    if v > worst or v != v:
                        worst = v
        out[r] = worst


def design_records(observers) -> dict:
    """Observer name -> how its LMI design was obtained: the run JSON's ``designs``."""
    out = {}
    for observer in observers:
        design = getattr(observer, "design", None)
        solves = getattr(design, "solves", ())
        if not solves:
            continue
        out[observer.name] = {
            "design_hash": design.design_hash,
            "solver_status": design.solver_status,
            "solves": [{"stage": r.stage, "solver": r.solver, "solver_version": r.solver_version,
                        "variant": r.variant, "status": r.status, "cached": r.cached,
                        "fallback": r.fallback} for r in solves],
        }
    return out


def run_scenario(scenario: dict, plant_kind: str = "mujoco", seed: int | None = None) -> SimResult:
    """Build, reset and run a session to the end."""
    return Session(scenario, plant_kind, seed).run()
