"""N runs of one scenario structure in lock-step: the batched engine.

Each run keeps its own :class:`~mjfault.sim.runner.Session` (its faults, observers,
controller, seed, mismatch and result arrays, built and validated exactly as a single
run's), and the batch advances them together, one control instant at a time:

1. every run does its control instant (``Session._control``: sensors, faults,
   observers, controller) and hands over the input its plant is to hold;
2. the plants of all runs are stepped at once (below);
3. every run does its bookkeeping (``Session._advanced``).

**Plants.** MuJoCo plants whose per-step physics is a compiled kernel
(:mod:`mjfault.plants.kernels`), or that have none, are stepped together: their
states and user inputs are gathered into (N, .) arrays, and each physics step is
the kernel over all N rows followed by one ``mujoco.rollout`` call over the N models
(MuJoCo's own thread pool, ``threads`` threads); the states go back into each run's
``mjData`` once per control period. ``mujoco.rollout`` sets a run's full physics
state and user inputs and calls ``mj_step``, exactly what the single run does, and the
kernel is the same compiled code the single run calls, elementwise over runs, so run i
of a batch equals the single run with the same seed and overrides bit for bit
(``tests/test_batch.py``, every shipped scenario). This needs a step to depend on
the state alone: no constraint warm start (the hydraulic slider's MJCF disables it;
the other models have no constraints) -- a model with both is stepped run by run.

Stepped **run by run** (correct, not faster; the batch then only saves nothing): the
nominal ODE plants, and MuJoCo plants with a Python ``custom_physics`` and no kernel.
Observers, controllers and faults are updated run by run for now (each run's own
objects, so equal by construction); their vectorised updates are issue 13's next step.

**Divergence.** MuJoCo's warnings live in the rollout threads' ``mjData``, not per run, so
the batch watches every run's states after every physics step instead: a run is flagged
when a state leaves MuJoCo's bound (NaN, Inf, |x| > 1e10) or a velocity changes faster than
``ACCELERATION_FLAG`` (1e7, a thousandth of MuJoCo's own qacc bound: conservative, since
flagging a healthy run only costs re-stepping it). Auto-reset is switched off in the batch's
models so that a bad step is not silently replaced by the reset state. A flagged run is
re-stepped over the period on its own plant (its ``mjData`` still holds the state before
it): that is the single run's own stepping, which raises the single run's
:class:`~mjfault.errors.SimulationDiverged` with the exact time and channel (the run stops
with its partial result and status; the others go on), or, for a run flagged but healthy,
gives the same state the batch computed.
"""

from __future__ import annotations

import math
import os
import time as _time

import mujoco
import numpy as np
from mujoco import rollout as _rollout

from mjfault.errors import ConfigError, SimulationDiverged
from mjfault.limits import MAX_SEED
from mjfault.plants.base import MujocoPlant
from mjfault.sim.result import SimResult
from mjfault.sim.runner import DIVERGENCE_BOUND, Session

__all__ = ["BatchSession", "MAX_BATCH"]

MAX_BATCH = 4096  # runs per batch: a bound on memory, far above where batching stops paying
ACCELERATION_FLAG = 1e7  # |d qvel / dt| that makes the batch re-step a run on its own (see above)

_STATE = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
_CONTROL = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED
               | mujoco.mjtState.mjSTATE_XFRC_APPLIED | mujoco.mjtState.mjSTATE_USERDATA)
# the structure every run of a batch must share (lock-step needs the same clock)
_STRUCTURE = ("plant", "duration", "physics_dt", "control_dt")


def _layout(model, spec: int) -> dict[int, slice]:
    """Where each component of a state specification sits in ``mj_getState``'s vector."""
    out, at = {}, 0
    for bit in range(int(mujoco.mjtState.mjNSTATE)):
        flag = 1 << bit
        if spec & flag:
            size = mujoco.mj_stateSize(model, flag)
            out[flag] = slice(at, at + size)
            at += size
    return out


class _RunByRun:
    """Plants that step themselves (nominal ODEs, Python custom physics)."""

    def __init__(self, sessions):
        self.plants = [s.plant for s in sessions]
        self.substeps = sessions[0].substeps

    def advance(self, runs, inputs) -> dict[int, SimulationDiverged]:
        failed = {}
        for i, u in zip(runs, inputs):
            try:
                self.plants[i].advance(u, self.substeps)
            except SimulationDiverged as exc:
                failed[i] = exc
        return failed


