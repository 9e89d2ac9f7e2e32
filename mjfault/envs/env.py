"""A scenario as a gymnasium environment, its controller supplied from outside.

One episode is one run of the scenario (:class:`~mjfault.sim.runner.Session`) on one plant
kind, with the episode's faults (:mod:`mjfault.envs.faults`). At control instant t_k the agent
sees what the scenario's controller would see and commands the inputs; the actuator faults
act on the command and the plant holds it until t_{k+1}:

* **action**: the commanded inputs, the plant's actuators (``action_names``; not a paper's
  fault input, which stays 0), a Box with the actuators' ranges (the MJCF ``ctrlrange``, for
  both plant kinds). A command outside it is not clipped by the env: the MuJoCo plant clamps
  it as in any run, the nominal ODE takes it as the paper's model would.
* **observation**: the measured outputs (sensor faults and noise applied; a dropped sample
  holds its last finite value, as the scenario's controller sees it; ``outputs``: which of the
  plant's sensors, default all, the registered ids the paper's measured ones), and with
  ``observer_outputs=True`` also every observer's fault, disturbance and output estimates and
  residuals, and with ``observe_reference=True`` the tracking reference at t_k (last), float64
  (``observation_names``).
* **normalize=True**: actions in [-1, 1] (mapped affinely onto the actuators' ranges) and each
  observation entry as (x - center) / scale (``observation_center``, ``observation_scale``): an
  output with two-sided bounds in the operating envelope by their middle and half-width, every
  other entry by its range on the fault-free run under the scenario's own controller (noise
  kept), so 1 is the envelope's edge or the largest value a healthy run shows. The reward,
  terminations and ``info`` stay in physical units.
* **reward**, per unit time: the step from t_k to t_{k+1} earns
  ``-min(|e(t_{k+1})|, cap) * control_dt`` [unit s], so an episode's return is minus the
  integral of |e| over it, whatever the control period: e = (the tracked state or clean output)
  - (its reference). The tracked signal and reference come from the scenario's
  ``metrics.tracking`` (a state against the controller's reference, or an output against 0) or
  from the environment's ``tracking``: ``Tracking(signal, name, "healthy")`` scores against the
  fault-free run of the same scenario under its own controller (computed once per environment).
  ``cap`` (``error_cap``) is the largest |e| the episode can reach without ending: the width of
  the tracked signal's bounds in the operating envelope (both inside it: |e| <= hi - lo), or
  ``safe_error``, or the ``error_cap`` given.
* **the cost of ending early**: a step that ends the episode (terminated, below) earns
  ``-cap * (T - t_k + control_dt) + divergence_reward`` (T the duration): every step left at the
  worst rate, and one more. Staying in the envelope costs at most ``cap * (T - t_k)`` from t_k
  on, so no episode that ends early can return more than one that goes on (``divergence_reward``,
  default 0, is added on top: an extra penalty for the end itself; a positive one is refused).
* **terminated**: the run diverged (NaN/Inf, a MuJoCo warning, a value past 1e10: the
  session's own checks) or left the scenario's operating envelope (the safe set: the run's
  ``lost_control``, :mod:`mjfault.envelope`), the observation is NaN, Inf or past 1e10 (the
  observation box), or, where ``safe_error`` is given, |e| left it; ``info["reason"]`` says
  which, and ``step`` never raises for it.
* **truncated**: the scenario's duration is reached (its last control instant).
* **info**: ``t``; ``faults`` and ``faults_active``, the true fault values over the step just
  taken (every fault of the episode, by name; zeros at reset); ``y_clean``, the clean sensors
  at the new instant; ``residuals`` and ``alarms`` by ``"<observer>/<residual>"``;
  ``reference`` and ``tracking_error`` at the new instant; at reset also ``faults_drawn``, the
  episode's acting fault tables (none: a healthy episode), each with its ``shape``
  (``"abrupt"``: profile kind ``step``; ``"incipient"``: kind ``exponential``), and ``seed``,
  the run's seed.

``reset(seed=s)`` seeds the episode: with ``faults="scenario"`` the run is the scenario's
run with seed s (``mjfault run NAME --seed s``); with a :class:`FaultDistribution` the faults
are drawn from the generator seeded by s, and the run's seed is s. Without a seed, both come
from the environment's generator. ``options={"faults": [tables]}`` fixes one episode's faults.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from mjfault.api import Scenario, load
from mjfault.errors import ConfigError, RunStopped
from mjfault.kinds import PLANT_KINDS
from mjfault.limits import MAX_SEED
from mjfault.sim.runner import DIVERGENCE_BOUND, Session

from .faults import FaultDistribution

__all__ = ["FaultEnv", "Tracking", "ScenarioController"]

# (healthy run id, signal, index) -> the fault-free run's tracked signal (FaultEnv._healthy_reference)
_HEALTHY: dict[tuple, np.ndarray] = {}


@dataclass(frozen=True)
class Tracking:
    """What the reward scores: ``signal`` ``"state"`` or ``"output"`` (clean), ``name`` the
    plant's state or output, ``reference`` ``"controller"`` (the scenario controller's
    ``reference(t)``), ``"zero"`` or ``"healthy"`` (the fault-free run's own signal)."""

    signal: str
    name: str
    reference: str

    def __post_init__(self):
        if self.signal not in ("state", "output") or self.reference not in ("controller", "zero", "healthy"):
            raise ConfigError(f"Tracking({self.signal!r}, {self.name!r}, {self.reference!r}); allowed: "
                              "signal 'state' or 'output', reference 'controller', 'zero' or 'healthy'")


def _display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _real(value) -> bool:
    """A real number (not a bool, a complex or a string)."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _scenario_tracking(scenario: dict) -> Tracking | None:
    table = scenario["metrics"].get("tracking")
    if table is None:
        return None
    if "state" in table:
        return Tracking("state", table["state"], "controller")
    return Tracking("output", table["output"], "zero")


class FaultEnv(gym.Env):
    """Module docstring. ``scenario``: a name, a TOML path or a :class:`~mjfault.api.Scenario`;
    ``overrides``: as :func:`mjfault.load`; ``plant``: ``"mujoco"`` or ``"nominal"``."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, scenario: str | Scenario = "hydraulic-slider-combined", plant: str = "mujoco", *,
                 faults: str | FaultDistribution = "scenario", observer_outputs: bool = False,
                 observe_reference: bool = False, outputs=None, tracking: Tracking | None = None,
                 safe_error: float | None = None, divergence_reward: float = 0.0, overrides=None,
                 error_cap: float | None = None, normalize: bool = False,
                 render_mode: str | None = None, width: int = 480, height: int = 360):
        if plant not in PLANT_KINDS:
            raise ConfigError(f"FaultEnv: plant = {plant!r}; allowed: {', '.join(PLANT_KINDS)}")
        if not (faults == "scenario" or isinstance(faults, FaultDistribution)):
            raise ConfigError(f"FaultEnv: faults = {faults!r}; allowed: 'scenario' or a FaultDistribution")
        if render_mode not in (None, "human", "rgb_array"):
            raise ConfigError(f"FaultEnv: render_mode = {render_mode!r}; allowed: None, 'human', 'rgb_array'")
        if render_mode is not None and plant != "mujoco":
            raise ConfigError(f"FaultEnv: render_mode = {render_mode!r} draws the MJCF model; the nominal plant "
                              "is an ODE with no geometry (use plant = 'mujoco')")
        if render_mode == "human" and not _display():
            raise ConfigError("FaultEnv: render_mode = 'human' opens MuJoCo's viewer and needs a display (DISPLAY "
                              "is not set); allowed here: 'rgb_array', with MUJOCO_GL=egl (or osmesa) set before "
                              "Python starts")
        if safe_error is not None and not (_real(safe_error) and safe_error > 0):
            raise ConfigError(f"FaultEnv: safe_error = {safe_error!r}; allowed: None or a number > 0")
        if error_cap is not None and not (_real(error_cap) and math.isfinite(error_cap) and error_cap > 0):
            raise ConfigError(f"FaultEnv: error_cap = {error_cap!r}; allowed: None (from the envelope) or a "
                              "finite number > 0")
        if not (_real(divergence_reward) and math.isfinite(divergence_reward) and divergence_reward <= 0):
            raise ConfigError(f"FaultEnv: divergence_reward = {divergence_reward!r}; allowed: a finite number <= 0 "
                              "(a positive one could make leaving the envelope pay)")
        for key, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= 8192:
                raise ConfigError(f"FaultEnv: {key} = {value!r}; allowed: an integer 1..8192 (pixels)")
        if tracking is not None and not isinstance(tracking, Tracking):
            raise ConfigError(f"FaultEnv: tracking = {tracking!r}; allowed: None (the scenario's "
                              "metrics.tracking) or Tracking(signal, name, reference)")
        if not _display():  # (gymnasium's checker tries every mode the metadata lists)
            self.metadata = {**self.metadata, "render_modes": ["rgb_array"]}
        self.scenario = load(scenario, overrides)
        self.plant_kind = plant
        self.faults = faults
        self.observer_outputs = bool(observer_outputs)
        self.observe_reference = bool(observe_reference)
        self.safe_error = None if safe_error is None else float(safe_error)
        self.divergence_reward = float(divergence_reward)
        self.render_mode = render_mode
        self._size = (int(height), int(width))
        base = self.scenario.resolved()
        self.control_dt, self.duration = base["control_dt"], base["duration"]  # [s]: a step, an episode
        self.tracking = tracking or _scenario_tracking(base)
        if self.tracking is None:
            raise ConfigError(f"FaultEnv: scenario {self.scenario.name!r} has no metrics.tracking; give "
                              "tracking = Tracking(signal, name, reference) for the reward")
        # a session of the scenario as it is: the names and spaces every episode shares
        probe = Session(base, plant)
        p = probe.plant
        self.envelope = probe.envelope  # the safe set: leaving it ends the episode (mjfault.envelope)
        self.state_names, self.output_names, self.input_names = p.state_names, p.output_names, p.input_names
        self.units = dict(p.units)  # name -> unit of every state, input and output
        names = p.state_names if self.tracking.signal == "state" else p.output_names
        if self.tracking.name not in names:
            raise ConfigError(f"FaultEnv: tracking {self.tracking.signal} {self.tracking.name!r}; the plant's "
                              f"{self.tracking.signal}s: {', '.join(names)}")
        self._tracked = names.index(self.tracking.name)
        self.error_cap = self._error_cap(error_cap, probe)
        self._n = probe.n
        observed = p.output_names if outputs is None else tuple(outputs)
        unknown = [n for n in observed if n not in p.output_names]
        if unknown or not observed:
            raise ConfigError(f"FaultEnv: outputs = {outputs!r}; allowed: some of the plant's outputs "
                              f"({', '.join(p.output_names)})")
        self.observed_outputs = observed
        self._out_index = np.array([p.output_names.index(n) for n in observed], dtype=np.intp)
        self.action_names = tuple(n for n in p.input_names if n not in p.fault_inputs)
        index = [p.input_names.index(n) for n in self.action_names]
        # (a slice where the actuators are the first inputs: no fancy indexing per step)
        self._action_index = (slice(0, len(index)) if index == list(range(len(index)))
                              else np.array(index, dtype=np.intp))
        low, high = self._limits(base, p)
        self.action_space = gym.spaces.Box(low, high, dtype=np.float64)
        self._action_shape = self.action_space.shape
        self.observation_names = tuple(self._observation_names(probe))
        # the session's own divergence bound: a value past it ends the episode
        self.observation_space = gym.spaces.Box(-DIVERGENCE_BOUND, DIVERGENCE_BOUND,
                                                (len(self.observation_names),), np.float64)
        self._healthy = self._healthy_reference() if self.tracking.reference == "healthy" else None
        self.normalize = bool(normalize)
        self.action_low, self.action_high = low, high  # the physical box
        if self.normalize:
            if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
                raise ConfigError(f"FaultEnv: normalize = True needs finite actuator ranges; {self.action_names} "
                                  f"have [{low.tolist()}, {high.tolist()}]")
            self.observation_center, self.observation_scale = self._observation_scaling()
            self.action_space = gym.spaces.Box(-1.0, 1.0, low.shape, dtype=np.float64)
        self.session: Session | None = None
        self._done = True
        self._renderer = None
        self._render_data = None
        self.episode_faults: list[dict] = []

    # -- construction --------------------------------------------------------------------------
    def _limits(self, scenario: dict, plant) -> tuple[np.ndarray, np.ndarray]:
        """The actuators' ranges: the MJCF's, also for the nominal plant (the same actuators)."""
        from mjfault.config import plant_options_for
        from mjfault.plants import make_plant

        if plant.kind == "mujoco":
            low, high = plant.input_limits()
            names = plant.input_names
        else:
            true = make_plant(scenario["plant"], "mujoco", scenario["physics_dt"],
                              **plant_options_for(scenario, "mujoco"))
            low, high = true.input_limits()
            names = true.input_names
        lo = np.array([low[names.index(n)] if n in names else -np.inf for n in self.action_names])
        hi = np.array([high[names.index(n)] if n in names else np.inf for n in self.action_names])
        return lo, hi

    def _error_cap(self, given, probe) -> float:
        """The largest |e| a step is charged (module docstring, reward)."""
        if given is not None:
            return float(given)
        if self.safe_error is not None:
            return self.safe_error
        # its bound in the envelope, or that of the sensor (state) of the same name: the sensors
        # named after a state measure it (the slider's position, the car's yaw rate)
        bounds = sorted((group != self.tracking.signal, hi - lo) for group, name, lo, hi in self.envelope.labels
                        if name == self.tracking.name and math.isfinite(hi - lo))
        if bounds:
            return float(bounds[0][1])
        raise ConfigError(f"FaultEnv: the tracked {self.tracking.signal} {self.tracking.name!r} has no finite bounds in "
                          f"scenario {self.scenario.name!r}'s envelope, so nothing caps the reward; give "
                          "error_cap (the largest |error| a step is charged) or safe_error")

    def step_reward(self, error: float) -> float:
        """A step's reward from the tracking error at its end (module docstring)."""
        return -min(abs(error), self.error_cap) * self.control_dt

    def termination_reward(self, k: int) -> float:
        """The reward of a step from instant k that ends the episode (module docstring): every step
        left (n - 1 - k) at the cap, and one more."""
        return -self.error_cap * self.control_dt * (self._n - k) + self.divergence_reward

    def _observation_names(self, session: Session) -> list[str]:
        names = [f"y/{n}" for n in self.observed_outputs]
        if self.observer_outputs:
            session.reset()  # the estimate blocks and their column order
            label = {"faults": "fault_estimate", "disturbances": "disturbance_estimate",
                     "outputs": "output_estimate"}
            names += [f"{label[group]}/{session.observers[j].name}/{key}"
                      for j, group, key in session.view.scalar_columns]
            names += [f"residual/{key}" for key in session.residuals]
        if self.observe_reference:
            names.append(f"reference/{self.tracking.name}")
        return names

    def _observation_scaling(self) -> tuple[np.ndarray, np.ndarray]:
        """(center, scale) per observation entry, for ``normalize``: an output bounded on both sides
        in the envelope by its bounds' middle and half-width; every other entry by its range on the
        fault-free run under the scenario's own controller (its measurement noise kept): the middle
        and half the range, a constant entry by 1. Computed once per env."""
        from mjfault.faults.injector import healthy_twin

        healthy = self.scenario.variant({"faults": healthy_twin(self.scenario.resolved())["faults"]}).resolved()
        try:
            s = Session(healthy, self.plant_kind)
            s.run()
        except RunStopped as exc:
            raise ConfigError(f"FaultEnv: normalize: the fault-free run of {self.scenario.name!r} did not finish, "
                              f"so it sets no scale: {exc}") from None
        n = s.n
        y = s.y_meas[:n][:, self._out_index]
        columns = [y]
        if self.observer_outputs:
            columns += [s.view.estimate_rows[:n], s.view.residual_rows[:n]]
        if self.observe_reference:
            columns.append((s.view.state if self.tracking.signal == "state" else s.view.y_clean)[:n, self._tracked:
                                                                                                  self._tracked + 1])
        values = np.concatenate(columns, axis=1)
        with np.errstate(invalid="ignore"):
            lo, hi = np.nanmin(values, axis=0), np.nanmax(values, axis=0)
        center, scale = (hi + lo) / 2, (hi - lo) / 2
        bounds = {name: (b_lo, b_hi) for group, name, b_lo, b_hi in self.envelope.labels if group == "output"}
        for j, name in enumerate(self.observed_outputs):
            b = bounds.get(name)
            if b is not None and math.isfinite(b[1] - b[0]):
                center[j], scale[j] = (b[1] + b[0]) / 2, (b[1] - b[0]) / 2
        bad = ~(np.isfinite(scale) & (scale > 0))
        center[bad & ~np.isfinite(center)] = 0.0
        scale[bad] = 1.0
        return center, scale

    def _present(self, obs: np.ndarray) -> np.ndarray:
        """An observation as the agent gets it (normalised where asked; a new array)."""
        if self.normalize:
            return (obs - self.observation_center) / self.observation_scale
        return obs.copy()

    def action_of(self, u: np.ndarray) -> np.ndarray:
        """The action that commands ``u`` (the inverse of :meth:`raw_action`, up to round-off)."""
        if self.normalize:
            return 2.0 * (u - self.action_low) / (self.action_high - self.action_low) - 1.0
        return u

    def raw_action(self, action: np.ndarray) -> np.ndarray:
        """The physical command of an action (from [-1, 1] where normalised)."""
        if self.normalize:
            return self.action_low + (np.asarray(action, dtype=float) + 1.0) * 0.5 * (self.action_high - self.action_low)
        return action

    def _healthy_reference(self) -> np.ndarray:
        """The tracked signal of the fault-free run (no fault, no noise) under the scenario's
        own controller: the trajectory an FTC policy should keep the faulted plant on. Computed
        once per scenario, plant kind and tracked signal in a process (a vector env's copies
        share it)."""
        from mjfault.pipeline import run_id

        healthy = self.scenario.variant({"faults": []}).resolved()
        key = (run_id(healthy, self.plant_kind, healthy["seed"]), self.tracking.signal, self._tracked)
        if key not in _HEALTHY:
            try:
                result = Session(healthy, self.plant_kind).run()
            except RunStopped as exc:
                raise ConfigError(f"FaultEnv: the fault-free run of {self.scenario.name!r} did not finish, so it "
                                  f"is no reference: {exc}") from None
            signal = result.state if self.tracking.signal == "state" else result.y_clean
            if len(_HEALTHY) >= 32:  # a bound, for a process that builds envs of many scenarios
                _HEALTHY.pop(next(iter(_HEALTHY)))
            _HEALTHY[key] = signal[:, self._tracked].copy()
            _HEALTHY[key].flags.writeable = False
        return _HEALTHY[key]

    # -- episodes ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and not (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
                                     and 0 <= seed <= MAX_SEED):
            raise ConfigError(f"FaultEnv.reset: seed = {seed!r}; allowed: an integer 0..2**63-1")
        super().reset(seed=seed)
        return self._adopt(*self._episode(self.np_random, seed, options))

    def _adopt(self, session: Session, reference: np.ndarray, run_seed: int, faults: list[dict]):
        """Begin the episode of ``session`` (from :meth:`_episode`): reset's (obs, info)."""
        self.session, self._reference, self.episode_faults = session, reference, faults
        s = session
        self._u = np.zeros(len(self.input_names))
        self._track_array = s.view.state if self.tracking.signal == "state" else s.view.y_clean
        # the names of what the info reads at an instant, resolved once per episode
        self._fault_names = tuple(s.injector.names)
        self._residual_keys, self._alarm_keys = tuple(s.residuals), tuple(s.alarms)
        s.observe()
        self._done = False
        self._obs = self._observation()
        info = self._info(0, at_reset=True)
        # each table as the session got it, with its shape in the distribution's words
        info["faults_drawn"] = [dict(f, shape=FaultDistribution.shape_of(f)) for f in self.episode_faults]
        info["seed"] = run_seed
        return self._present(self._obs), info

    def _clone(self) -> "FaultEnv":
        """Another env of the same construction (spaces, tracking reference), no episode yet."""
        import copy

        other = copy.copy(self)
        other.session, other._renderer, other._render_data, other._done = None, None, None, True
        other._np_random = None
        return other

    def _episode(self, rng: np.random.Generator, seed: int | None, options: dict | None):
        """A new episode's (session, reset; the tracking reference (n,); the run's seed; its acting
        fault tables): its faults drawn from ``rng`` (module docstring). The native vector env
        builds its runs here."""
        run_seed = int(seed) if seed is not None else int(rng.integers(MAX_SEED))
        options = options or {}
        unknown = sorted(set(options) - {"faults"})
        if unknown:
            raise ConfigError(f"FaultEnv.reset: option {unknown[0]!r}; allowed: faults")
        base = self.scenario.resolved()
        if "faults" in options:
            drawn = list(options["faults"])
        elif self.faults == "scenario":
            drawn = None
        else:
            drawn = self.faults.draw(rng, self.plant_kind, base["duration"])
        if drawn is None:
            scenario = base
            faults = list(base["faults"])
        else:
            keep = self.faults.keep if isinstance(self.faults, FaultDistribution) else ("noise",)
            kept = [f for f in base["faults"] if f.get("kind") in keep]
            scenario = self.scenario.variant({"faults": kept + drawn}).resolved()
            faults = FaultDistribution.acting(drawn, base["duration"]) if "faults" not in options else drawn
        s = Session(scenario, self.plant_kind, seed=run_seed)
        s.reset()
        tr = self.tracking
        if tr.reference == "controller":
            ref = s.controller.reference
            if ref is None:
                raise ConfigError(f"FaultEnv: tracking reference 'controller': controller kind "
                                  f"{scenario['controller']['kind']!r} has no reference")
            reference = np.array([ref(t) for t in s.view.times])
        elif tr.reference == "zero":
            reference = np.zeros(s.n)
        else:
            reference = self._healthy
        return s, reference, run_seed, faults

    def _observation(self) -> np.ndarray:
        s = self.session
        y = s.view.held_outputs[self._out_index]  # (a new array)
        if not (self.observer_outputs or self.observe_reference):
            return y
        k = s.k
        parts = [y]
        if self.observer_outputs:
            parts += [s.view.estimate_rows[k], s.view.residual_rows[k]]
        if self.observe_reference:
            parts.append(self._reference[k:k + 1])
        return np.concatenate(parts)

    def _info(self, k: int, at_reset: bool = False) -> dict:
        s = self.session
        names = self._fault_names
        if at_reset:
            faults, active = dict.fromkeys(names, 0.0), dict.fromkeys(names, False)
        else:
            faults = dict(zip(names, s.fault_values[k - 1].tolist()))
            active = dict(zip(names, s.fault_active[k - 1].tolist()))
        return {"t": s.view.times[k], "faults": faults, "faults_active": active, "y_clean": s.view.y_clean[k].copy(),
                "residuals": dict(zip(self._residual_keys, s.view.residual_rows[k].tolist())),
                "alarms": dict(zip(self._alarm_keys, s.view.alarm_rows[k].tolist())),
                "reference": self._reference.item(k),
                "tracking_error": self._track_array.item(k, self._tracked) - self._reference.item(k)}

    def step(self, action):
        if self._done:
            raise ConfigError("FaultEnv.step: the episode is over (terminated or truncated); call reset()")
        s = self.session
        u = self._u
        k0 = s.k  # the instant the action is taken at
        try:
            if np.shape(action) != self._action_shape or np.iscomplexobj(action):  # no broadcasting, no
                raise ValueError                                                  # imaginary part dropped
            u[self._action_index] = self.raw_action(action)
        except (TypeError, ValueError):
            raise ConfigError(f"FaultEnv.step: action {' '.join(str(action).split())[:60]} of shape {np.shape(action)}; allowed: "
                              f"{len(self.action_names)} real numbers ({', '.join(self.action_names)})") from None
        try:
            s.step(u)
        except RunStopped as exc:  # diverged, or an actuator pinned at its limit (the envelope)
            return self._end(str(exc), k0)
        k = s.k
        try:
            s.observe()
        except RunStopped as exc:  # the plant at the new instant outside its operating envelope
            return self._end(str(exc), k0, self._info(k), stopped=True)
        obs = self._observation()
        info = self._info(k)
        error = info["tracking_error"]
        verdict = self._judge(obs, error, s.view.times[k])
        if verdict is not None and verdict[0] == "diverged":
            return self._end(verdict[1], k0, info)
        self._obs = obs
        if verdict is not None:  # left the safe set
            self._done = True
            info["reason"] = verdict[1]
            s.stop(info["reason"])  # the episode's result says why it ended
            return self._present(obs), self.termination_reward(k0), True, False, info
        reward = self.step_reward(error)
        if self.render_mode == "human":
            self.render()
        truncated = k >= s.n - 1
        self._done = truncated
        # (obs is a new array each step; the env keeps it only to return it again on divergence)
        return self._present(obs), reward, False, truncated, info

    def _judge(self, obs: np.ndarray, error: float, t: float) -> tuple[str, str] | None:
        """Whether the episode ends at this new instant, and why: ("diverged", reason) for an
        observation outside the box or a non-finite tracking error, ("safe set", reason) for
        |error| past ``safe_error``; None where it goes on. (The native vector env asks the same
        of each of its sub-envs.)"""
        values = obs.tolist()
        # finite (fsum is NaN or Inf with any of them) and inside the box
        if not (math.isfinite(math.fsum(values)) and -DIVERGENCE_BOUND <= min(values)
                and max(values) <= DIVERGENCE_BOUND):
            j = int(np.flatnonzero(~(np.abs(obs) <= DIVERGENCE_BOUND))[0])
            return "diverged", (f"observation {self.observation_names[j]} = {obs[j]!r} at t = {t:.6g} s "
                                f"is NaN, Inf or larger than {DIVERGENCE_BOUND:g}")
        if not math.isfinite(error):
            return "diverged", f"tracking error on {self.tracking.name} is not finite at t = {t:.6g} s"
        if self.safe_error is not None and abs(error) > self.safe_error:
            return "safe set", (f"left the safe set at t = {t:.6g} s: |{self.tracking.name} error| = "
                                f"{abs(error):.6g} > {self.safe_error:g}")
        return None

    def _end(self, reason: str, k0: int, info: dict | None = None, stopped: bool = False):
        """An episode that diverged or left its envelope on the step from instant ``k0``: the last
        finite observation, its cost, ``terminated`` and why. ``stopped``: the session has its
        status already."""
        self._done = True
        s = self.session
        if info is None:
            info = {"t": s.view.times[min(s.k, s.n - 1)]}
        elif not stopped:  # (an observation the env itself refused)
            s.stop(reason)
        info["reason"] = reason
        return self._present(self._obs), self.termination_reward(k0), True, False, info

    def episode_result(self):
        """The episode so far as a :class:`~mjfault.sim.result.SimResult` (every instant at which
        an action was taken; the recording wrapper writes it)."""
        if self.session is None:
            raise ConfigError("FaultEnv.episode_result: no episode yet; call reset()")
        return self.session.result()

    # -- rendering -----------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None or self.session is None:
            return None
        import mujoco

        plant = self.session.plant
        if self.render_mode == "human":
            return self._render_human(mujoco, plant)
        if self._renderer is None:
            height, width = self._size
            try:
                self._renderer = mujoco.Renderer(plant.model, height, width)
            except Exception as exc:  # no OpenGL context: mujoco.FatalError, PyOpenGL's errors, ...
                gl = os.environ.get("MUJOCO_GL")
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
                raise ConfigError(f"FaultEnv.render: no OpenGL context could be made (MUJOCO_GL = "
                                  f"{gl if gl is not None else 'unset'}: {first}); set MUJOCO_GL=egl (EGL, headless) "
                                  "or MUJOCO_GL=osmesa (software, needs libosmesa) before Python starts") from None
            self._render_data = mujoco.MjData(plant.model)
            self._camera = camera = mujoco.MjvCamera()
            camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            camera.trackbodyid = 1
            camera.distance = 3.0 * float(plant.model.stat.extent)
            camera.elevation, camera.azimuth = -20.0, 90.0
        # a copy of the state, so drawing never touches the plant's own mjData
        d = self._render_data
        d.qpos[:], d.qvel[:] = plant.data.qpos, plant.data.qvel
        if plant.model.na:
            d.act[:] = plant.data.act
        mujoco.mj_forward(plant.model, d)
        self._renderer.update_scene(d, self._camera)
        return self._renderer.render()

    def _render_human(self, mujoco, plant):
        """MuJoCo's passive viewer on a copy of the plant's state, synced at each call."""
        import mujoco.viewer

        if self._renderer is None:
            self._render_data = mujoco.MjData(plant.model)
            try:
                self._renderer = mujoco.viewer.launch_passive(plant.model, self._render_data)
            except Exception as exc:
                first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
                raise ConfigError(f"FaultEnv.render: MuJoCo's viewer did not open on display "
                                  f"{os.environ.get('DISPLAY')!r}: {first}") from None
        d = self._render_data
        with self._renderer.lock():
            d.qpos[:], d.qvel[:] = plant.data.qpos, plant.data.qvel
            mujoco.mj_forward(plant.model, d)
        self._renderer.sync()
        return None

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()


class ScenarioController:
    """The scenario's own controller as an outside policy of a :class:`FaultEnv`: built from
    the scenario's ``[controller]`` table and FTC mode, bound to the episode's observers,
    commanding from what :meth:`~mjfault.sim.runner.Session.observe` gives at each instant.
    ``policy(obs, info) -> action``; call :meth:`reset` after each ``env.reset``."""

    def __init__(self, env: FaultEnv):
        self.env = env.unwrapped
        self.controller = None

    def reset(self) -> None:
        from mjfault.control import ControllerContext, make_controller

        s = self.env.session
        scenario = s.scenario
        c = make_controller(scenario["controller"], "ScenarioController", ControllerContext(
            tuple(s.plant.input_names), tuple(s.plant.output_names), scenario.get("ftc", "none"), s.plant_kind))
        c.bind(s.control_dt)
        c.check_references(s.observers)
        c.reset()
        self.controller = c
        self._u = np.zeros(len(s.plant.input_names))

    def __call__(self, obs, info) -> np.ndarray:
        seen = self.env.session.observe()
        self.controller.command(seen.t, seen.y, seen.estimates, self._u)
        return self.env.action_of(self._u[self.env._action_index].copy())
