"""Speed benchmark, side by side in one process: bare ``mj_step``, the pipeline, a scipy peer.

Four measurements of the same scenario, interleaved round by round (the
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
``peer_solve_ivp``
    The same closed loop as a paper author would write it in Python: one
    ``rhs(t, X)`` holding the nominal model (28) of seed 004 and the
    continuous-time observers (10)-(14), (21)-(23), integrated by
    ``scipy.integrate.solve_ivp(method="RK45", max_step=control_dt)``.

Rates on one footing: real-time factor (simulated s per wall s) for the
pipeline on both plants and the peer; physics steps per wall second for the
bare loop and the pipeline. ``ratios`` use medians. The LMI design is solved
once before anything is timed.
"""

from __future__ import annotations

import datetime as _dt
import gc
import json
import math
import os
import platform
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjfault.errors import ConfigError, MjfaultError

MEASUREMENTS = ("bare_mj_step", "pipeline_mujoco", "pipeline_nominal", "peer_solve_ivp")
# Observer kinds that are baselines (left out of the timed pipeline, as the issue asks).
BASELINE_KINDS = ("flexible_link_kf",)
# Scenarios for which a hand-written peer exists (the peer hard-codes its paper's loop).
PEER_SCENARIOS = ("flexible-link-paper",)
# Scenarios measured against real time only (their issues' targets, simulated s per wall s).
# scenario -> real-time factor the full pipeline must reach on MuJoCo (issues 3 and 5)
REALTIME_TARGETS = {"hydraulic-slider-combined": 10.0, "uav-model-1": 20.0, "uav-model-2": 20.0,
                    "uav-healthy": 20.0, "car-lane-keeping-sensor-faults": 20.0, "car-healthy": 20.0,
                    "car-4ws-faults-apart-dry": 20.0, "car-4ws-faults-together-dry": 20.0,
                    "car-4ws-faults-together-wet": 20.0, "car-4ws-healthy": 20.0}
TARGETS = {"pipeline_over_bare_step_rate": 0.25, "pipeline_mujoco_over_peer_realtime": 1.0}
# The bare loop's constant input (V): mid-range, inside the MJCF's +-30 V ctrlrange.
BARE_CTRL = 0.5


# --------------------------------------------------------------------------------------------
# The peer: seed 004's closed loop written plainly with scipy
# --------------------------------------------------------------------------------------------
def paper_fa(t: float) -> float:
    """Actuator fault of seed 004 sec. 4 (after eq. 29), 0 after 16.3 s."""
    if t < 10.0:
        return 0.5 * math.sin(10.0 * t)
    if t < 16.3:
        return -0.25 + 2.0 * math.sin(t - 10.0)
    return 0.0


def paper_fs(t: float) -> float:
    """Sensor fault of seed 004 sec. 4: 0.1 sin 20t, plus sin 5(t - 5) from 5 s."""
    fs = 0.1 * math.sin(20.0 * t)
    if t >= 5.0:
        fs += math.sin(5.0 * (t - 5.0))
    return fs


def paper_input(t: float) -> float:
    """The scenario's open-loop motor voltage (the paper does not print one)."""
    return 0.6 * math.sin(t) + 0.4 * math.sin(2.7 * t)


@dataclass
class PeerResult:
    t: np.ndarray  # (n,) control instants
    x: np.ndarray  # (n, 4) plant state
    fa_hat: np.ndarray  # (n,)
    fs_hat: np.ndarray  # (n,)
    beta: np.ndarray  # (n,) adaptive SMO gain
    k1: np.ndarray  # (n,) adaptive STO gain
    nfev: int
    status: int
    message: str