class _Rollout:
    """MuJoCo plants stepped together: the physics kernel over all rows, then ``mujoco.rollout``."""

    def __init__(self, sessions, threads: int):
        plants = [s.plant for s in sessions]
        first = plants[0]
        self.plants = plants
        self.models = [p.model for p in plants]
        self.n = n = len(plants)
        self.substeps = sessions[0].substeps
        m = first.model
        self.state_size = mujoco.mj_stateSize(m, _STATE)
        self.control_size = mujoco.mj_stateSize(m, _CONTROL)
        self.kernel = first.physics_kernel
        self.index = first.kernel_index()
        self.S = np.zeros((n, self.state_size))
        self.C = np.zeros((n, self.control_size))
        self.P = np.zeros((n, first.kernel_param_count))
        for i, plant in enumerate(plants):
            plant.bind_params(self.P[i:i + 1])  # the plant's parameters live in the batch's row
            # a bad step must leave its NaN/huge values for the checks, not MuJoCo's reset state
            plant.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        s, c = _layout(m, _STATE), _layout(m, _CONTROL)
        f = mujoco.mjtState
        self.qpos, self.qvel = self.S[:, s[f.mjSTATE_QPOS]], self.S[:, s[f.mjSTATE_QVEL]]
        self.act = self.S[:, s[f.mjSTATE_ACT]]
        self.ctrl, self.qfrc = self.C[:, c[f.mjSTATE_CTRL]], self.C[:, c[f.mjSTATE_QFRC_APPLIED]]
        self.xfrc, self.userdata = self.C[:, c[f.mjSTATE_XFRC_APPLIED]], self.C[:, c[f.mjSTATE_USERDATA]]
        # what the divergence checks read: qpos, qvel, act (bound) and qvel (rate)
        self.checked = np.arange(s[f.mjSTATE_QPOS].start, s[f.mjSTATE_ACT].stop)
        self.vel = np.arange(s[f.mjSTATE_QVEL].start, s[f.mjSTATE_QVEL].stop)
        self.dv_flag = ACCELERATION_FLAG * float(m.opt.timestep)
        self.bad = np.zeros(n, dtype=bool)
        steps = self.substeps if self.kernel is None else 1  # no kernel: the period in one call
        self.out = np.zeros((n, steps, self.state_size))
        self.controls = np.zeros((n, steps, self.control_size))
        self.nthread = max(1, min(threads, n))
        self.datas = [mujoco.MjData(m) for _ in range(self.nthread)]
        self.pool = _rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        # one chunk per thread: rollout's default (N / 10 threads) costs ~40 % more at N = 64
        self.chunk = -(-n // self.nthread)

    @staticmethod
    def accepts(sessions) -> str | None:
        """None if the plants can be stepped together, else why not."""
        plants = [s.plant for s in sessions]
        first = plants[0]
        if not isinstance(first, MujocoPlant):
            return f"the {first.kind} plant integrates its own ODE"
        if first._custom and not first._kernel_only:
            return f"{type(first).__name__} has its per-step physics in Python, not as a kernel"
        m0 = first.model
        sizes = ("nq", "nv", "na", "nu", "nbody", "nuserdata", "nsensordata", "nmocap", "neq")
        for p in plants:
            m = p.model
            if type(p) is not type(first) or any(getattr(m, k) != getattr(m0, k) for k in sizes):
                return "the runs' models differ in size"
            if not np.array_equal(p.kernel_index(), first.kernel_index()):
                return "the runs' models differ in layout"
            constrained = m.njnt and (m.jnt_limited.any() or m.dof_frictionloss.any()) or m.neq
            if constrained and not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_WARMSTART:
                return "a constraint with warm start (the step depends on the previous step)"
        return None

    def advance(self, runs, inputs) -> dict[int, SimulationDiverged]:
        S, C = self.S, self.C
        for i, u in zip(runs, inputs):
            p = self.plants[i]
            p._ctrl[p._ctrl_sel] = u
            mujoco.mj_getState(p.model, p.data, S[i], _STATE)
            mujoco.mj_getState(p.model, p.data, C[i], _CONTROL)
        bad = self.bad
        bad[:] = False
        if self.kernel is None:
            self.controls[:] = C[:, None, :]
            self._step(self.substeps)
        else:
            args = (self.qpos, self.qvel, self.act, self.ctrl, self.qfrc, self.xfrc, self.userdata,
                    self.P, self.index)
            for _ in range(self.substeps):
                self.kernel(*args)
                self.controls[:, 0, :] = C
                self._step(1)
        failed = {}
        for i, u in zip(runs, inputs):
            p = self.plants[i]
            if bad[i]:
                # its mjData still holds the state before the period: the single run's own
                # stepping finds the exact time and channel (and raises)
                try:
                    p.advance(u, self.substeps)
                except SimulationDiverged as exc:
                    failed[i] = exc
                continue
            mujoco.mj_setState(p.model, p.data, S[i], _STATE)
            mujoco.mj_setState(p.model, p.data, C[i], _CONTROL)
            p._sensors_stale = True
        return failed

    def _step(self, nstep: int) -> None:
        S, out = self.S, self.out
        before = S[:, self.vel]
        self.pool.rollout(self.models, self.datas, S, self.controls, control_spec=_CONTROL,
                          skip_checks=True, nstep=nstep, state=out, chunk_size=self.chunk)
        with np.errstate(invalid="ignore"):
            x = out[:, :, self.checked]
            self.bad |= ~(np.abs(x) <= DIVERGENCE_BOUND).all(axis=(1, 2))
            v = out[:, :, self.vel]
            dv = v - (before[:, None, :] if nstep == 1 else np.concatenate([before[:, None, :], v[:, :-1]], axis=1))
            self.bad |= ~(np.abs(dv) <= self.dv_flag).all(axis=(1, 2))
        S[:] = out[:, -1, :]


class BatchSession:
    """N runs in lock-step: one scenario with N seeds, or N (scenario, seed) cells that share
    the plant and the clock (``duration``, ``physics_dt``, ``control_dt``).

    >>> batch = BatchSession(load_scenario("car-4ws-faults-apart-dry"), "mujoco", seeds=range(64))
    >>> results = batch.run()   # SimResult per run, in order; a diverged run's has its status

    ``threads``: MuJoCo's rollout threads (default: the machine's cores). ``engine`` says how
    the plants are stepped (``"rollout"`` or ``"run by run: <why>"``).
    """

    def __init__(self, scenario: dict | None = None, plant_kind: str = "mujoco", seeds=None, *,
                 cells=None, threads: int | None = None):
        if (cells is None) == (scenario is None):
            raise ConfigError("BatchSession: give a scenario with seeds, or cells = [(scenario, seed), ...]")
        if cells is None:
            seeds = [scenario["seed"]] if seeds is None else list(seeds)
            cells = [(scenario, s) for s in seeds]
        cells = list(cells)
        if not 1 <= len(cells) <= MAX_BATCH:
            raise ConfigError(f"BatchSession: {len(cells)} runs; allowed: 1..{MAX_BATCH}")
        first = cells[0][0]
        for j, (sc, seed) in enumerate(cells):
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
                raise ConfigError(f"BatchSession: run {j}: seed = {seed!r}; allowed: an integer 0..2**63-1")
            for key in _STRUCTURE:
                if sc[key] != first[key]:
                    raise ConfigError(f"BatchSession: run {j}: key {key!r} = {sc[key]!r}, run 0 has "
                                      f"{first[key]!r}; allowed: the same for every run of a batch")
        if threads is None:
            threads = os.cpu_count() or 1
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ConfigError(f"BatchSession: threads = {threads!r}; allowed: an integer >= 1")
        self.plant_kind = plant_kind
        self.sessions = [Session(sc, plant_kind, seed=int(seed)) for sc, seed in cells]
        why = _Rollout.accepts(self.sessions)
        self.physics = _RunByRun(self.sessions) if why else _Rollout(self.sessions, threads)
        self.engine = f"run by run: {why}" if why else "rollout"
        self.threads = getattr(self.physics, "nthread", 1)

    def __len__(self) -> int:
        return len(self.sessions)

    def run(self, progress=None) -> list[SimResult]:
        """Reset every run and step them all to the end. One SimResult per run, in order; a run
        that diverged (or failed its finiteness checks) stops there with its partial result and
        its status, and the others go on. ``progress(k, n)`` as :meth:`Session.run`."""
        sessions = self.sessions
        for s in sessions:
            s.reset()
        n = sessions[0].n
        results: list[SimResult | None] = [None] * len(sessions)
        active = list(range(len(sessions)))
        every = max(1, n // 100)
        wall0 = _time.perf_counter()
        while active:
            runs, inputs = [], []
            for i in active:
                try:
                    u = sessions[i]._control()
                except SimulationDiverged as exc:
                    results[i] = exc.partial
                    continue
                if u is None:
                    results[i] = sessions[i].result()
                else:
                    runs.append(i)
                    inputs.append(u)
            failed = self.physics.advance(runs, inputs) if runs else {}
            for i in runs:
                if i in failed:
                    try:
                        sessions[i]._diverged(failed[i])
                    except SimulationDiverged as exc:
                        results[i] = exc.partial
                else:
                    sessions[i]._advanced()
            active = [i for i in runs if i not in failed]
            k = sessions[active[0]].k if active else n
            if progress is not None and (k % every == 0 or not active):
                progress(k, n)
        wall = (_time.perf_counter() - wall0) / len(sessions)
        for r in results:
            r.wall_time_s = wall  # the batch's wall time, shared out
        return results


def batch_speed(results: list[SimResult]) -> float:
    """Aggregate physics steps per second of a finished batch (its wall time is shared out)."""
    steps = sum(r.physics_steps for r in results)
    wall = sum(r.wall_time_s for r in results)
    return steps / wall if wall > 0 and math.isfinite(wall) else float("nan")
