"""N runs of one scenario structure in lock-step: the batched engine.

Each run keeps its own :class:`~mjfault.sim.runner.Session` (its faults, observers,
controller, seed, mismatch and result arrays, built and validated exactly as a single
run's). When every component of the runs has a batched form and the runs share their
structure, the batch advances them together, one control instant at a time:

1. the control instant of every run (sensors, faults, observers, controller) **vectorised**:
   all runs at once over (N, .) arrays, each component in its batched form
   (:mod:`mjfault.sim.vector`);
2. the plants of all runs stepped at once (below);
3. every run's bookkeeping.

Otherwise (``control`` says which part has no batched form, or that the runs differ) the runs
run one after another, each its own Session: stepping their plants together while each run's
control ran in Python was slower than that (measured, :meth:`BatchSession._run_alone`).

**Plants.** MuJoCo plants whose per-step physics is a compiled kernel
(:mod:`mjfault.plants.kernels`) are stepped by the **compiled** engine: each run's whole
integration state (``mjSTATE_INTEGRATION``: state, warm start, controls, applied forces, user
data) is a row of the batch, and a period of one run is one compiled loop
(:mod:`mjfault.plants.mjc`) that loads the row into the run's own ``mjData``, runs the kernel
and ``mj_step`` once per physics step, and saves the state back (with the forward dynamics
the next instant's outputs need); the runs are split over ``threads`` threads. Plants
without per-step physics (the flexible link) are stepped by ``mujoco.batch.Batch`` on the
same rows, one ``Batch.step`` per period, on MuJoCo's threads. Both are ``mj_step`` on each
run's own state (``Batch.step`` is bit-identical to a loop over one ``mjData`` per run,
MuJoCo's documentation), and the kernel is the same compiled code the single run calls, so
run i of a batch equals the single run with the same seed and overrides bit for bit
(``tests/test_batch.py``, every shipped scenario, both control paths; ``tests/test_mjc.py``,
the two engines against each other). Where compiled code cannot reach MuJoCo's library
(``mjc.FUNCTIONS`` is None), the kernel plants are stepped by ``mujoco.batch`` too, the
kernel over all rows before each ``Batch.step``. The vectorised control reads and writes the
rows directly.

Run **run by run** (correct, not faster): the nominal ODE plants, and MuJoCo plants with a
Python ``custom_physics`` and no kernel (``engine`` says which and why).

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

from mjfault.errors import ConfigError, RunStopped, SimulationDiverged
from mjfault.limits import MAX_SEED
from mjfault.plants import mjc
from mjfault.plants.base import MujocoPlant
from mjfault.sim.result import SimResult
from mjfault.sim.runner import DIVERGENCE_BOUND, Session
from mjfault.sim.vector import vector_control, why_not_vectorised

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


class _Stepped:
    """MuJoCo plants stepped together: the physics kernel over all rows, then one
    ``mujoco.batch.Batch`` step of every run (MuJoCo's thread pool, each run on its own model)."""

    def __init__(self, sessions, threads: int):
        self._bind(sessions, threads)
        self.sim = _mjbatch.Batch(self.models[0], self.n, nthread=self.nthread)
        self.sim.set_models(self._shared_models(sessions))
        self._rows(self.sim.state)  # (N, mjSTATE_INTEGRATION): each run's state and user inputs
        self.qacc = self.sim.bind("qacc")  # after forward(): the current state's
        self.sensordata = self.sim.bind("sensordata")

    def _bind(self, sessions, threads: int) -> None:
        """The runs' plants, their kernel, and their parameters in the batch's rows."""
        plants = [s.plant for s in sessions]
        first = plants[0]
        self.plants = plants
        self.models = [p.model for p in plants]
        self.n = n = len(plants)
        self.substeps = sessions[0].substeps
        self.kernel = first.physics_kernel
        self.index = first.kernel_index()
        self.P = np.zeros((n, first.kernel_param_count))
        for i, plant in enumerate(plants):
            plant.bind_params(self.P[i:i + 1])  # the plant's parameters live in the batch's row
            # a bad step must leave its NaN/huge values for the checks, not MuJoCo's reset state
            plant.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        self.nthread = max(1, min(threads, n))
        self.ctrl_sel = first._ctrl_sel  # where a plant's inputs sit in ctrl (the same layout for all runs)
        self.bad = np.zeros(n, dtype=bool)

    def _rows(self, S: np.ndarray) -> None:
        """The state rows S and the views of them the kernel and the checks read."""
        self.S = S
        self.state_spec = self.control_spec = _STATE
        lay, f = _layout(self.models[0], _STATE), mujoco.mjtState
        self.qpos_start = lay[f.mjSTATE_QPOS].start
        # the kernel's fields: views of the state rows (a write is the run's state at the next step)
        self.qpos, self.qvel, self.act, self.ctrl, self.qfrc, self.xfrc, self.userdata = (
            S[:, lay[flag]] for flag in (f.mjSTATE_QPOS, f.mjSTATE_QVEL, f.mjSTATE_ACT, f.mjSTATE_CTRL,
                                         f.mjSTATE_QFRC_APPLIED, f.mjSTATE_XFRC_APPLIED, f.mjSTATE_USERDATA))
        # what the divergence checks read: qpos, qvel, act (bound)
        self.checked = slice(lay[f.mjSTATE_QPOS].start, lay[f.mjSTATE_ACT].stop)
        self._S0 = np.zeros_like(S)

    def _shared_models(self, sessions) -> list:
        """The model each run is stepped on: runs whose models are identical (MuJoCo's binary
        model file, byte for byte) share one, which keeps it in the cache when the batch goes
        round all runs once per physics step (``benchmarks/batch_speed.py`` measures the batch);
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

    def fuse_outputs(self, forward: int) -> None:
        """(:class:`_Compiled` ends its periods with the outputs' forward dynamics; not this engine.)"""

    def outputs_current(self) -> bool:
        return False

    def advance_rows(self, U: np.ndarray, alive: np.ndarray) -> dict[int, SimulationDiverged]:
        """Every run holds its row of U over the period, from the batch's own arrays (the
        vectorised control's path: nothing per run unless a run is flagged)."""
        self.ctrl[:, self.ctrl_sel] = U
        return self._period(alive, lambda i: U[i])

    def _step_all(self, alive, bad) -> None:
        """The period of every run on the batch's rows; ``bad`` flags those MuJoCo warned about."""
        sim = self.sim
        warnings0 = sim.warning[:, :, 1].sum(axis=1)  # MuJoCo's counts only grow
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
            bad |= ~(np.abs(self.S[:, self.checked]).max(axis=1) <= DIVERGENCE_BOUND)  # NaN: flagged too

    def _period(self, alive, input_of) -> dict[int, SimulationDiverged]:
        """The period for every run; a flagged live run (a new MuJoCo warning, a state past
        MuJoCo's bound, an error) is re-stepped on its own plant from the period's start, the
        single run's stepping and error; a run out of the batch keeps its last state."""
        S, S0, bad = self.S, self._S0, self.bad
        np.copyto(S0, S)  # the period's start: a re-stepped run's, and a finished run's state
        bad[:] = False
        self._step_all(alive, bad)
        failed = self._restep(np.flatnonzero(bad & alive), input_of)
        out = ~alive  # mujoco.batch steps every run: those out of the batch keep their state
        for i in failed:
            out[i] = True
        S[out] = S0[out]
        return failed

    def _restep(self, flagged, input_of) -> dict[int, SimulationDiverged]:
        """Each flagged run's period again on its own plant from its start: the single run's
        stepping, and its error."""
        S, S0, failed = self.S, self._S0, {}
        for i in flagged:
            p = self.plants[i]
            mujoco.mj_setState(p.model, p.data, S0[i], _STATE)
            try:
                p.advance(input_of(i), self.substeps)
            except SimulationDiverged as exc:
                failed[i] = exc
                continue
            mujoco.mj_getState(p.model, p.data, S[i], _STATE)
        return failed


class _Compiled(_Stepped):
    """MuJoCo plants with a compiled period (``physics_advance``, mjfault.plants.mjc): each run's
    period is its kernel and ``mj_step`` in one compiled loop on the run's own ``mjData`` (its
    plant's), the runs split over ``threads`` threads. The rows stay the runs' truth between
    periods, as in :class:`_Stepped`: each period starts from a run's row and leaves its state
    there, and ``forward`` computes from the rows. Against ``Batch.step`` once per physics step
    this saves a state copy in and out per run and physics step, and a round of the thread pool
    per physics step: the batch steps at about ``rollout``'s rate."""

    def __init__(self, sessions, threads: int):
        self._bind(sessions, threads)
        self.advance_fn = sessions[0].plant.physics_advance
        self.runs = mjc.Runs(self._shared_models(sessions), [p.data for p in self.plants])
        m = self.models[0]
        self._rows(np.zeros((self.n, mujoco.mj_stateSize(m, _STATE))))
        self.qacc = np.zeros((self.n, m.nv))
        self.sensordata = np.zeros((self.n, m.nsensordata))
        self.fuse, self.current = mjc.NO_FORWARD, False

    @staticmethod
    def accepts(sessions) -> str | None:
        first = sessions[0].plant
        if getattr(first, "physics_advance", None) is None or not first._kernel_only:
            return f"{type(first).__name__} has no compiled period"
        if mjc.FUNCTIONS is None:
            return "MuJoCo's library is not reachable from compiled code here"
        return _Stepped.accepts(sessions)

    def _on_threads(self, fn, runs: np.ndarray) -> None:
        """fn(chunk) for contiguous chunks of runs, one per thread, the first on this thread (each
        run's numbers do not depend on which thread or chunk computes them)."""
        size = -(-runs.size // self.nthread)
        if size == 0:
            return
        if size == runs.size:
            fn(runs)
            return
        pool = _pool()
        futures = [pool.submit(fn, runs[j:j + size]) for j in range(size, runs.size, size)]
        fn(runs[:size])
        for future in futures:
            future.result()

    def forward(self, runs) -> None:
        # the period's function with no step: each row loaded, its forward dynamics, the row saved
        r, fn, scratch = self.runs, self.advance_fn, np.zeros(self.n, dtype=bool)
        self._on_threads(lambda c: fn(mjc.FUNCTIONS, r.ms, r.ds, r.fields, r.sizes, r.warnings, self.P,
                                      self.index, self.S, _STATE, c, 0, True, scratch, mjc.FORWARD_ONLY,
                                      r.qacc, r.sensordata, self.qacc, self.sensordata),
                         np.asarray(runs, dtype=np.intp))

    def fuse_outputs(self, forward: int) -> None:
        """End every period with what the next instant's outputs need (``mjc.FORCES_FORWARD``: the
        plant's forces of the final state and the forward dynamics; ``FORWARD_ONLY``; ``NO_FORWARD``),
        on the threads that stepped the runs, instead of a round of its own."""
        self.fuse = forward

    def outputs_current(self) -> bool:
        """Whether qacc and sensordata (and the forces) already are those of every live run's
        current state: after a period that ended with them and re-stepped no run (once)."""
        current, self.current = self.current, False
        return current

    def _step_all(self, alive, bad) -> None:
        r, fn, fuse = self.runs, self.advance_fn, self.fuse
        self._on_threads(lambda c: fn(mjc.FUNCTIONS, r.ms, r.ds, r.fields, r.sizes, r.warnings, self.P,
                                      self.index, self.S, _STATE, c, self.substeps, True, bad, fuse,
                                      r.qacc, r.sensordata, self.qacc, self.sensordata),
                         np.flatnonzero(alive))

    def _period(self, alive, input_of) -> dict[int, SimulationDiverged]:
        failed = super()._period(alive, input_of)
        # a re-stepped run's rows came from its own plant, without the period's ending
        self.current = self.fuse != mjc.NO_FORWARD and not (self.bad & alive).any()
        return failed


_POOL = None


def _pool():
    """The threads of compiled batches (one pool for all of them, sized to the cores)."""
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 1), thread_name_prefix="mjfault-batch")
    return _POOL


class BatchSession:
    """N runs in lock-step: one scenario with N seeds, or N (scenario, seed) cells that share
    the plant and the clock (``duration``, ``physics_dt``, ``control_dt``).

    >>> batch = BatchSession(load_scenario("car-4ws-faults-apart-dry"), "mujoco", seeds=range(64))
    >>> results = batch.run()   # SimResult per run, in order; a diverged run's has its status

    ``threads``: the threads that step the plants (default: the machine's cores). ``engine``
    says how the plants are stepped (``"compiled"``, ``"mujoco.batch"`` or ``"run by run:
    <why>"``, module docstring), ``control`` how the control instants run (``"vectorised"``, or
    ``"run by run: <why>"``: then the runs run one after another).
    """

    def __init__(self, scenario: dict | None = None, plant_kind: str = "mujoco", seeds=None, *,
                 cells=None, threads: int | None = None, sessions=None):
        if sessions is not None:  # built elsewhere (the native vector env's episodes)
            if scenario is not None or cells is not None:
                raise ConfigError("BatchSession: give sessions, or a scenario with seeds, or cells, not several")
            sessions = list(sessions)
            cells = [(s.scenario, s.seed) for s in sessions]
            plant_kind = sessions[0].plant_kind if sessions else plant_kind
        if sessions is None and (cells is None) == (scenario is None):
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
        if sessions is not None and any(s.plant_kind != plant_kind for s in sessions):
            raise ConfigError("BatchSession: sessions of different plant kinds; allowed: one kind per batch")
        self.sessions = sessions or [Session(sc, plant_kind, seed=int(seed)) for sc, seed in cells]
        why = _Stepped.accepts(self.sessions)
        vc = None if why else why_not_vectorised(self.sessions)  # before an engine binds the plants
        self.physics = None
        if why:
            self.engine, self.control = f"run by run: {why}", "run by run: the plants are stepped run by run"
        elif vc is not None:
            self.engine, self.control = "run by run: its control runs run by run", f"run by run: {vc}"
        elif _Compiled.accepts(self.sessions) is None:
            self.physics, self.engine, self.control = _Compiled(self.sessions, threads), "compiled", "vectorised"
        else:
            self.physics, self.engine, self.control = _Stepped(self.sessions, threads), "mujoco.batch", "vectorised"
        self.threads = getattr(self.physics, "nthread", 1)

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
            results = self._run_alone(progress)
        wall = (_time.perf_counter() - wall0) / len(sessions)
        for r in results:
            r.wall_time_s = wall  # the batch's wall time, shared out
        return results

    def _run_vectorised(self, progress) -> list[SimResult]:
        self.start()
        n = self.n
        every = max(1, n // 100)
        while self.step():
            if progress is not None and (self._vc.k % every == 0 or not self._vc.alive.any()):
                progress(self._vc.k, n)
        if progress is not None:
            progress(n, n)
        return self.results

    # -- stepping (the native vector env): start(), observe(), step(U) ---------------------------
    @property
    def n(self) -> int:
        return self.sessions[0].n

    def start(self) -> None:
        """Begin the runs (sessions reset) for stepping them together. ``results[i]`` is run
        i's result once it ended (its partial result if it diverged), else None."""
        if self.control != "vectorised":
            raise ConfigError(f"BatchSession.start: the runs cannot be stepped together ({self.control}); "
                              "step their sessions one by one")
        sessions, physics = self.sessions, self.physics
        for s in sessions:
            s.reset()
        self._vc = vc = vector_control(sessions, physics)
        for i, s in enumerate(sessions):  # the batch's arrays hold the reset states from here on
            mujoco.mj_getState(s.plant.model, s.plant.data, physics.S[i], _STATE)
        vc.plant_rows.reset()
        physics.fuse_outputs(getattr(vc.plant_rows, "forward_after_period", mjc.NO_FORWARD))
        physics.outputs_current()  # none yet: the first instant computes its own
        self.results: list[SimResult | None] = [None] * len(sessions)

    @property
    def rows(self):
        """The runs' rows (:class:`~mjfault.sim.vector.VectorControl`: (n, N, .) arrays, ``k``,
        ``alive``) while stepping."""
        return self._vc

    def observe(self) -> None:
        """Steps 1-4 at the current instant for every live run (``Session.observe`` over rows):
        ``rows.held`` (N, ny) is what each controller sees, ``rows.estimates`` the observers'."""
        vc = self._vc
        if not vc._sensed:
            with np.errstate(all="ignore"):  # rows of runs already out of the batch may overflow
                vc.sense()
            for i, exc in vc.pending().items():  # left the envelope at this instant
                self.results[i] = exc.partial

    def step(self, U=None) -> bool:
        """One control instant of every live run (``U`` (N, nu): outside commands in place of the
        scenario controllers'); False once no run goes on. A run that diverges stops with its
        single run's report in ``results``; the others go on."""
        vc, physics, results = self._vc, self.physics, self.results
        if vc.k >= vc.n or not vc.alive.any():
            return False
        with np.errstate(all="ignore"):
            failed, U = vc.control(U)
        for i, exc in failed.items():
            results[i] = exc.partial
        if U is None:
            for i in np.flatnonzero(vc.alive):
                results[i] = vc.finish(i)
            vc.alive[:] = False
            return False
        if not vc.alive.any():
            return False
        for i, exc in physics.advance_rows(U, vc.alive).items():
            results[i] = vc.fail(i, lambda s, e=exc: s._diverged(e), upto=vc.k).partial
        return bool(vc.alive.any())

    def _run_alone(self, progress) -> list[SimResult]:
        """The runs one after another, each its own Session: a batch whose control runs run by run
        gains nothing from stepping its plants together (benchmarks/batch_speed.py: 16 runs of the
        4WS reallocation stepped together ran at 0.79 of the single pipeline's rate)."""
        results, n = [], self.sessions[0].n
        for j, s in enumerate(self.sessions):
            try:
                results.append(s.run())
            except RunStopped as exc:  # diverged or lost control: its partial result
                results.append(exc.partial)
            if progress is not None:
                progress(round(n * (j + 1) / len(self.sessions)), n)
        return results


def batch_speed(results: list[SimResult]) -> float:
    """Aggregate physics steps per second of a finished batch (its wall time is shared out)."""
    steps = sum(r.physics_steps for r in results)
    wall = sum(r.wall_time_s for r in results)
    return steps / wall if wall > 0 and math.isfinite(wall) else float("nan")