def peer_closed_loop(design, constants: dict, duration: float, noise: np.ndarray,
                     noise_dt: float, x0=(3.0, 2.75, 0.75, 1.5), rtol: float = 1e-3,
                     atol: float = 1e-6) -> PeerResult:
    """Seed 004's simulation as one ODE, integrated by ``solve_ivp`` (RK45).

    X = [x (4); z (descriptor SMO state); beta; x̂1 (STO); v (STO integral term); k1].

    Plant (28): x' = A x + B [u, sin x3] + E fa(t) + Gamma xi, xi = -S_l/J_l x4,
    y = C x + D fs(t) + w(t), w a zero-order-hold lookup of the pre-drawn
    ``noise`` table (one row per ``noise_dt``).

    Descriptor SMO (10)-(14) in continuous time, [y1; y2] = H y:
    S z' = (A4bar - L2 Cbar) z - G y2 + B1bar y1 + B2bar phi(C11^-1 y1, x̂2, u)
    + k B2bar M (y2 - Cbar x̂bar) + Gammabar nu1, x̂bar = z + S^-1 L1 y2,
    nu1 = -beta sign(s), s = N (Cbar x̂bar - y2),
    beta' = alpha |s| sign(|s| - eps) if beta > gamma else gamma, and beta' = 0
    at the cap ``beta_max`` (the implementation's deviation from the paper).

    Adaptive STO (21)-(23): e1 = x̂1 - C11^-1 y1,
    x̂1' = A1 x̂1 + A2 x̂2 + B1 phi(x̂1, x̂2, u) - k1 |e1|^1/2 sign(e1) + v,
    v' = -lam k1 sign(e1), k1' = omega1 sign(|e1| - eps1) if k1 > alpha_m else omega2;
    f̂a = E1^-1 v (25), f̂s = (D2^T D2)^-1 D2^T (third block of x̂bar) (Remark 5).

    ``max_step = noise_dt``: the right-hand side jumps at every noise sample,
    and an adaptive step larger than the sampling would step over samples.
    """
    from scipy.integrate import solve_ivp

    from mjfault.plants.flexible_link import design_model, perturbation

    model = design_model("paper")
    A, B, C = model.A, model.B, model.C
    E, Gam, D = model.E[:, 0], model.Gamma[:, 0], model.D[:, 0]
    ts, ds, g = design.ts, design.ds, design.gains
    Sinv, H, Tinv = ds.Sinv, ts.H, ts.Tinv
    A4L = ds.A4bar - g["L2"] @ ds.Cbar
    Cbar, Gy, B1bar, B2bar, Gbar = ds.Cbar, ds.G, ds.B1bar, ds.B2bar, ds.Gammabar
    kM = float(g["k"][0]) * B2bar @ g["M"]
    SiL1, N = Sinv @ ds.L1, g["N"]
    C11inv = np.linalg.inv(ts.C11)
    a1, A2, B1 = float(ts.A1[0, 0]), ts.A2[0], ts.B1[0]
    e1inv, c11inv = 1.0 / float(ts.E1[0, 0]), float(C11inv[0, 0])
    D2pinv = np.linalg.solve(ts.D2.T @ ts.D2, ts.D2.T)
    m1, nm, r = ts.m1, ts.A4.shape[0], ts.Gamma2.shape[1]
    nz = ds.S.shape[0]
    c = constants
    alpha, eps, gamma, beta_max = c["alpha"], c["eps"], c["gamma"], c["beta_max"]
    omega1, omega2, eps1, alpha_m = c["omega1"], c["omega2"], c["eps1"], c["alpha_m"]
    lam, k1_max = c["lam"], c["k1_max"]
    last = noise.shape[0] - 1

    def measure(t, x):
        # The 1e-9 keeps t = k * noise_dt in row k despite t / noise_dt rounding to k - 1e-16.
        return C @ x + D * paper_fs(t) + noise[min(int(t / noise_dt + 1e-9), last)]

    def rhs(t, X):
        x, z = X[:4], X[4:4 + nz]
        beta, x1h, v, k1 = X[4 + nz:]
        u = paper_input(t)
        dx = A @ x + B @ np.array([u, math.sin(x[2])]) + E * paper_fa(t) + Gam * perturbation(x[3])
        yt = H @ measure(t, x)
        y1, y2 = yt[:m1], yt[m1:]
        xbar = z + SiL1 @ y2
        x2h = xbar[:nm]
        xo = Tinv @ np.concatenate([C11inv @ y1, x2h])
        s = N @ (Cbar @ xbar - y2)
        # RK45's stages overshoot the cap (beta' ~ alpha |s| is large and switches), so the
        # injection uses beta projected on [gamma, beta_max], as the discrete observer clips it.
        beta_used = min(max(beta, gamma), beta_max)
        dz = Sinv @ (A4L @ z - Gy @ y2 + B1bar @ y1 + B2bar @ np.array([u, math.sin(xo[2])])
                     + kM @ (y2 - Cbar @ xbar) - beta_used * Gbar @ np.sign(s))
        ns = float(np.linalg.norm(s))
        if beta > gamma:
            dbeta = alpha * ns * (1.0 if ns > eps else -1.0)
        else:
            dbeta = gamma
        if beta >= beta_max and dbeta > 0.0:
            dbeta = 0.0
        e1 = x1h - c11inv * y1[0]
        sg = float(np.sign(e1))
        xs = Tinv @ np.concatenate([[x1h], x2h])
        dx1h = (a1 * x1h + A2 @ x2h + B1 @ np.array([u, math.sin(xs[2])])
                - k1 * math.sqrt(abs(e1)) * sg + v)
        dv = -lam * k1 * sg
        dk1 = omega1 * (1.0 if abs(e1) > eps1 else -1.0) if k1 > alpha_m else omega2
        if k1 >= k1_max and dk1 > 0.0:
            dk1 = 0.0
        return np.concatenate([dx, dz, [dbeta, dx1h, dv, dk1]])

    x0 = np.asarray(x0, float)
    # x̂(0) = 0 as in the paper: x̂bar(0) = 0, x̂1(0) = 0.
    y2_0 = (H @ measure(0.0, x0))[m1:]
    X0 = np.concatenate([x0, -SiL1 @ y2_0, [c["beta0"], 0.0, 0.0, c["k1_0"]]])
    n = int(round(duration / noise_dt)) + 1
    t_eval = np.arange(n) * noise_dt
    sol = solve_ivp(rhs, (0.0, t_eval[-1]), X0, method="RK45", t_eval=t_eval,
                    max_step=noise_dt, rtol=rtol, atol=atol)
    Y = sol.y.T
    x = Y[:, :4]
    # Estimates at the output instants, with the measurement of that instant (as x̂bar is defined).
    y2 = np.array([(H @ measure(t, xi))[m1:] for t, xi in zip(sol.t, x)])
    xbar = Y[:, 4:4 + nz] + y2 @ SiL1.T
    fs_hat = xbar[:, nm + r:] @ D2pinv[0]
    fa_hat = e1inv * Y[:, 4 + nz + 2]
    beta = np.clip(Y[:, 4 + nz], c["gamma"], c["beta_max"])  # the value the injection used
    return PeerResult(t=sol.t, x=x, fa_hat=fa_hat, fs_hat=fs_hat, beta=beta,
                      k1=Y[:, 4 + nz + 3], nfev=int(sol.nfev), status=int(sol.status),
                      message=str(sol.message))


