"""N episodes of one environment on the batched engine: a native vector env.

``FaultVectorEnv("mjfault/Car4WS-v0", 64, plant="mujoco")`` runs 64 episodes of the env as a
:class:`~mjfault.sim.batch.BatchSession`: the plants are stepped by the compiled engine on the
threads, the faults and observers of all episodes update as rows (``mjfault.sim.vector``), and
the agent's actions replace the scenario's controller. Sub-env i is the
:class:`~mjfault.envs.env.FaultEnv` with the same seed and actions, episode after episode, bit
for bit (``tests/test_envs.py``): each sub-env draws its faults from its own generator, exactly
as the single env does, and the batch computes each run as its single run.

Episodes that start together share a clock: they form a *cohort*, one batch. A sub-env reset on
its own (autoreset, or a partial ``reset_mask``) leaves its cohort and starts a new one with the
sub-envs reset at the same step, so a training loop keeps most of its episodes batched while
each restarts when it ends. ``autoreset_mode`` (gymnasium's ``AutoresetMode``, default
``NEXT_STEP``): ``NEXT_STEP`` resets a sub-env at the step after it ended (that step ignores its
action and returns its first observation, reward 0, neither flag); ``SAME_STEP`` at the step it
ends (``infos["final_obs"]``, ``infos["final_info"]`` hold what it ended on, masked by
``_final_obs``); ``DISABLED`` never: an ended sub-env keeps its last observation, reward 0 and
``terminated`` until ``reset(options={"reset_mask": mask})`` (or ``reset()``) starts it again.
Where the runs cannot be stepped together (the nominal plant, a controller or fault without a
batched form) a cohort steps its sub-envs one by one, the same episodes (``engine`` says which,
for the cohort of the last full reset). ``reset(seed=s)`` seeds sub-env i with s + i
(gymnasium's convention), or takes a list of seeds; an autoreset draws from the sub-env's own
generator, as the single env's ``reset()`` does.

Infos are arrays over the sub-envs: ``t``, ``reference``, ``tracking_error``, ``y_clean`` (N, ny), ``faults``,
``faults_active``, ``residuals``, ``alarms`` (name -> (N,)), ``reason`` (str, "" where the
sub-env goes on) with its mask ``_reason``; where sub-envs (re)started at this call also ``seed``
(with its mask ``_seed``) and ``faults_drawn`` (a list, None where none started).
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
from .faults import FaultDistribution

__all__ = ["FaultVectorEnv"]

class _Rows:
    """A cohort stepped as rows of one batch (the batched engine)."""

    def __init__(self, template: FaultEnv, batch: BatchSession, episodes):
        self.template, self.batch = template, batch
        t = template
        batch.start()
        vc = batch.rows
        M = len(episodes)
        self.done = np.zeros(M, dtype=bool)
        self._U = np.zeros((M, len(t.input_names)))
        self._reference = np.stack([e[1] for e in episodes])  # (M, n)
        self._track = vc.state if t.tracking.signal == "state" else vc.y_clean
        s0 = batch.sessions[0]
        self._fault_names = s0.injector.names
        self._residual_arrays = [(f"{o.name}/{key}", vc.est[j]["residuals"][key])
                                 for j, o in enumerate(s0.observers) for key in o.residual_names]
        batch.observe()
        self.obs = self._observation(0)
        self.first_info = self._info(0, at_reset=True)
        self.first_info["reason"] = np.full(M, "", dtype=object)

    def leave(self, j: int) -> None:
        """Member j restarts elsewhere: its row is no longer stepped."""
        self.done[j] = True
        self.batch.rows.alive[j] = False

    def step(self, actions: np.ndarray, live: np.ndarray):
        """The members ``live`` (positions) take ``actions`` (M, na); (obs, rewards, terminated,
        truncated, infos) over all M members (the others' entries are not meaningful)."""
        t, b = self.template, self.batch
        vc = b.rows
        M = len(self.done)
        rewards = np.zeros(M)
        terminated, truncated = np.zeros(M, dtype=bool), np.zeros(M, dtype=bool)
        reasons = np.full(M, "", dtype=object)
        self._U[:, t._action_index] = actions
        was = vc.alive.copy()
        k0 = vc.k  # the instant the actions are taken at
        b.step(self._U)
        k = vc.k
        if vc.alive.any():
            b.observe()  # (a plant at t_k+1 outside the envelope stops here, as in the single env)
        for i in np.flatnonzero(was & ~vc.alive):
            reasons[i] = b.results[i].status_message
            rewards[i] = t.termination_reward(k0)
        obs = self._observation(k)
        infos = self._info(k)
        error = infos["tracking_error"]
        for i in np.flatnonzero(vc.alive):
            verdict = t._judge(obs[i], error[i], vc.times[k])  # (the single env's own verdict)
            if verdict is None or verdict[0] != "diverged":
                self.obs[i] = obs[i]
            rewards[i] = t.step_reward(error[i]) if verdict is None else t.termination_reward(k0)
            if verdict is not None:
                reasons[i] = verdict[1]
                b.results[i] = vc.stop(i, k, reasons[i])  # (its result ends here, as the single env's)
        stepped = live_mask(live, M)
        ended = (reasons != "") & stepped
        terminated |= ended
        if k >= vc.n - 1:
            truncated = stepped & ~ended
            vc.alive[truncated] = False
        self.done |= terminated | truncated
        infos["reason"] = reasons
        return self.obs.copy(), rewards, terminated, truncated, infos

    def _observation(self, k: int) -> np.ndarray:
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

    def _info(self, k: int, at_reset: bool = False) -> dict:
        vc, t = self.batch.rows, self.template
        M = len(self.done)
        last = vc.fault_values[k - 1] if not at_reset else np.zeros((M, len(self._fault_names)))
        active = vc.fault_active[k - 1] if not at_reset else np.zeros((M, len(self._fault_names)), dtype=bool)
        return {"t": np.full(M, vc.times[k]),
                "faults": {name: last[:, j].copy() for j, name in enumerate(self._fault_names)},
                "faults_active": {name: active[:, j].copy() for j, name in enumerate(self._fault_names)},
                "y_clean": vc.y_clean[k].copy(),
                "residuals": {key: a[k].copy() for key, a in self._residual_arrays},
                "alarms": {key: a[k].copy() for key, a in vc.alarms.items()},
                "reference": self._reference[:, k].copy(),
                "tracking_error": self._track[k][:, t._tracked] - self._reference[:, k]}

    def result(self, j: int):
        if self.batch.results[j] is not None:
            return self.batch.results[j]
        vc = self.batch.rows
        return vc.result_of(j, vc.k)


def live_mask(live: np.ndarray, M: int) -> np.ndarray:
    mask = np.zeros(M, dtype=bool)
    mask[live] = True
    return mask


class _OneByOne:
    """A cohort of single envs stepped one after another (runs that cannot be stepped together)."""

    def __init__(self, template: FaultEnv, episodes):
        self.envs = [template._clone() for _ in episodes]
        for env in self.envs:  # (the vector env maps actions and observations itself)
            env.normalize = False
        results = [env._adopt(*e) for env, e in zip(self.envs, episodes)]
        self.done = np.zeros(len(episodes), dtype=bool)
        self.obs = np.stack([o for o, _ in results])
        self.first_info = _stack([i for _, i in results])
        self.first_info["reason"] = np.full(len(episodes), "", dtype=object)

    def leave(self, j: int) -> None:
        self.done[j] = True

    def step(self, actions: np.ndarray, live: np.ndarray):
        M = len(self.done)
        rewards = np.zeros(M)
        terminated, truncated = np.zeros(M, dtype=bool), np.zeros(M, dtype=bool)
        infos = [None] * M
        for i in live:
            obs, rewards[i], terminated[i], truncated[i], infos[i] = self.envs[i].step(actions[i])
            self.obs[i] = obs
        self.done |= terminated | truncated
        return self.obs.copy(), rewards, terminated, truncated, _stack(infos, self.first_info)

    def result(self, j: int):
        return self.envs[j].episode_result()


def _stack(infos: list, like: dict | None = None) -> dict:
    """Single envs' infos as arrays (a sub-env not stepped, or ended inside its session's step
    with only ``t`` and ``reason``: NaN, 0). ``like``: a full info of the same envs (its names)."""
    if like is not None:
        first = {"y_clean": like["y_clean"][0], **{g: like[g] for g in ("faults", "faults_active", "residuals", "alarms")}}
    else:
        first = next(i for i in infos if i is not None and "y_clean" in i)
    out = {"t": np.array([i["t"] if i else np.nan for i in infos], dtype=float),
           "tracking_error": np.array([i.get("tracking_error", np.nan) if i else np.nan for i in infos]),
           "reference": np.array([i.get("reference", np.nan) if i else np.nan for i in infos]),
           "y_clean": np.stack([i["y_clean"] if i and "y_clean" in i else np.full_like(first["y_clean"], np.nan)
                                for i in infos])}
    for group, dtype in (("faults", float), ("faults_active", bool), ("residuals", float), ("alarms", bool)):
        out[group] = {key: np.array([i[group][key] if i and group in i else 0 for i in infos], dtype=dtype)
                      for key in first[group]}
    out["reason"] = np.array([i.get("reason", "") if i else "" for i in infos], dtype=object)
    return out


def _empty_infos(like: dict, N: int) -> dict:
    """An infos dict of N sub-envs shaped as ``like`` (a cohort's), every entry unset."""
    out = {"t": np.full(N, np.nan), "tracking_error": np.full(N, np.nan), "reference": np.full(N, np.nan),
           "y_clean": np.full((N,) + like["y_clean"].shape[1:], np.nan)}
    for group, dtype in (("faults", float), ("faults_active", bool), ("residuals", float), ("alarms", bool)):
        out[group] = {key: np.zeros(N, dtype=dtype) for key in like[group]}
    out["reason"] = np.full(N, "", dtype=object)
    return out


def _scatter(out: dict, part: dict, to: np.ndarray, rows: np.ndarray) -> None:
    """``part``'s entries ``rows`` (a cohort's) into ``out``'s entries ``to`` (the sub-envs')."""
    for key in ("t", "tracking_error", "reference", "y_clean", "reason"):
        out[key][to] = part[key][rows]
    for group in ("faults", "faults_active", "residuals", "alarms"):
        for key, arr in part[group].items():
            out[group][key][to] = arr[rows]


def _short(value) -> str:
    """A value for a one-line message (an array by its shape and type)."""
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    return " ".join(repr(value).split())[:80]


class FaultVectorEnv(VectorEnv):
    """Module docstring. ``env``: a registered id (``"mjfault/Car4WS-v0"``) or a
    :class:`FaultEnv`; ``kwargs`` go to ``gym.make``; ``threads``: the batch's stepping threads;
    ``autoreset_mode``: an ``AutoresetMode`` or its value (default ``"NextStep"``)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, env: str | FaultEnv, num_envs: int, *, threads: int | None = None,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP, **kwargs):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ConfigError(f"FaultVectorEnv: num_envs = {num_envs!r}; allowed: an integer >= 1")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ConfigError(f"FaultVectorEnv: autoreset_mode = {autoreset_mode!r}; allowed: "
                              f"{', '.join(repr(m.value) for m in AutoresetMode)}") from None
        template = gym.make(env, **kwargs).unwrapped if isinstance(env, str) else env.unwrapped
        if not isinstance(template, FaultEnv):
            raise ConfigError(f"FaultVectorEnv: env {env!r} is no mjfault FaultEnv")
        if template.render_mode is not None:
            raise ConfigError("FaultVectorEnv: render_mode is for single envs; allowed: None")
        self.metadata = dict(self.metadata, autoreset_mode=mode)
        self.autoreset_mode = mode
        self.template = template
        self.num_envs = num_envs
        self.threads = threads
        self.single_observation_space = template.observation_space
        self.single_action_space = template.action_space
        self.observation_space = batch_space(template.observation_space, num_envs)
        self.action_space = batch_space(template.action_space, num_envs)
        self.observation_names, self.action_names = template.observation_names, template.action_names
        self._rngs: list[np.random.Generator | None] = [None] * num_envs
        self._member: list | None = None  # sub-env i -> (its cohort, its position there)
        self.engine = None
        self.cohorts = 0  # cohorts started so far (the first reset's is one)

    # -- reset ---------------------------------------------------------------------------------
    def _seeds(self, seed) -> list:
        N = self.num_envs
        if seed is None:
            return [None] * N
        def whole(s) -> bool:
            return isinstance(s, (int, np.integer)) and not isinstance(s, bool) and 0 <= s <= MAX_SEED

        if whole(seed):
            if int(seed) + N - 1 > MAX_SEED:
                raise ConfigError(f"FaultVectorEnv.reset: seed = {_short(seed)}: seeds {seed}..{seed}+{N - 1} pass "
                                  "2**63-1; allowed: a smaller seed")
            return [int(seed) + i for i in range(N)]
        try:
            seeds = list(seed)
        except TypeError:
            raise ConfigError(f"FaultVectorEnv.reset: seed = {_short(seed)}; allowed: an integer 0..2**63-1 or "
                              f"{N} of them") from None
        if len(seeds) != N or not all(s is None or whole(s) for s in seeds):
            raise ConfigError(f"FaultVectorEnv.reset: seed = {_short(seed)}; allowed: one integer 0..2**63-1 or a "
                              f"list of {N} (integers or None; a float is no seed)")
        return [None if s is None else int(s) for s in seeds]

    def reset(self, *, seed=None, options: dict | None = None):
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        N = self.num_envs
        if mask is not None and not (isinstance(mask, np.ndarray) and mask.dtype == np.bool_
                                     and mask.shape == (N,) and mask.any()):
            raise ConfigError(f"FaultVectorEnv.reset: reset_mask = {_short(mask)}; allowed: a numpy bool array of "
                              f"shape ({N},) with at least one True")
        if options:
            raise ConfigError(f"FaultVectorEnv.reset: option {sorted(options)[0]!r}; allowed: reset_mask")
        if mask is not None and self._member is None and not mask.all():
            raise ConfigError("FaultVectorEnv.reset: reset_mask before the first reset; allowed: all True")
        seeds = self._seeds(seed)
        which = np.arange(N) if mask is None else np.flatnonzero(mask)
        if self._member is None or len(which) == N:
            self._member = [None] * N
            self._done = np.zeros(N, dtype=bool)
            self._autoreset = np.zeros(N, dtype=bool)
            self._ended = np.zeros((N, 2), dtype=bool)  # (terminated, truncated) of each ended sub-env
            self._obs = np.zeros((N, len(self.template.observation_names)))
        part = self._start(which, [seeds[i] for i in which])
        if len(which) == N:
            self.engine = part.engine
        obs = self.template._present(self._obs)
        infos = _empty_infos(part.first_info, N)
        self._fill_start(infos, which, part)
        infos["_reason"] = infos["reason"] != ""
        return obs, infos

    def _start(self, which: np.ndarray, seeds: list):
        """Sub-envs ``which`` begin new episodes (seeds as given, None: their own generators) as
        one cohort; their old cohorts let them go."""
        t = self.template
        episodes = []
        for i, s in zip(which, seeds):
            if s is not None or self._rngs[i] is None:
                # (a FaultEnv's own seeding: gymnasium's np_random of the seed)
                self._rngs[i] = seeding.np_random(None if s is None else int(s))[0]
            episodes.append(t._episode(self._rngs[i], s, None))
            if self._member[i] is not None:
                cohort, j = self._member[i]
                cohort.leave(j)
        batch = BatchSession(sessions=[e[0] for e in episodes], threads=self.threads)
        if batch.control == "vectorised":
            part = _Rows(t, batch, episodes)
            part.engine = f"batch: {batch.engine}"
        else:
            part = _OneByOne(t, episodes)
            part.engine = f"one by one: {batch.control}"
        part.members = np.asarray(which)
        part.start_seeds = [e[2] for e in episodes]
        part.drawn = [[dict(f, shape=FaultDistribution.shape_of(f)) for f in e[3]] for e in episodes]
        for j, i in enumerate(which):
            self._member[i] = (part, j)
        self._obs[which] = part.obs
        self._done[which] = False
        self._autoreset[which] = False
        self._ended[which] = False
        self.cohorts += 1
        return part

    def _fill_start(self, infos: dict, which: np.ndarray, part) -> None:
        """A new cohort's first observations' infos into ``infos`` (entries ``which``)."""
        _scatter(infos, part.first_info, which, np.arange(len(which)))
        N = self.num_envs
        seeds = infos.setdefault("seed", np.zeros(N, dtype=np.int64))
        started = infos.setdefault("_seed", np.zeros(N, dtype=bool))
        drawn = infos.setdefault("faults_drawn", [None] * N)
        for j, i in enumerate(which):
            seeds[i], started[i], drawn[i] = part.start_seeds[j], True, part.drawn[j]

    # -- step ----------------------------------------------------------------------------------
    def step(self, actions):
        if self._member is None:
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
        N = self.num_envs
        t = self.template
        actions = t.raw_action(actions)
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._done.all():
            raise ConfigError("FaultVectorEnv.step: every episode is over; call reset()")
        rewards = np.zeros(N)
        terminated, truncated = np.zeros(N, dtype=bool), np.zeros(N, dtype=bool)
        if mode == AutoresetMode.DISABLED:  # an ended sub-env keeps saying how it ended
            terminated[self._done], truncated[self._done] = self._ended[self._done, 0], self._ended[self._done, 1]
        restart = np.flatnonzero(self._autoreset) if mode == AutoresetMode.NEXT_STEP else np.array([], dtype=int)
        stepping = ~self._done
        infos = None
        cohorts = {}
        for i in np.flatnonzero(stepping):
            cohort, j = self._member[i]
            cohorts.setdefault(id(cohort), (cohort, [], []))[1].append(j)
            cohorts[id(cohort)][2].append(i)
        for cohort, rows, subs in cohorts.values():
            rows, subs = np.array(rows), np.array(subs)
            M = len(cohort.done)
            acts = np.zeros((M,) + self.single_action_space.shape)
            acts[rows] = actions[subs]
            obs, r, te, tr, part = cohort.step(acts, rows)
            if infos is None:
                infos = _empty_infos(part, N)
            self._obs[subs] = obs[rows]
            rewards[subs], terminated[subs], truncated[subs] = r[rows], te[rows], tr[rows]
            _scatter(infos, part, subs, rows)
        ended = stepping & (terminated | truncated)
        self._done |= ended
        self._ended[ended, 0], self._ended[ended, 1] = terminated[ended], truncated[ended]
        if mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(N, None, dtype=object)
            final_info = np.full(N, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = t._present(self._obs[i])
                final_info[i] = {key: infos[key][i] for key in ("t", "reason", "reference", "tracking_error")}
                final_info[i]["y_clean"] = infos["y_clean"][i].copy()
                for group in ("faults", "faults_active", "residuals", "alarms"):
                    final_info[i][group] = {key: arr[i] for key, arr in infos[group].items()}
            restart = np.flatnonzero(ended)
        if len(restart):
            part = self._start(restart, [None] * len(restart))
            if infos is None:
                infos = _empty_infos(part.first_info, N)
            keep_reason = infos["reason"].copy()
            self._fill_start(infos, restart, part)
            if mode == AutoresetMode.SAME_STEP:
                infos["reason"] = keep_reason  # (why each ended; the final obs are in final_obs)
                infos["final_obs"], infos["_final_obs"] = final_obs, ended.copy()
                infos["final_info"], infos["_final_info"] = final_info, ended.copy()
        if mode == AutoresetMode.NEXT_STEP:
            self._autoreset = ended.copy()
        infos["_reason"] = infos["reason"] != ""
        return t._present(self._obs), rewards, terminated, truncated, infos

    def episode_result(self, i: int):
        """Sub-env i's current (or last) episode so far as a SimResult (every instant at which an
        action was taken)."""
        if self._member is None:
            raise ConfigError("FaultVectorEnv.episode_result: no episode yet; call reset()")
        cohort, j = self._member[i]
        return cohort.result(j)
