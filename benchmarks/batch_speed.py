"""The batched engine against MuJoCo's own rates, side by side (issue 13).

Run from the repository root (the package installed, e.g. ``make install``)::

    .venv/bin/python benchmarks/batch_speed.py [--sizes 1 16 64 256] [--repeats 3] [--out benchmarks/results]

Per plant (its scenario below, on MuJoCo), interleaved round by round (``mjfault.bench``'s
``interleave``: order rotated, gc before each call), ``repeats`` rounds, medians:

``bare``            a Python loop of ``mj_step`` on the plant's model, no custom physics;
``pipeline``        one ``Session.run()`` (the single-run pipeline, no recording);
``rollout N``       ``mujoco.rollout`` open loop over N copies of the model, MuJoCo's thread pool;
``batch N``         ``BatchSession.run()`` of N seeds of the scenario, the same threads (its
                    ``control``, vectorised or run by run, is recorded).

Rates are physics steps per wall second, aggregated over runs; each measurement's duration is
chosen so a round holds about the same number of steps, and the batches at least
``MIN_BATCH_DURATION`` of simulated time (a batch's ``run()`` includes resetting its runs, ~1 ms
each, which a sweep's 10 s runs amortise). The sessions are built, designs and kernels
compiled, before the first round. Ratios: ``pipeline / bare`` (issue 13: >= 0.25) and
``batch N / rollout N`` (>= 0.5 for N >= 64). Also a batch whose control runs run by run (the
4WS reallocation's QP) against its single pipeline, and the peak memory of a batch of 256 car runs of
30 s, run to the end in a process of its own. Writes ``<out>/batch_speed.json``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout

from mjfault import bench
from mjfault.config import load_scenario
from mjfault.pipeline import versions
from mjfault.sim.batch import BatchSession
from mjfault.sim.runner import Session

SCENARIOS = {"bicycle_car": "car-4ws-faults-apart-dry", "hydraulic_slider": "hydraulic-slider-combined",
             "uav_longitudinal": "uav-model-1", "flexible_link": "flexible-link-paper"}
STEPS_PER_ROUND = 120_000  # physics steps each measurement takes (per round), all runs together
MIN_BATCH_DURATION = 2.0  # s of simulated time per run of a batch measurement
TARGETS = {"pipeline_over_bare": 0.25, "batch_over_rollout_n64_plus": 0.5}


def _duration(scenario: dict, runs: int, least: float = 0.0) -> float:
    """A whole number of control periods, about STEPS_PER_ROUND physics steps over all runs
    and at least ``least`` seconds."""
    per_control = round(scenario["control_dt"] / scenario["physics_dt"])
    controls = max(5, round(STEPS_PER_ROUND / runs / per_control), math.ceil(least / scenario["control_dt"]))
    return controls * scenario["control_dt"]


def measure(plant_name: str, sizes, repeats: int, threads: int) -> dict:
    name = SCENARIOS[plant_name]
    base = load_scenario(name)
    timers, steps = {}, {}

    single = Session(load_scenario(name, duration=_duration(base, 1)), "mujoco")
    single.run()  # kernels compiled, designs cached

    def pipeline() -> float:
        t0 = time.perf_counter()
        single.run()
        return time.perf_counter() - t0

    timers["pipeline"], steps["pipeline"] = pipeline, single.physics_steps

    model = single.plant.model
    data = mujoco.MjData(model)
    bare_steps = STEPS_PER_ROUND // 4

    def bare() -> float:
        mujoco.mj_resetDataKeyframe(model, data, 0)
        t0 = time.perf_counter()
        for _ in range(bare_steps):
            mujoco.mj_step(model, data)
        return time.perf_counter() - t0

    timers["bare"], steps["bare"] = bare, bare_steps

    for n in sizes:
        scenario = load_scenario(name, duration=_duration(base, n, MIN_BATCH_DURATION))
        batch = BatchSession(scenario, "mujoco", seeds=range(n), threads=threads)
        batch.run()
        nstep = batch.sessions[0].physics_steps
        models = [s.plant.model for s in batch.sessions]
        datas = [mujoco.MjData(model) for _ in range(batch.threads)]
        state0 = np.zeros((n, mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
        ref = mujoco.MjData(model)
        mujoco.mj_resetDataKeyframe(model, ref, 0)
        mujoco.mj_getState(model, ref, state0[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        state0[:] = state0[0]
        control = np.tile(ref.ctrl, (n, nstep, 1))
        out = np.zeros((n, nstep, state0.shape[1]))
        pool = rollout.Rollout(nthread=batch.threads if batch.threads > 1 else 0)

        def open_loop(pool=pool, models=models, datas=datas, state0=state0, control=control, out=out,
                      nstep=nstep) -> float:
            t0 = time.perf_counter()
            pool.rollout(models, datas, state0, control, nstep=nstep, state=out)
            return time.perf_counter() - t0

        def batched(batch=batch) -> float:
            t0 = time.perf_counter()
            batch.run()
            return time.perf_counter() - t0

        timers[f"rollout {n}"], steps[f"rollout {n}"] = open_loop, n * nstep
        timers[f"batch {n}"], steps[f"batch {n}"] = batched, n * nstep
        engine, control = batch.engine, batch.control

    times = bench.interleave(timers, repeats)
    rates = {k: steps[k] / float(np.median(v)) for k, v in times.items()}
    ratios = {"pipeline_over_bare": rates["pipeline"] / rates["bare"]}
    for n in sizes:
        ratios[f"batch_over_rollout_n{n}"] = rates[f"batch {n}"] / rates[f"rollout {n}"]
    return {"scenario": name, "engine": engine, "control": control, "threads": batch.threads,
            "measurements": {k: {**bench.timing_stats(v), "physics_steps": steps[k],
                                 "steps_per_s_median": rates[k]} for k, v in times.items()},
            "ratios": ratios}


# a batch whose control has no batched form (ftc = "reallocation" solves a QP per run and instant)
FALLBACK = ("car-4ws-faults-apart-dry", ["ftc=reallocation"], 16)


def measure_fallback(repeats: int, threads: int) -> dict:
    """A batch that runs its control run by run (the plants still stepped together) against the
    single pipeline of the same scenario: what the fallback costs or gains."""
    name, overrides, n = FALLBACK
    base = load_scenario(name, overrides)
    single = Session(load_scenario(name, overrides, duration=_duration(base, 1)), "mujoco")
    single.run()
    batch = BatchSession(load_scenario(name, overrides, duration=_duration(base, n, MIN_BATCH_DURATION)),
                         "mujoco", seeds=range(n), threads=threads)
    batch.run()

    def pipeline() -> float:
        t0 = time.perf_counter()
        single.run()
        return time.perf_counter() - t0

    def batched() -> float:
        t0 = time.perf_counter()
        batch.run()
        return time.perf_counter() - t0

    steps = {"pipeline": single.physics_steps, f"batch {n}": n * batch.sessions[0].physics_steps}
    times = bench.interleave({"pipeline": pipeline, f"batch {n}": batched}, repeats)
    rates = {k: steps[k] / float(np.median(v)) for k, v in times.items()}
    return {"scenario": name, "overrides": overrides, "runs": n, "engine": batch.engine, "control": batch.control,
            "rates": rates, "batch_over_pipeline": rates[f"batch {n}"] / rates["pipeline"]}


# the peak resident set of this process since its exec (VmHWM; ru_maxrss would carry the
# parent's peak across the fork), in bytes
_MEMORY_PROBE = """
import sys, time