def observer_constants(design, control_dt: float) -> dict:
    """The adaptation constants the pipeline's observer uses (read from it, not restated)."""
    from mjfault.observers.descriptor_smo import FlexibleLinkObserver

    obs = FlexibleLinkObserver(design, control_dt)
    smo, sto = obs.smo, obs.sto
    return {"alpha": smo.alpha, "eps": smo.eps, "gamma": smo.gamma, "beta0": smo.beta0,
            "beta_max": smo.beta_max, "boundary_layer": smo.bl, "omega1": sto.omega1,
            "omega2": sto.omega2, "eps1": sto.eps1, "alpha_m": sto.alpha_m, "lam": sto.lam,
            "k1_0": sto.k1_0, "k1_max": sto.k1_max}


# --------------------------------------------------------------------------------------------
# The benchmark
# --------------------------------------------------------------------------------------------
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


def _stats(times: list[float]) -> dict:
    return {"times_s": [round(v, 6) for v in times], "median_s": float(np.median(times)),
            "best_s": float(min(times))}


def _per_second(amount: float, stats: dict) -> dict:
    return {"median": amount / stats["median_s"], "best": amount / stats["best_s"]}


def _nrmse(t, error, true, window) -> float | None:
    """rms(error) / (max - min of ``true``) over ``window`` (the metrics' NRMSE), or None."""
    sel = (t >= window[0]) & (t <= window[1])
    if not sel.any():
        return None
    span = float(true[sel].max() - true[sel].min())
    if span <= 0.0:
        return None
    return float(np.sqrt(np.mean(error[sel] ** 2)) / span)


