"""Seed 004's closed loop: the package's pipeline beside a hand-written ``solve_ivp`` peer.

Run from the repository root (the package installed, e.g. ``make install``)::

    .venv/bin/python benchmarks/flexible_link_peer.py [--duration S] [--out benchmarks/results]

Four measurements of ``flexible-link-paper``, interleaved round by round with the
order rotated each round, ``repeats`` rounds, median and best: the three that
``mjfault bench`` makes (bare ``mj_step`` loop, pipeline on MuJoCo and on the
nominal plant, :mod:`mjfault.bench`) and

``peer_solve_ivp``
    the same closed loop as a paper author would write it in Python: one
    ``rhs(t, X)`` holding the nominal model (28) of seed 004 and the
    continuous-time observers (10)-(14), (21)-(23), integrated by
    ``scipy.integrate.solve_ivp(method="RK45", max_step=control_dt)``
    (:mod:`peers.flexible_link_solve_ivp`).

The peer has to be timed in the same process and rounds as the pipeline, or a
shared machine's load would decide the ratio; hence this script measures all
four rather than reading ``mjfault bench``'s result. It writes
``<out>/flexible-link-paper.solve_ivp.json``: the measurements, the ratios
against the peer and how closely the peer's estimates agree with the pipeline's.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mjfault import bench
from mjfault.errors import ConfigError, MjfaultError

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    # benchmarks/ is not installed, so peers/ beside this file is importable only by path
    # (run as a script its folder is on sys.path already; loaded from a file, maybe not).
    sys.path.insert(0, _HERE)

from peers.flexible_link_solve_ivp import (  # noqa: E402
    PeerResult,
    observer_constants,
    paper_fa,
    paper_design,
    paper_fs,
    peer_closed_loop,
    realised_noise,
)

MEASUREMENTS = bench.MEASUREMENTS + ("peer_solve_ivp",)
# The peer hard-codes its paper's faults, input and observers: it mirrors one scenario.
PEER_SCENARIOS = ("flexible-link-paper",)
TARGETS = {**bench.TARGETS, "pipeline_mujoco_over_peer_realtime": 1.0}
SUFFIX = ".solve_ivp.json"


def _nrmse(t, error, true, window) -> float | None:
    """rms(error) / (max - min of ``true``) over ``window`` (the metrics' NRMSE), or None."""
    sel = (t >= window[0]) & (t <= window[1])
    if not sel.any():
        return None
    span = float(true[sel].max() - true[sel].min())
    if span <= 0.0:
        return None
    return float(np.sqrt(np.mean(error[sel] ** 2)) / span)


def _agreement(reference, peer: PeerResult, window) -> dict:
    """NRMSE of each estimate, the pipeline's and the peer's, and of their difference, all
    on the same scale, so that "agrees" is read against how good the estimates are."""
    t = reference.t
    out = {"window_s": [float(window[0]), float(window[1])],
           "normalisation": "rmse / (max - min of the true fault over the window)"}
    for fault, peer_est in (("fa", peer.fa_hat), ("fs", peer.fs_hat)):
        true = reference.faults_true[fault]
        ours = reference.faults_est[f"smo/{fault}"]
        out[fault] = {
            "pipeline_nrmse": _nrmse(t, ours - true, true, window),
            "peer_nrmse": _nrmse(t, peer_est - true, true, window),
            # how far apart the two estimates are, on the same scale
            "peer_minus_pipeline_nrmse": _nrmse(t, peer_est - ours, true, window),
        }
    return out


def run_peer_benchmark(name: str = "flexible-link-paper", out_dir: Path = Path("benchmarks/results"),
                       duration: float | None = None, repeats: int = 3) -> tuple[dict, Path]:
    """Measure the four side by side, write ``out_dir/<name>.solve_ivp.json``, return
    (document, path)."""
    import scipy

    from mjfault.pipeline import run_and_write, versions

    bench.check_repeats(repeats)
    if name not in PEER_SCENARIOS:
        raise ConfigError(f"bench: no solve_ivp peer for scenario {name!r}; allowed: "
                          f"{', '.join(PEER_SCENARIOS)}")
    run = bench.prepare_step_rate(name, duration)
    scenario, control_dt, sim_time = run.scenario, run.control_dt, run.sim_time
    smo = [s for s in scenario["observers"] if s["kind"] == "flexible_link_smo" and s.get("enabled", True)]
    if len(smo) != 1 or smo[0].get("design", "auto") not in ("auto", "paper"):
        raise ConfigError(f"bench: {name!r} needs one enabled flexible_link_smo observer with design "
                          "'auto' or 'paper' for the peer to mirror")
    design = paper_design(float(smo[0].get("delta", 0.5)))
    constants = observer_constants(design, control_dt)

    # Untimed: one full nominal run whose noise realisation the peer reuses and whose
    # estimates the peer is compared against, and the peer's own first calls.
    with tempfile.TemporaryDirectory(prefix="mjfault-bench-") as tmp:
        reference, _doc, _paths, error = run_and_write(scenario, "nominal", Path(tmp), record=False)
    if error is not None:
        raise error
    noise = realised_noise(reference)
    x0 = tuple(scenario["initial_state"])
    peer_closed_loop(design, constants, 4 * control_dt, noise, control_dt, x0)

    peer = None

    def time_peer() -> float:
        nonlocal peer
        t0 = time.perf_counter()
        peer = peer_closed_loop(design, constants, scenario["duration"], noise, control_dt, x0)
        wall = time.perf_counter() - t0
        if peer.status != 0:
            raise MjfaultError(f"bench: the scipy peer failed: {peer.message}")
        return wall

    times = bench.interleave({"bare_mj_step": run.bare,
                              "pipeline_mujoco": lambda: run.pipeline("mujoco"),
                              "pipeline_nominal": lambda: run.pipeline("nominal"),
                              "peer_solve_ivp": time_peer}, repeats)
    meas = bench.step_rate_measurements(run, times)
    stats = bench.timing_stats(times["peer_solve_ivp"])
    meas["peer_solve_ivp"] = {
        "what": "solve_ivp(rhs, (0, T), X0, method='RK45', max_step=control_dt, rtol=1e-3, "
                "atol=1e-6): nominal model (28) + descriptor SMO (10)-(14) + STO (21)-(23)",
        "rhs_evaluations": peer.nfev, **stats,
        "realtime_factor": bench.per_second(sim_time, stats),
        "rhs_evaluations_per_s": bench.per_second(peer.nfev, stats),
    }
    rtf = {m: meas[m]["realtime_factor"]["median"] for m in MEASUREMENTS}
    ratios = {
        "pipeline_over_bare_step_rate": meas["pipeline_mujoco"]["steps_per_s"]["median"]
        / meas["bare_mj_step"]["steps_per_s"]["median"],
        "pipeline_mujoco_over_peer_realtime": rtf["pipeline_mujoco"] / rtf["peer_solve_ivp"],
        "pipeline_nominal_over_peer_realtime": rtf["pipeline_nominal"] / rtf["peer_solve_ivp"],
    }
    w0 = scenario["metrics"]["window"][0]
    window = (w0 if w0 < sim_time else 0.0, sim_time)
    agreement = _agreement(reference, peer, window)
    # The peer's hand-written faults must be the scenario's (the pipeline's true signals).
    agreement["peer_faults_max_abs_difference"] = {
        fault: float(np.max(np.abs(np.array([fn(t) for t in reference.t]) - reference.faults_true[fault])))
        for fault, fn in (("fa", paper_fa), ("fs", paper_fs))
    }
    agreement["noise_std_realised"] = float(noise.std())
    doc = {
        "scenario": name,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "duration": sim_time,
        "physics_dt": run.physics_dt,
        "control_dt": control_dt,
        "repeats": repeats,
        "order": bench.ORDER,
        "overrides": run.overrides,
        "machine": bench.machine_info(),
        "versions": {**versions(), "scipy": scipy.__version__},
        "measurements": meas,
        "ratios": ratios,
        "targets": dict(TARGETS),
        "pass": {key: bool(ratios[key] >= target) for key, target in TARGETS.items()},
        "peer_constants": {k: (None if math.isinf(v) else v) for k, v in constants.items()},
        "agreement": agreement,
    }
    path = Path(out_dir) / f"{name}{SUFFIX}"
    bench.write_json_atomically(doc, path)
    return doc, path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", nargs="?", default="flexible-link-paper", choices=PEER_SCENARIOS)
    parser.add_argument("--out", default="benchmarks/results")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated seconds (default: the scenario's)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    try:
        doc, path = run_peer_benchmark(args.name, Path(args.out), args.duration, args.repeats)
    except MjfaultError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(doc["ratios"], indent=2))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
