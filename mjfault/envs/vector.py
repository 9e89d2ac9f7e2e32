"""N episodes of one environment in lock-step on the batched engine: a native vector env.

``FaultVectorEnv("mjfault/Car4WS-v0", 64, plant="mujoco")`` runs 64 episodes of the env as one
:class:`~mjfault.sim.batch.BatchSession`: the plants are stepped by the compiled engine on the
threads, the faults and observers of all episodes update as rows (``mjfault.sim.vector``), and
the agent's actions replace the scenario's controller. Episode i is the
:class:`~mjfault.envs.env.FaultEnv` episode with the same seed and actions, bit for bit
(``tests/test_envs.py``): each sub-env draws its faults from its own generator, exactly as the
single env does, and the batch computes each run as its single run.

The episodes of a batch share one clock: they start together and are truncated together at
the scenario's duration. So the vector env does not reset a sub-env on its own
(``autoreset_mode`` is ``DISABLED``): a sub-env that terminated (divergence, safe set) stays
terminated, with its last observation and reward 0, until :meth:`reset` starts all of them
again (a partial ``reset_mask`` is refused). Where the runs cannot be stepped together (the
nominal plant, a controller or fault without a batched form) the vector env steps its
sub-envs one by one, the same episodes (``engine`` says which). ``reset(seed=s)`` seeds sub-env
i with s + i (gymnasium's convention), or takes a list of seeds.

Infos are arrays over the sub-envs: ``t``, ``reference``, ``tracking_error``, ``y_clean`` (N, ny), ``faults``,
``faults_active``, ``residuals``, ``alarms`` (name -> (N,)), ``reason`` (str, "" where the
sub-env goes on) with its mask ``_reason``; at reset also ``seed`` and ``faults_drawn`` (a list).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from mjfault.errors import ConfigError
from mjfault.limits import MAX_SEED
from mjfault.sim.batch import BatchSession

from .env import FaultEnv

__all__ = ["FaultVectorEnv"]


class FaultVectorEnv(VectorEnv):
    """Module docstring. ``env``: a registered id (``"mjfault/Car4WS-v0"``) or a
    :class:`FaultEnv`; ``kwargs`` go to ``gym.make``; ``threads``: the batch's stepping threads."""

    metadata = {"autoreset_mode": AutoresetMode.DISABLED}

    def __init__(self, env: str | FaultEnv, num_envs: int, *, threads: int | None = None, **kwargs):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ConfigError(f"FaultVectorEnv: num_envs = {num_envs!r}; allowed: an integer >= 1")
        template = gym.make(env, **kwargs).unwrapped if isinstance(env, str) else env.unwrapped
        if not isinstance(template, FaultEnv):
            raise ConfigError(f"FaultVectorEnv: env {env!r} is no mjfault FaultEnv")
        if template.render_mode is not None:
            raise ConfigError("FaultVectorEnv: render_mode is for single envs; allowed: None")
        self.template = template
        self.num_envs = num_envs
        self.threads = threads
        self.single_observation_space = template.observation_space
        self.single_action_space = template.action_space
        self.observation_space = batch_space(template.observation_space, num_envs)
        self.action_space = batch_space(template.action_space, num_envs)
        self.observation_names, self.action_names = template.observation_names, template.action_names
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self.batch: BatchSession | None = None
        self.engine = None
        self._envs: list[FaultEnv] | None = None

    # -- reset ---------------------------------------------------------------------------------
    def _seeds(self, seed) -> list:
        N = self.num_envs
        if seed is None:
            return [None] * N
        def whole(s) -> bool:
            return isinstance(s, (int, np.integer)) and not isinstance(s, bool) and 0 <= s <= MAX_SEED

        if whole(seed):
            if int(seed) + N - 1 > MAX_SEED:
                raise ConfigError(f"FaultVectorEnv.reset: seed = {seed!r}: seeds {seed}..{seed}+{N - 1} pass "
                                  "2**63-1; allowed: a smaller seed")
            return [int(seed) + i for i in range(N)]
        try:
            seeds = list(seed)
        except TypeError:
            raise ConfigError(f"FaultVectorEnv.reset: seed = {seed!r}; allowed: an integer 0..2**63-1 or "
                              f"{N} of them") from None
        if len(seeds) != N or not all(s is None or whole(s) for s in seeds):
            raise ConfigError(f"FaultVectorEnv.reset: seed = {seed!r}; allowed: one integer 0..2**63-1 or a "
                              f"list of {N} (integers or None; a float is no seed)")
        return [None if s is None else int(s) for s in seeds]

    def reset(self, *, seed=None, options: dict | None = None):
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None and not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_
                                     and mask.shape == (self.num_envs,)):
            raise ConfigError(f"FaultVectorEnv.reset: reset_mask = {mask!r}; allowed: a numpy bool array of "
                              f"shape ({self.num_envs},)")
        if mask is not None and not np.all(mask):
            raise ConfigError("FaultVectorEnv.reset: reset_mask resets some sub-envs; allowed: all of them "
                              "(the episodes of a batch share one clock, module docstring)")
        if options:
            raise ConfigError(f"FaultVectorEnv.reset: option {sorted(options)[0]!r}; allowed: reset_mask")
        seeds = self._seeds(seed)
        t = self.template
        episodes = []
        for i, s in enumerate(seeds):
            if s is not None or self._rngs[i] is None:
                # (a FaultEnv's own seeding: gymnasium's np_random of the seed)
                self._rngs[i] = seeding.np_random(None if s is None else int(s))[0]
            episodes.append(t._episode(self._rngs[i], s, None))
        self.batch = b = BatchSession(sessions=[e[0] for e in episodes], threads=self.threads)
        self._done = np.zeros(self.num_envs, dtype=bool)
        self._obs = np.zeros((self.num_envs, len(t.observation_names)))
        if b.control == "vectorised":
            self.engine = f"batch: {b.engine}"
            self._envs = None
            return self._start_rows(episodes)
        self.engine = f"one by one: {b.control}"
        self._envs = [t._clone() for _ in episodes]
        results = [env._adopt(*e) for env, e in zip(self._envs, episodes)]
        obs = np.stack([o for o, _ in results])
        self._obs[:] = obs
        infos = self._stack([i for _, i in results])
        return obs.copy(), infos

    def _start_rows(self, episodes):
        t, b = self.template, self.batch
        b.start()
        vc = b.rows
        N = self.num_envs
        self._U = np.zeros((N, len(t.input_names)))
        self._reference = np.stack([e[1] for e in episodes])  # (N, n)
        self._track = vc.state if t.tracking.signal == "state" else vc.y_clean
        s0 = b.sessions[0]
        self._fault_names = s0.injector.names
        self._residual_arrays = [(f"{o.name}/{key}", vc.est[j]["residuals"][key])
                                 for j, o in enumerate(s0.observers) for key in o.residual_names]
        b.observe()
        obs = self._rows_observation(0)
        self._obs[:] = obs
        infos = self._rows_info(0, at_reset=True)
        infos["seed"] = np.array([e[2] for e in episodes])
        infos["faults_drawn"] = [[dict(f) for f in e[3]] for e in episodes]
        return obs.copy(), infos

    # -- step ----------------------------------------------------------------------------------
    def step(self, actions):
        if self.batch is None:
            raise ConfigError("FaultVectorEnv.step: call reset() first")
        if np.iscomplexobj(actions):
            raise ConfigError("FaultVectorEnv.step: complex actions; allowed: real numbers")
        try:
            actions = np.asarray(actions, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"FaultVectorEnv.step: actions of type {type(actions).__name__}; allowed: "
                              f"real numbers of shape {self.action_space.shape}") from None
        if actions.shape != self.action_space.shape:
            raise ConfigError(f"FaultVectorEnv.step: actions of shape {actions.shape}; allowed: "
                              f"{self.action_space.shape}")
        if self._envs is not None:
            return self._step_one_by_one(actions)
        t, b = self.template, self.batch
        vc = b.rows
        N = self.num_envs
        rewards = np.zeros(N)
        terminated, truncated = self._done.copy(), np.zeros(N, dtype=bool)
        reasons = np.full(N, "", dtype=object)
        live = ~self._done
        if not live.any():
            raise ConfigError("FaultVectorEnv.step: every episode is over; call reset()")
        self._U[:, t._action_index] = actions
        was = vc.alive.copy()
        k0 = vc.k  # the instant the actions are taken at
        b.step(self._U)
        k = vc.k
        if vc.alive.any():
            b.observe()  # (a plant at t_k+1 outside the envelope stops here, as in the single env)
        stopped = was & ~vc.alive
        for i in np.flatnonzero(stopped):
            reasons[i] = b.results[i].status_message
            rewards[i] = t.termination_reward(k0)
        obs = self._rows_observation(k)
        infos = self._rows_info(k)
        error = infos["tracking_error"]
        for i in np.flatnonzero(vc.alive):
            verdict = t._judge(obs[i], error[i], vc.times[k])  # (the single env's own verdict)
            if verdict is None or verdict[0] != "diverged":
                self._obs[i] = obs[i]
            rewards[i] = t.step_reward(error[i]) if verdict is None else t.termination_reward(k0)
            if verdict is not None:
                reasons[i] = verdict[1]
                vc.stop(i, k, reasons[i])
        ended = live & (reasons != "")
        terminated |= ended
        if k >= vc.n - 1:
            truncated = live & ~ended
            vc.alive[truncated] = False
        self._done |= terminated | truncated
        infos["reason"], infos["_reason"] = reasons, reasons != ""
        return self._obs.copy(), rewards, terminated, truncated, infos

    def _rows_observation(self, k: int) -> np.ndarray:
        vc, t = self.batch.rows, self.template
        y = vc.held[:, t._out_index]
        if not (t.observer_outputs or t.observe_reference):
            return y
        parts = [y]
        if t.observer_outputs:
            parts.append(vc._scalar_block[k])
            if self._residual_arrays:
                parts.append(np.stack([a[k] for _, a in self._residual_arrays], axis=1))
        if t.observe_reference:
            parts.append(self._reference[:, k:k + 1])
        return np.concatenate(parts, axis=1)

    def _rows_info(self, k: int, at_reset: bool = False) -> dict:
        vc, t = self.batch.rows, self.template
        N = self.num_envs
        last = vc.fault_values[k - 1] if not at_reset else np.zeros((N, len(self._fault_names)))
        active = vc.fault_active[k - 1] if not at_reset else np.zeros((N, len(self._fault_names)), dtype=bool)
        return {"t": np.full(N, vc.times[k]),
                "faults": {name: last[:, j].copy() for j, name in enumerate(self._fault_names)},
                "faults_active": {name: active[:, j].copy() for j, name in enumerate(self._fault_names)},
                "y_clean": vc.y_clean[k].copy(),
                "residuals": {key: a[k].copy() for key, a in self._residual_arrays},
                "alarms": {key: a[k].copy() for key, a in vc.alarms.items()},
                "reference": self._reference[:, k].copy(),
                "tracking_error": self._track[k][:, t._tracked] - self._reference[:, k]}

    # -- the sub-envs one by one (runs that cannot be stepped together) ------------------------
    def _step_one_by_one(self, actions):
        N = self.num_envs
        if self._done.all():
            raise ConfigError("FaultVectorEnv.step: every episode is over; call reset()")
        rewards = np.zeros(N)
        terminated, truncated = self._done.copy(), np.zeros(N, dtype=bool)
        infos = []
        for i, env in enumerate(self._envs):
            if self._done[i]:
                infos.append(None)
                continue
            obs, rewards[i], terminated[i], truncated[i], info = env.step(actions[i])
            self._obs[i] = obs
            infos.append(info)
        self._done |= terminated | truncated
        return self._obs.copy(), rewards, terminated, truncated, self._stack(infos)

    def _stack(self, infos: list) -> dict:
        """The single envs' infos as the vector env's arrays (a finished sub-env's entries: 0)."""
        first = next(i for i in infos if i is not None)
        out = {"t": np.array([i["t"] if i else np.nan for i in infos]),
               "tracking_error": np.array([i.get("tracking_error", np.nan) if i else np.nan for i in infos]),
               "reference": np.array([i.get("reference", np.nan) if i else np.nan for i in infos]),
               "y_clean": np.stack([i["y_clean"] if i and "y_clean" in i else np.full_like(first["y_clean"], np.nan)
                                    for i in infos])}
        for group, dtype in (("faults", float), ("faults_active", bool), ("residuals", float), ("alarms", bool)):
            out[group] = {key: np.array([i[group][key] if i and group in i else 0 for i in infos], dtype=dtype)
                          for key in first[group]}
        reasons = np.array([i.get("reason", "") if i else "" for i in infos], dtype=object)
        out["reason"], out["_reason"] = reasons, reasons != ""
        if "seed" in first:
            out["seed"] = np.array([i["seed"] for i in infos])
            out["faults_drawn"] = [i["faults_drawn"] for i in infos]
        return out

    def episode_result(self, i: int):
        """Sub-env i's episode so far as a SimResult (every instant at which an action was taken)."""
        if self.batch is None:
            raise ConfigError("FaultVectorEnv.episode_result: no episode yet; call reset()")
        if self._envs is not None:
            return self._envs[i].episode_result()
        if self.batch.results[i] is not None:
            return self.batch.results[i]
        vc = self.batch.rows
        return vc.result_of(i, vc.k)
