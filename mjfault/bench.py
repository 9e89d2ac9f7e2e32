"""Speed benchmark of what the package owns, side by side in one process.

Three measurements of the same scenario, interleaved round by round (the
order rotates each round, so that a slow spell of a shared machine does not
always hit the same measurement), ``repeats`` rounds, median and best:

``bare_mj_step``
    ``for _ in range(N): mujoco.mj_step(m, d)`` with a constant ``ctrl``, N =
    the physics steps of the scenario: the ceiling of any Python loop around
    this model.
``pipeline_mujoco`` / ``pipeline_nominal``
    :func:`mjfault.pipeline.run_and_write` into a temporary folder: session
    build, faults, the observers (baselines off), the controller, metrics
    and the recording (rrd + npz + json). Timed end to end.

Rates: physics steps per wall second and real-time factor (simulated s per
wall s). ``ratios`` use medians. Comparisons with code the package does not
own (seed 004's loop hand-written with ``scipy.integrate.solve_ivp``) live in
the repository's ``benchmarks/`` folder, which builds on :func:`prepare_step_rate`,
:func:`interleave` and :func:`step_rate_measurements`; the installed package
never imports from it.
"""

from __future__ import annotations

import datetime as _dt
import gc
import json
import os
import platform
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjfault.errors import ConfigError

MEASUREMENTS = ("bare_mj_step", "pipeline_mujoco", "pipeline_nominal")
# Scenarios measured as physics step rate against the bare mj_step loop.
STEP_RATE_SCENARIOS = ("flexible-link-paper",)
# Scenarios measured against real time only (their issues' targets, simulated s per wall s).
# scenario -> real-time factor the full pipeline must reach on MuJoCo (issues 3 and 5)
REALTIME_TARGETS = {"hydraulic-slider-combined": 10.0, "uav-model-1": 20.0, "uav-model-2": 20.0,
                    "uav-healthy": 20.0, "car-lane-keeping-sensor-faults": 20.0, "car-healthy": 20.0,
                    "car-4ws-faults-apart-dry": 20.0, "car-4ws-faults-together-dry": 20.0,
                    "car-4ws-faults-together-wet": 20.0, "car-4ws-healthy": 20.0}
TARGETS = {"pipeline_over_bare_step_rate": 0.25}
# The bare loop's constant input (V): mid-range, inside the MJCF's +-30 V ctrlrange.
BARE_CTRL = 0.5
ORDER = "interleaved: one of each per round, order rotated each round"


def _bare_loop(model, data, qpos0, qvel0, steps: int) -> float:
    import mujoco

    mujoco.mj_resetData(model, data)
    data.qpos[:] = qpos0
    data.qvel[:] = qvel0
    data.ctrl[:] = BARE_CTRL
    mj_step = mujoco.mj_step
    t0 = time.perf_counter()
    for _ in range(steps):
        mj_step(model, data)
    return time.perf_counter() - t0


def _pipeline(scenario: dict, plant_kind: str):
    from mjfault.pipeline import run_and_write

    with tempfile.TemporaryDirectory(prefix="mjfault-bench-") as tmp:
        t0 = time.perf_counter()
        result, _doc, _paths, error = run_and_write(scenario, plant_kind, Path(tmp))
        wall = time.perf_counter() - t0
    if error is not None:
        raise error
    return wall, result


def timing_stats(times: list[float]) -> dict:
    """Wall times of one measurement as reported: each run, median and best."""
    return {"times_s": [round(v, 6) for v in times], "median_s": float(np.median(times)),
            "best_s": float(min(times))}


def per_second(amount: float, stats: dict) -> dict:
    """``amount`` (steps, simulated seconds, ...) per wall second, at the median and the best."""
    return {"median": amount / stats["median_s"], "best": amount / stats["best_s"]}


def write_json_atomically(doc: dict, path: Path) -> None:
    """Write ``doc`` so that ``path`` is either the old document or the whole new one:
    a benchmark killed while writing must not leave a truncated result behind."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=2, allow_nan=False)
            fh.write("\n")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def machine_info() -> dict:
    """The machine a result was measured on, since rates mean nothing across machines."""
    return {"platform": platform.platform(), "machine": platform.machine(),
            "processor": platform.processor() or None, "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "python_implementation": platform.python_implementation()}


def check_repeats(repeats) -> None:
    """``repeats`` must be an int >= 1 (a bool is refused: ``True`` rounds is a mistake)."""
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ConfigError(f"bench: repeats = {repeats!r}; allowed: int >= 1")


def interleave(timers: Mapping[str, Callable[[], float]], repeats: int) -> dict[str, list[float]]:
    """Call each timer once per round, ``repeats`` rounds, the order rotated by one each
    round, ``gc.collect()`` before each call: on a shared machine a slow spell then
    spreads over all measurements instead of always hitting the same one.
    Returns each timer's wall times in round order."""
    names = tuple(timers)
    times: dict[str, list[float]] = {name: [] for name in names}
    for rnd in range(repeats):
        k = rnd % len(names)
        for name in names[k:] + names[:k]:
            gc.collect()
            times[name].append(timers[name]())
    return times