def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024

from mjfault.config import load_scenario
from mjfault.sim.batch import BatchSession
runs, duration = int(sys.argv[1]), float(sys.argv[2])
before = hwm()
batch = BatchSession(load_scenario(sys.argv[3], values={"duration": duration}), "mujoco", seeds=range(runs))
t0 = time.perf_counter()
results = batch.run()
wall = time.perf_counter() - t0
print(before, hwm(), sum(r.control_steps for r in results), wall, batch.control)
"""


def memory_of_a_batch(runs: int = 256, duration: float = 30.0) -> dict:
    """The peak resident memory of a batch of ``runs`` x ``duration`` s (car 4WS), run to the end
    with its results in a process of its own (Linux's VmHWM)."""
    import subprocess

    out = subprocess.run([sys.executable, "-c", _MEMORY_PROBE, str(runs), str(duration), SCENARIOS["bicycle_car"]],
                         check=True, capture_output=True, text=True).stdout.split()
    before, peak, steps, wall = int(out[0]), int(out[1]), int(out[2]), float(out[3])
    return {"runs": runs, "duration_s": duration, "control_steps": steps, "wall_s": wall,
            "control": " ".join(out[4:]), "rss_before_gib": before / 2**30, "peak_rss_gib": peak / 2**30}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64, 256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--plants", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS))
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = parser.parse_args(argv)
    bench.check_repeats(args.repeats)
    import os

    threads = args.threads or os.cpu_count() or 1
    doc = {"date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
           "machine": bench.machine_info(), "versions": versions(), "repeats": args.repeats,
           "order": bench.ORDER, "threads": threads, "targets": TARGETS, "plants": {}}
    for plant in args.plants:
        doc["plants"][plant] = result = measure(plant, args.sizes, args.repeats, threads)
        r = result["ratios"]
        print(f"{plant} ({result['scenario']}, {result['engine']}, control {result['control']}, "
              f"{result['threads']} threads): "
              f"pipeline/bare {r['pipeline_over_bare']:.3f}; batch/rollout "
              + ", ".join(f"N={n} {r[f'batch_over_rollout_n{n}']:.3f}" for n in args.sizes), flush=True)
        for k, m in result["measurements"].items():
            print(f"    {k:12s} {m['steps_per_s_median'] / 1e3:8.1f} k steps/s")
    doc["fallback"] = fb = measure_fallback(args.repeats, threads)
    print(f"fallback ({fb['scenario']} {' '.join(fb['overrides'])}, {fb['runs']} runs, control {fb['control']}): "
          f"batch / pipeline {fb['batch_over_pipeline']:.3f}", flush=True)
    doc["memory"] = memory_of_a_batch()
    mem = doc["memory"]
    print(f"memory: 256 x 30 s car 4WS runs, peak RSS {mem['peak_rss_gib']:.2f} GiB (process before the "
          f"batch {mem['rss_before_gib']:.2f} GiB), {mem['wall_s']:.0f} s, control {mem['control']}")
    path = args.out / "batch_speed.json"
    bench.write_json_atomically(doc, path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