def realised_noise(result) -> np.ndarray:
    """The noise the pipeline drew, recovered from its measured and clean outputs.

    y_meas = y_clean + D fs + w on the nominal plant, so w = y_meas - y_clean - D fs(t_k);
    the peer reuses it so that the estimate comparison sees the same noise.
    """
    from mjfault.plants.flexible_link import PAPER_D

    fs = np.array([paper_fs(t) for t in result.t])
    return result.y_meas - result.y_clean - np.outer(fs, PAPER_D)


def _agreement(reference, peer: PeerResult, window) -> dict:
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


def _atomic_write_json(doc: dict, path: Path) -> None:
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


def _machine() -> dict:
    return {"platform": platform.platform(), "machine": platform.machine(),
            "processor": platform.processor() or None, "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "python_implementation": platform.python_implementation()}


def run_benchmark(name: str = "flexible-link-paper", out_dir: Path = Path("benchmarks/results"),
                  duration: float | None = None, repeats: int = 3) -> tuple[dict, Path]:
    """Measure the four side by side, write ``out_dir/<name>.json``, return (document, path)."""
    import scipy

    from mjfault.config import load_scenario
    from mjfault.observers.registry import flexible_link_smo_design
    from mjfault.pipeline import run_and_write, versions
    from mjfault.plants import make_plant

    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ConfigError(f"bench: repeats = {repeats!r}; allowed: int >= 1")
    if name in REALTIME_TARGETS:
        return run_realtime_benchmark(name, out_dir, duration, repeats)
    if name not in PEER_SCENARIOS:
        raise ConfigError(f"bench: no benchmark for scenario {name!r}; allowed: "
                          f"{', '.join(PEER_SCENARIOS + tuple(REALTIME_TARGETS))}")
    raw = load_scenario(name, duration=duration)
    overrides = [f"observers.{i}.enabled=false" for i, spec in enumerate(raw["observers"])
                 if spec["kind"] in BASELINE_KINDS]
    scenario = load_scenario(name, overrides, duration=duration)
    T, physics_dt, control_dt = scenario["duration"], scenario["physics_dt"], scenario["control_dt"]
    substeps = int(round(control_dt / physics_dt))
    n_control = int(round(T / control_dt)) + 1
    physics_steps = (n_control - 1) * substeps  # the loader checked: duration fits the grid
    sim_time = (n_control - 1) * control_dt
    smo = [s for s in scenario["observers"] if s["kind"] == "flexible_link_smo" and s.get("enabled", True)]
    if len(smo) != 1 or smo[0].get("design", "auto") not in ("auto", "paper"):
        raise ConfigError(f"bench: {name!r} needs one enabled flexible_link_smo observer with design "
                          "'auto' or 'paper' for the peer to mirror")
    delta = float(smo[0].get("delta", 0.5))

    # Untimed: the LMI designs, imports (rerun, scipy), first-call caches, and one full
    # nominal run whose noise realisation and estimates the peer is compared against.
    design = flexible_link_smo_design("paper", delta)
    flexible_link_smo_design("motor", delta)
    constants = observer_constants(design, control_dt)
    warm = load_scenario(name, overrides, duration=4 * control_dt)
    for kind in ("mujoco", "nominal"):
        _pipeline(warm, kind)
    with tempfile.TemporaryDirectory(prefix="mjfault-bench-") as tmp:
        reference, _doc, _paths, error = run_and_write(scenario, "nominal", Path(tmp), record=False)
    if error is not None:
        raise error
    noise = realised_noise(reference)
    x0 = tuple(scenario["initial_state"])
    peer_closed_loop(design, constants, 4 * control_dt, noise, control_dt, x0)

    plant = make_plant(scenario["plant"], "mujoco", physics_dt)
    plant.reset(np.array(x0))
    qpos0, qvel0 = plant.data.qpos.copy(), plant.data.qvel.copy()
    _bare_loop(plant.model, plant.data, qpos0, qvel0, min(physics_steps, 1000))

    times = {m: [] for m in MEASUREMENTS}
    peer = None
    for rnd in range(repeats):
        order = MEASUREMENTS[rnd % 4:] + MEASUREMENTS[: rnd % 4]
        for what in order:
            gc.collect()
            if what == "bare_mj_step":
                wall = _bare_loop(plant.model, plant.data, qpos0, qvel0, physics_steps)
            elif what == "pipeline_mujoco":
                wall, _ = _pipeline(scenario, "mujoco")
            elif what == "pipeline_nominal":
                wall, _ = _pipeline(scenario, "nominal")
            else:
                t0 = time.perf_counter()
                peer = peer_closed_loop(design, constants, T, noise, control_dt, x0)
                wall = time.perf_counter() - t0
                if peer.status != 0:
                    raise MjfaultError(f"bench: the scipy peer failed: {peer.message}")
            times[what].append(wall)

    stats = {m: _stats(times[m]) for m in MEASUREMENTS}
    meas = {
        "bare_mj_step": {
            "what": f"for _ in range(N): mujoco.mj_step(m, d), ctrl = {BARE_CTRL} V",
            "physics_steps": physics_steps, **stats["bare_mj_step"],
            "steps_per_s": _per_second(physics_steps, stats["bare_mj_step"]),
            "realtime_factor": _per_second(sim_time, stats["bare_mj_step"]),
        },
    }
    for kind in ("mujoco", "nominal"):
        key = f"pipeline_{kind}"
        meas[key] = {
            "what": f"run_and_write(scenario, {kind!r}, tmpdir): faults, observers (baselines off), "
                    "controller, metrics, rrd + npz + json",
            "physics_steps": physics_steps, "control_steps": n_control, **stats[key],
            "steps_per_s": _per_second(physics_steps, stats[key]),
            "realtime_factor": _per_second(sim_time, stats[key]),
        }
    meas["peer_solve_ivp"] = {
        "what": "solve_ivp(rhs, (0, T), X0, method='RK45', max_step=control_dt, rtol=1e-3, "
                "atol=1e-6): nominal model (28) + descriptor SMO (10)-(14) + STO (21)-(23)",
        "rhs_evaluations": peer.nfev, **stats["peer_solve_ivp"],
        "realtime_factor": _per_second(sim_time, stats["peer_solve_ivp"]),
        "rhs_evaluations_per_s": _per_second(peer.nfev, stats["peer_solve_ivp"]),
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
        "physics_dt": physics_dt,
        "control_dt": control_dt,
        "repeats": repeats,
        "order": "interleaved: one of each per round, order rotated each round",
        "overrides": overrides,
        "machine": _machine(),
        "versions": {**versions(), "scipy": scipy.__version__},
        "measurements": meas,
        "ratios": ratios,
        "targets": dict(TARGETS),
        "pass": {key: bool(ratios[key] >= target) for key, target in TARGETS.items()},
        "peer_constants": {k: (None if math.isinf(v) else v) for k, v in constants.items()},
        "agreement": agreement,
    }
    path = Path(out_dir) / f"{name}.json"
    _atomic_write_json(doc, path)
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
    times = {m: [] for m in measurements}
    for rnd in range(repeats):
        order = measurements[rnd % 3:] + measurements[: rnd % 3]
        for what in order:
            gc.collect()
            if what == "bare_plant_step":
                wall = _bare_plant_loop(plant, u, physics_steps)
            else:
                wall, _ = _pipeline(scenario, what.removeprefix("pipeline_"))
            times[what].append(wall)
    meas = {m: {**_stats(times[m]), "realtime_factor": _per_second(T, _stats(times[m]))}
            for m in measurements}
    meas["bare_plant_step"]["what"] = "plant.advance(u, 1) in a Python loop (custom physics included)"
    meas["bare_plant_step"]["steps_per_s"] = _per_second(physics_steps, _stats(times["bare_plant_step"]))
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
        "order": "interleaved: one of each per round, order rotated each round",
        "machine": _machine(), "versions": versions(), "measurements": meas, "ratios": ratios,
        "targets": {"pipeline_mujoco_realtime": target},
        "pass": {"pipeline_mujoco_realtime": bool(ratios["pipeline_mujoco_realtime"] >= target)},
    }
    path = Path(out_dir) / f"{name}.json"
    _atomic_write_json(doc, path)
    return doc, path