@dataclass
class StepRateRun:
    """A scenario ready for the step-rate measurements, its warm-up already done."""

    name: str
    scenario: dict  # resolved, baselines off
    overrides: list[str]
    physics_dt: float
    control_dt: float
    physics_steps: int
    control_steps: int
    sim_time: float
    plant: object
    qpos0: np.ndarray
    qvel0: np.ndarray

    def bare(self) -> float:
        """Wall time of the bare ``mj_step`` loop over the scenario's physics steps."""
        return _bare_loop(self.plant.model, self.plant.data, self.qpos0, self.qvel0,
                          self.physics_steps)

    def pipeline(self, plant_kind: str) -> float:
        """Wall time of one full pipeline run on ``plant_kind``."""
        return _pipeline(self.scenario, plant_kind)[0]


def prepare_step_rate(name: str, duration: float | None = None) -> StepRateRun:
    """Load ``name`` with its baseline observers off and do the untimed work first: the
    LMI designs (cached per process), imports and rerun's first-call costs (one 4-ms
    pipeline run on each plant), and the bare loop's first calls."""
    from mjfault.config import load_scenario
    from mjfault.plants import make_plant

    raw = load_scenario(name, duration=duration)
    from mjfault.observers.registry import observer_kinds

    # baselines (registered as such) are left out of the timed pipeline, as issue 2 asks
    overrides = [f"observers.{i}.enabled=false" for i, spec in enumerate(raw["observers"])
                 if observer_kinds()[spec["kind"]].baseline]
    scenario = load_scenario(name, overrides, duration=duration)
    T, physics_dt, control_dt = scenario["duration"], scenario["physics_dt"], scenario["control_dt"]
    substeps = int(round(control_dt / physics_dt))
    n_control = int(round(T / control_dt)) + 1
    physics_steps = (n_control - 1) * substeps  # the loader checked: duration fits the grid
    warm = load_scenario(name, overrides, duration=4 * control_dt)
    for kind in ("mujoco", "nominal"):
        _pipeline(warm, kind)
    plant = make_plant(scenario["plant"], "mujoco", physics_dt)
    plant.reset(np.array(scenario["initial_state"]))
    qpos0, qvel0 = plant.data.qpos.copy(), plant.data.qvel.copy()
    _bare_loop(plant.model, plant.data, qpos0, qvel0, min(physics_steps, 1000))
    return StepRateRun(name=name, scenario=scenario, overrides=overrides, physics_dt=physics_dt,
                       control_dt=control_dt, physics_steps=physics_steps, control_steps=n_control,
                       sim_time=(n_control - 1) * control_dt, plant=plant, qpos0=qpos0, qvel0=qvel0)


def step_rate_measurements(run: StepRateRun, times: Mapping[str, list[float]]) -> dict:
    """The ``measurements`` entries of the bare loop and the two pipelines, from their times."""
    stats = {m: timing_stats(times[m]) for m in MEASUREMENTS}
    meas = {
        "bare_mj_step": {
            "what": f"for _ in range(N): mujoco.mj_step(m, d), ctrl = {BARE_CTRL} V",
            "physics_steps": run.physics_steps, **stats["bare_mj_step"],
            "steps_per_s": per_second(run.physics_steps, stats["bare_mj_step"]),
            "realtime_factor": per_second(run.sim_time, stats["bare_mj_step"]),
        },
    }
    for kind in ("mujoco", "nominal"):
        key = f"pipeline_{kind}"
        meas[key] = {
            "what": f"run_and_write(scenario, {kind!r}, tmpdir): faults, observers (baselines off), "
                    "controller, metrics, rrd + npz + json",
            "physics_steps": run.physics_steps, "control_steps": run.control_steps, **stats[key],
            "steps_per_s": per_second(run.physics_steps, stats[key]),
            "realtime_factor": per_second(run.sim_time, stats[key]),
        }
    return meas


