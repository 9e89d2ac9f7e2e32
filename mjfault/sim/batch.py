"""N runs of one scenario structure in lock-step: the batched engine.

Each run keeps its own :class:`~mjfault.sim.runner.Session` (its faults, observers,
controller, seed, mismatch and result arrays, built and validated exactly as a single
run's), and the batch advances them together, one control instant at a time:

1. the control instant of every run (sensors, faults, observers, controller), either
   **vectorised** -- all runs at once over (N, .) arrays, each component in its batched
   form (:mod:`mjfault.sim.vector`) -- or **run by run** (``Session._control``) when some
   component has no batched form or the runs differ in structure (``control`` says which and
   why);
2. the plants of all runs stepped at once (below);
3. every run's bookkeeping.

**Plants.** MuJoCo plants whose per-step physics is a compiled kernel
(:mod:`mjfault.plants.kernels`), or that have none, are stepped together by
``mujoco.batch.Batch``: each run's whole integration state (``mjSTATE_INTEGRATION``: state,
warm start, controls, applied forces, user data) is a row of the batch, and each physics
step is the kernel over all N rows followed by one ``Batch.step`` over the N runs, each on
its own model, on MuJoCo's threads (``threads``). ``Batch.step`` is ``mj_step`` on that row
(bit-identical to a loop over one ``mjData`` per run, MuJoCo's documentation), and the kernel
is the same compiled code the single run calls, elementwise over runs, so run i of a batch
equals the single run with the same seed and overrides bit for bit (``tests/test_batch.py``,
every shipped scenario, both control paths). Vectorised control reads and writes the rows
directly (the forward dynamics for the outputs is ``Batch.forward`` of all runs); run-by-run
control goes through each run's ``mjData`` once per control period.

Stepped **run by run** (correct, not faster): the nominal ODE plants, and MuJoCo plants with
a Python ``custom_physics`` and no kernel (``engine`` says which and why).

**Divergence.** After each period a run is flagged if MuJoCo raised a warning for it (its
own counters in the batch; auto-reset is switched off in the batch's models so that a bad
step is not silently replaced by the reset state), raised an error, or ended the period
past MuJoCo's bound (NaN, Inf, |x| > 1e10 in qpos, qvel, act). A flagged run is re-stepped
over the period on its own plant from the period's start: that is the single run's own
stepping, which raises the single run's :class:`~mjfault.errors.SimulationDiverged` with the
exact time and channel (the run stops with its partial result and status; the others go
on), or, for a run flagged but healthy, gives the state the batch computed.
"""

from __future__ import annotations

import math
import os
import time as _time

import mujoco
import numpy as np
from mujoco import batch as _mjbatch

from mjfault.errors import ConfigError, SimulationDiverged
from mjfault.limits import MAX_SEED
from mjfault.plants.base import MujocoPlant
from mjfault.sim.result import SimResult
from mjfault.sim.runner import DIVERGENCE_BOUND, Session
from mjfault.sim.vector import vector_control

__all__ = ["BatchSession", "MAX_BATCH"]

MAX_BATCH = 4096  # runs per batch: a bound on memory, far above where batching stops paying

# a run's whole state for a step: MuJoCo's state, warm start, controls and user inputs
_STATE = int(mujoco.mjtState.mjSTATE_INTEGRATION)
_SIZES = ("nq", "nv", "na", "nu", "nbody", "nuserdata", "nsensordata", "nmocap", "neq")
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


