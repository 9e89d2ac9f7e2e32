"""The gymnasium environments against the session they wrap, side by side (issue 14).

Run from the repository root (the package installed, e.g. ``make install``)::

    .venv/bin/python benchmarks/env_speed.py [--repeats 5] [--sizes 16 64] [--out benchmarks/results]

Per environment (its scenario's own faults, on MuJoCo), interleaved round by round
(``mjfault.bench.interleave``: order rotated, gc before each call), medians of ``repeats``
rounds, wall time per control step over one whole episode:

``session``    ``Session.step()`` to the end: the scenario's own controller inside (the pipeline);
``env``        ``gym.make(id, faults="scenario")`` stepped to the end by the scenario's own
               controller from outside (:class:`mjfault.envs.ScenarioController`): everything a
               user's policy loop pays for but the policy, the gymnasium wrappers included.

Overhead = env / session - 1 (issue 14: <= 20 %). Also, at N = ``sizes``, the native vector
env (:class:`mjfault.envs.FaultVectorEnv`, the batched engine) against gymnasium's
``SyncVectorEnv`` of N envs, both driven by the same fixed actions: control steps per second
over all sub-envs, and their ratio. Writes ``<out>/env_speed.json``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import mjfault.envs
from mjfault import bench
from mjfault.envs import ENVS, ScenarioController
from mjfault.pipeline import versions
from mjfault.sim.runner import Session

TARGET_OVERHEAD = 0.20


def _session_timer(scenario: dict):
    def run() -> float:
        s = Session(scenario, "mujoco")
        s.reset()
        t0 = time.perf_counter()
        while s.step():
            pass
        return (time.perf_counter() - t0) / s.n
    return run


def _env_timer(env_id: str):
    env = gym.make(env_id, faults="scenario")
    policy = ScenarioController(env)

    def run() -> float:
        obs, info = env.reset(seed=0)
        policy.reset()
        steps = 0
        t0 = time.perf_counter()
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs, info))
            steps += 1
            if terminated or truncated:
                break
        return (time.perf_counter() - t0) / (steps + 1)
    return run


def _vector_timers(env_id: str, n: int, steps: int):
    native = gym.make_vec(env_id, n, vectorization_mode="vector_entry_point")
    sync = gym.make_vec(env_id, n, vectorization_mode="sync")
    space = native.single_action_space
    mid = (space.low + space.high) / 2
    actions = np.tile(mid, (n, 1))  # the operating point's midrange: same for both

    def timer(venv):
        def run() -> float:
            venv.reset(seed=0)
            t0 = time.perf_counter()
            for _ in range(steps):
                _, _, terminated, truncated, _ = venv.step(actions)
                if np.any(terminated | truncated):  # a sub-env ended: the rest is not lock-step
                    break
            return n * steps / (time.perf_counter() - t0)
        return run

    return {"native": timer(native), "sync": timer(sync)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="*", default=[16, 64])
    parser.add_argument("--vector-steps", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = parser.parse_args(argv)
    out = {"date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
           "versions": versions(), "repeats": args.repeats, "target_overhead": TARGET_OVERHEAD,
           "envs": {}}
    for name, spec in ENVS.items():
        env_id = f"mjfault/{name}"
        scenario = mjfault.load(spec.scenario).resolved()
        timers = {"session": _session_timer(scenario), "env": _env_timer(env_id)}
        for t in timers.values():  # designs, kernels and caches warm before the first round
            t()
        times = bench.interleave(timers, args.repeats)
        med = {k: float(np.median(v)) for k, v in times.items()}
        row = {"scenario": spec.scenario, "session_us_per_step": 1e6 * med["session"],
               "env_us_per_step": 1e6 * med["env"], "overhead": med["env"] / med["session"] - 1.0,
               "rounds": {k: [1e6 * x for x in v] for k, v in times.items()}}
        for n in args.sizes:
            vt = _vector_timers(env_id, n, args.vector_steps)
            for t in vt.values():
                t()
            rates = bench.interleave(vt, max(3, args.repeats // 2))
            rm = {k: float(np.median(v)) for k, v in rates.items()}
            row[f"vector_{n}"] = {"native_steps_per_s": rm["native"], "sync_steps_per_s": rm["sync"],
                                  "native_over_sync": rm["native"] / rm["sync"]}
        out["envs"][name] = row
        vec = ", ".join(f"N={n} native/sync {row[f'vector_{n}']['native_over_sync']:.2f}" for n in args.sizes)
        print(f"{name:20s} session {row['session_us_per_step']:7.1f} us  env {row['env_us_per_step']:7.1f} us  "
              f"overhead {100 * row['overhead']:+5.1f} %  {vec}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "env_speed.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