def run_benchmark(name: str = "flexible-link-paper", out_dir: Path = Path("benchmarks/results"),
                  duration: float | None = None, repeats: int = 3) -> tuple[dict, Path]:
    """Measure the three side by side, write ``out_dir/<name>.json``, return (document, path)."""
    from mjfault.pipeline import versions

    check_repeats(repeats)
    if name in REALTIME_TARGETS:
        return run_realtime_benchmark(name, out_dir, duration, repeats)
    if name not in STEP_RATE_SCENARIOS:
        raise ConfigError(f"bench: no benchmark for scenario {name!r}; allowed: "
                          f"{', '.join(STEP_RATE_SCENARIOS + tuple(REALTIME_TARGETS))}")
    run = prepare_step_rate(name, duration)
    times = interleave({"bare_mj_step": run.bare,
                        "pipeline_mujoco": lambda: run.pipeline("mujoco"),
                        "pipeline_nominal": lambda: run.pipeline("nominal")}, repeats)
    meas = step_rate_measurements(run, times)
    ratios = {"pipeline_over_bare_step_rate": meas["pipeline_mujoco"]["steps_per_s"]["median"]
              / meas["bare_mj_step"]["steps_per_s"]["median"]}
    doc = {
        "scenario": name,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "duration": run.sim_time,
        "physics_dt": run.physics_dt,
        "control_dt": run.control_dt,
        "repeats": repeats,
        "order": ORDER,
        "overrides": run.overrides,
        "machine": machine_info(),
        "versions": versions(),
        "measurements": meas,
        "ratios": ratios,
        "targets": dict(TARGETS),
        "pass": {key: bool(ratios[key] >= target) for key, target in TARGETS.items()},
    }
    path = Path(out_dir) / f"{name}.json"
    write_json_atomically(doc, path)
    return doc, path


def _bare_plant_loop(plant, u: np.ndarray, steps: int) -> float:
    """The plant alone, one physics step per Python call (custom physics included)."""
    plant.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        plant.advance(u, 1)
    return time.perf_counter() - t0


def run_realtime_benchmark(name: str, out_dir: Path, duration: float | None = None,
                           repeats: int = 3) -> tuple[dict, Path]:
    """Real-time factor of the full pipeline (faults, observers, controller,
    recording) on both plants, beside the bare plant's step rate, interleaved.

    The Table-2 reruns of other FTC modes (``[metrics] tracking``) are extra
    simulations, not part of one run, and are switched off here.
    """
    from mjfault.config import load_scenario
    from mjfault.pipeline import versions
    from mjfault.plants import make_plant

    scenario = load_scenario(name, duration=duration)
    scenario["metrics"].pop("tracking", None)
    T, physics_dt, control_dt = scenario["duration"], scenario["physics_dt"], scenario["control_dt"]
    physics_steps = int(round(T / physics_dt))
    from mjfault.config import plant_options_for

    plant = make_plant(scenario["plant"], "mujoco", physics_dt, **plant_options_for(scenario, "mujoco"))
    u = plant.u_operating_point  # the keyframe's inputs: a UAV with no thrust would not fly
    _bare_plant_loop(plant, u, min(physics_steps, 1000))  # warm-up
    _pipeline(load_scenario(name, duration=4 * control_dt), "mujoco")
    measurements = ("bare_plant_step", "pipeline_mujoco", "pipeline_nominal")
    times = interleave({"bare_plant_step": lambda: _bare_plant_loop(plant, u, physics_steps),
                        "pipeline_mujoco": lambda: _pipeline(scenario, "mujoco")[0],
                        "pipeline_nominal": lambda: _pipeline(scenario, "nominal")[0]}, repeats)
    meas = {m: {**timing_stats(times[m]), "realtime_factor": per_second(T, timing_stats(times[m]))}
            for m in measurements}
    meas["bare_plant_step"]["what"] = "plant.advance(u, 1) in a Python loop (custom physics included)"
    meas["bare_plant_step"]["steps_per_s"] = per_second(physics_steps, timing_stats(times["bare_plant_step"]))
    for kind in ("mujoco", "nominal"):
        meas[f"pipeline_{kind}"]["what"] = (f"run_and_write(scenario, {kind!r}, tmpdir): faults, observers, "
                                             "controller, metrics, rrd + npz + json")
    target = REALTIME_TARGETS[name]
    ratios = {f"pipeline_{k}_realtime": meas[f"pipeline_{k}"]["realtime_factor"]["median"]
              for k in ("mujoco", "nominal")}
    doc = {
        "scenario": name,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "duration": T, "physics_dt": physics_dt, "control_dt": control_dt, "repeats": repeats,
        "order": ORDER,
        "machine": machine_info(), "versions": versions(), "measurements": meas, "ratios": ratios,
        "targets": {"pipeline_mujoco_realtime": target},
        "pass": {"pipeline_mujoco_realtime": bool(ratios["pipeline_mujoco_realtime"] >= target)},
    }
    path = Path(out_dir) / f"{name}.json"
    write_json_atomically(doc, path)
    return doc, path