class _Stepped:
    """MuJoCo plants stepped together: the physics kernel over all rows, then one
    ``mujoco.batch.Batch`` step of every run (MuJoCo's thread pool, each run on its own model)."""

    def __init__(self, sessions, threads: int):
        plants = [s.plant for s in sessions]
        first = plants[0]
        self.plants = plants
        self.models = [p.model for p in plants]
        self.n = n = len(plants)
        self.substeps = sessions[0].substeps
        m = first.model
        self.kernel = first.physics_kernel
        self.index = first.kernel_index()
        self.P = np.zeros((n, first.kernel_param_count))
        for i, plant in enumerate(plants):
            plant.bind_params(self.P[i:i + 1])  # the plant's parameters live in the batch's row
            # a bad step must leave its NaN/huge values for the checks, not MuJoCo's reset state
            plant.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        self.nthread = max(1, min(threads, n))
        self.sim = _mjbatch.Batch(m, n, nthread=self.nthread)
        self.sim.set_models(self._shared_models(sessions))
        self.S = self.sim.state  # (N, mjSTATE_INTEGRATION): each run's state and user inputs
        self.state_spec = self.control_spec = _STATE
        lay, f = _layout(m, _STATE), mujoco.mjtState
        self.qpos_start = lay[f.mjSTATE_QPOS].start
        self.ctrl_sel = first._ctrl_sel  # where a plant's inputs sit in ctrl (the same layout for all runs)
        # the kernel's fields: views of the state rows (a write is the run's state at the next step)
        self.qpos, self.qvel, self.act, self.ctrl, self.qfrc, self.xfrc, self.userdata = (
            self.S[:, lay[flag]] for flag in (f.mjSTATE_QPOS, f.mjSTATE_QVEL, f.mjSTATE_ACT, f.mjSTATE_CTRL,
                                              f.mjSTATE_QFRC_APPLIED, f.mjSTATE_XFRC_APPLIED, f.mjSTATE_USERDATA))
        self.qacc = self.sim.bind("qacc")  # after forward(): the current state's
        self.sensordata = self.sim.bind("sensordata")
        # what the divergence checks read: qpos, qvel, act (bound)
        self.checked = slice(lay[f.mjSTATE_QPOS].start, lay[f.mjSTATE_ACT].stop)
        self.bad = np.zeros(n, dtype=bool)

    def _shared_models(self, sessions) -> list:
        """The model each run is stepped on: runs whose models are identical (MuJoCo's binary
        model file, byte for byte) share one, which keeps it in the cache when the batch goes
        round all runs once per physics step (measured: 5.1 -> 3.0 us per run-step at N = 256);
        not when a parameter fault is to change some run's own model during the run."""
        if any(s.injector._parameter for s in sessions):
            return self.models
        shared, out = {}, []
        for m in self.models:
            buf = np.zeros(mujoco.mj_sizeModel(m), np.uint8)
            mujoco.mj_saveModel(m, None, buf)
            out.append(shared.setdefault(buf.tobytes(), m))
        return out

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
        for p in plants:
            m = p.model
            if type(p) is not type(first) or mujoco.mj_stateSize(m, _STATE) != mujoco.mj_stateSize(m0, _STATE) \
                    or any(getattr(m, k) != getattr(m0, k) for k in _SIZES):
                return "the runs' models differ in size"
            if not np.array_equal(p.kernel_index(), first.kernel_index()):
                return "the runs' models differ in layout"
        return None

    def forward(self, runs) -> None:
        """``mj_forward`` of the given runs at their current state (``qacc`` then holds theirs)."""
        self.sim.forward(runs)

    def advance(self, runs, inputs) -> dict[int, SimulationDiverged]:
        """Run-by-run control: each listed run's input and user fields from its own ``mjData``
        into the batch, the period for all, the states back."""
        S = self.S
        for i, u in zip(runs, inputs):
            p = self.plants[i]
            p._ctrl[p._ctrl_sel] = u
            mujoco.mj_getState(p.model, p.data, S[i], _STATE)
        alive = np.zeros(self.n, dtype=bool)
        alive[list(runs)] = True
        failed = self._period(alive, lambda i: inputs[list(runs).index(i)])
        for i in runs:
            if i not in failed:
                p = self.plants[i]
                mujoco.mj_setState(p.model, p.data, S[i], _STATE)
                p._sensors_stale = True
        return failed

    def advance_rows(self, U: np.ndarray, alive: np.ndarray) -> dict[int, SimulationDiverged]:
        """Every run holds its row of U over the period, from the batch's own arrays (the
        vectorised control's path: nothing per run unless a run is flagged)."""
        self.ctrl[:, self.ctrl_sel] = U
        return self._period(alive, lambda i: U[i])

    def _period(self, alive, input_of) -> dict[int, SimulationDiverged]:
        """The period for every run; a flagged live run (a new MuJoCo warning, a state past
        MuJoCo's bound, an error) is re-stepped on its own plant from the period's start, the
        single run's stepping and error; a run out of the batch keeps its last state."""
        S, sim = self.S, self.sim
        S0 = S.copy()
        warnings0 = sim.warning[:, :, 1].sum(axis=1)  # MuJoCo's counts only grow
        bad = self.bad
        bad[:] = False
        try:
            if self.kernel is None:
                sim.step(nstep=self.substeps)
            else:
                args = (self.qpos, self.qvel, self.act, self.ctrl, self.qfrc, self.xfrc, self.userdata,
                        self.P, self.index)
                for _ in range(self.substeps):
                    self.kernel(*args)
                    sim.step()
        except _mjbatch.SimulationError as exc:  # those runs kept their state: re-stepped below
            bad[exc.ids] = True
        bad |= sim.warning[:, :, 1].sum(axis=1) != warnings0
        with np.errstate(invalid="ignore"):
            bad |= ~(np.abs(S[:, self.checked]).max(axis=1) <= DIVERGENCE_BOUND)  # NaN: flagged too
        failed = {}
        for i in np.flatnonzero(bad & alive):
            p = self.plants[i]
            mujoco.mj_setState(p.model, p.data, S0[i], _STATE)
            try:
                p.advance(input_of(i), self.substeps)
            except SimulationDiverged as exc:
                failed[i] = exc
                continue
            mujoco.mj_getState(p.model, p.data, S[i], _STATE)
        out = ~alive
        for i in failed:
            out[i] = True
        S[out] = S0[out]
        return failed


class BatchSession:
    """N runs in lock-step: one scenario with N seeds, or N (scenario, seed) cells that share
    the plant and the clock (``duration``, ``physics_dt``, ``control_dt``).

    >>> batch = BatchSession(load_scenario("car-4ws-faults-apart-dry"), "mujoco", seeds=range(64))
    >>> results = batch.run()   # SimResult per run, in order; a diverged run's has its status

    ``threads``: MuJoCo's batch threads (default: the machine's cores). ``engine`` says how
    the plants are stepped (``"mujoco.batch"`` or ``"run by run: <why>"``), ``control`` how
    the control instants run (``"vectorised"`` or ``"run by run: <why>"``).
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
        why = _Stepped.accepts(self.sessions)
        self.physics = _RunByRun(self.sessions) if why else _Stepped(self.sessions, threads)
        self.engine = f"run by run: {why}" if why else "mujoco.batch"
        self.threads = getattr(self.physics, "nthread", 1)
        if why:
            self.control = "run by run: the plants are stepped run by run"
        else:
            for sess in self.sessions:
                sess.reset()
            vc = vector_control(self.sessions, self.physics)
            self.control = f"run by run: {vc}" if isinstance(vc, str) else "vectorised"

    def __len__(self) -> int:
        return len(self.sessions)

    def run(self, progress=None) -> list[SimResult]:
        """Reset every run and step them all to the end. One SimResult per run, in order; a run
        that diverged (or failed its finiteness checks) stops there with its partial result and
        its status, and the others go on. ``progress(k, n)`` as :meth:`Session.run`."""
        sessions = self.sessions
        wall0 = _time.perf_counter()
        for s in sessions:
            s.reset()
        if self.control == "vectorised":
            results = self._run_vectorised(progress)
        else:
            results = self._run_by_run(progress)
        wall = (_time.perf_counter() - wall0) / len(sessions)
        for r in results:
            r.wall_time_s = wall  # the batch's wall time, shared out
        return results

    def _run_vectorised(self, progress) -> list[SimResult]:
        sessions, physics = self.sessions, self.physics
        vc = vector_control(sessions, physics)
        for i, s in enumerate(sessions):  # the batch's arrays hold the reset states from here on
            mujoco.mj_getState(s.plant.model, s.plant.data, physics.S[i], _STATE)
        vc.plant_rows.reset()
        n = vc.n
        results: list[SimResult | None] = [None] * len(sessions)
        every = max(1, n // 100)
        while True:
            with np.errstate(all="ignore"):  # rows of runs already out of the batch may overflow
                failed, U = vc.control()
            for i, exc in failed.items():
                results[i] = exc.partial
            if U is None:
                for i in np.flatnonzero(vc.alive):
                    results[i] = vc.finish(i)
                break
            if not vc.alive.any():
                break
            for i, exc in physics.advance_rows(U, vc.alive).items():
                results[i] = vc.fail(i, lambda s, e=exc: s._diverged(e), upto=vc.k).partial
            if progress is not None and (vc.k % every == 0 or not vc.alive.any()):
                progress(vc.k, n)
        if progress is not None:
            progress(n, n)
        return results

    def _run_by_run(self, progress) -> list[SimResult]:
        sessions = self.sessions
        n = sessions[0].n
        results: list[SimResult | None] = [None] * len(sessions)
        active = list(range(len(sessions)))
        every = max(1, n // 100)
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
        return results


def batch_speed(results: list[SimResult]) -> float:
    """Aggregate physics steps per second of a finished batch (its wall time is shared out)."""
    steps = sum(r.physics_steps for r in results)
    wall = sum(r.wall_time_s for r in results)
    return steps / wall if wall > 0 and math.isfinite(wall) else float("nan")
