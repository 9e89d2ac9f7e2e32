"""Seed 001 end to end: scenarios car-lane-keeping-sensor-faults and car-healthy, both plants.

Every bound below was measured first (values in the comments, seed 0 unless stated; this
machine, MuJoCo 4.0.1) and then given the stated margin. The runs are module-scoped: the
faulty scenario once per plant through the pipeline (which reruns it with the other FTC mode
for ``metrics.tracking``), the healthy one on the held-out seeds 5 and 6.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mjfault.config import load_scenario
from mjfault.errors import ConfigError
from mjfault.metrics import metrics_for
from mjfault.pipeline import run_and_write
from mjfault.sim.runner import ObserverContext, Session

FAULTY = "car-lane-keeping-sensor-faults"
HEALTHY = "car-healthy"
PLANTS = ("nominal", "mujoco")


@pytest.fixture(scope="module", autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # cvxpy/Clarabel notices of the one LMI solve
        yield


@pytest.fixture(scope="module")
def faulty(tmp_path_factory):
    """plant -> (result with ftc = true, its metrics document incl. the ftc = false rerun)."""
    out = tmp_path_factory.mktemp("runs")
    runs = {}
    for kind in PLANTS:
        result, doc, _, error = run_and_write(load_scenario(FAULTY), kind, out, record=False)
        assert error is None and result.status == "ok"
        runs[kind] = (result, doc)
    return runs


@pytest.fixture(scope="module")
def healthy():
    sc = load_scenario(HEALTHY)
    return {(kind, seed): Session(sc, kind, seed).run() for kind in PLANTS for seed in (5, 6)}


def test_ftc_halves_the_max_lateral_deviation(faulty):
    """Issue target: with FTC the max |lateral deviation| of the CG from the path is at most
    half of that without. Measured [m], PID alone / with FTC: nominal 1.404 / 0.298 (ratio
    0.21), MuJoCo 1.388 / 0.357 (0.26); car-healthy (no faults, FTC on) 0.300 and 0.356."""
    measured = {"nominal": (1.404, 0.298), "mujoco": (1.388, 0.357)}
    for kind, (_, doc) in faulty.items():
        tr = doc["tracking"]
        assert tr["output"] == "lateral_deviation" and tr["baseline"] == "false"
        pid, ftc = tr["max_error"]["false"][0], tr["max_error"]["true"][0]
        assert ftc <= 0.5 * pid, (kind, pid, ftc)
        assert (pid, ftc) == pytest.approx(measured[kind], rel=0.05), kind
        assert tr["eta_percent"]["true"][0] >= 50.0


def test_ftc_run_is_as_good_as_healthy(faulty, healthy):
    """FTC restores the healthy loop: the max deviation under the faults is within 5 % of the
    healthy run's (held-out seeds: nominal 0.302-0.308, MuJoCo 0.351-0.352 m)."""
    for kind, (result, _) in faulty.items():
        i = result.output_names.index("lateral_deviation")
        dev = np.abs(result.y_clean[:, i]).max()
        ref = max(np.abs(healthy[(kind, s)].y_clean[:, i]).max() for s in (5, 6))
        assert dev <= 1.05 * ref, (kind, dev, ref)


def test_sensor_fault_estimates_track(faulty):
    """NRMSE over [1, 15] s (normalised by the fault's range: 1 rad, 1 m). Measured, FTC on:
    nominal f_psiL 0.0027, f_yL 0.0107 (the 1e-2 m y_L noise passes straight into f-hat);
    MuJoCo f_psiL 0.0089, f_yL 0.081 (open-loop psi_L/y_L integrators of the TS model
    against servo lag, roll, the magic formula and the look-ahead curvature)."""
    bounds = {"nominal": {"lk/f_psiL": 0.0027, "lk/f_yL": 0.0107},
              "mujoco": {"lk/f_psiL": 0.0089, "lk/f_yL": 0.081}}
    for kind, (_, doc) in faulty.items():
        for key, value in bounds[kind].items():
            got = doc["faults"][key]["nrmse"]
            assert got <= 1.3 * value, (kind, key, got)
    # the MuJoCo gap is real: more than 3x the nominal plant's error on both faults
    for key in ("lk/f_psiL", "lk/f_yL"):
        assert faulty["mujoco"][1]["faults"][key]["nrmse"] > 3 * faulty["nominal"][1]["faults"][key]["nrmse"]


def test_output_estimates_and_state_mapping(faulty):
    """Fault-free output estimates C x-hat, scored against the clean outputs. Measured RMSE,
    FTC on: nominal side_slip 1e-4 rad, yaw_rate 1e-4 rad/s, psi_L 1e-4 rad, y_L 0.0036 m;
    MuJoCo 7e-4, 6.0e-3, 3.0e-3, 0.078."""
    bounds = {"nominal": {"side_slip": 3e-4, "yaw_rate": 3e-4, "psi_L": 3e-4, "y_L": 0.006},
              "mujoco": {"side_slip": 1e-3, "yaw_rate": 8e-3, "psi_L": 4e-3, "y_L": 0.1}}
    for kind, (result, doc) in faulty.items():
        for name, bound in bounds[kind].items():
            assert doc["outputs"][f"lk/{name}"]["rmse"] <= bound, (kind, name)
        xhat = result.state_est["lk"]
        est = {n for n, col in zip(result.state_names, xhat.T) if np.isfinite(col).all()}
        # the nominal plant's states are the design model's (+ arc length s); MuJoCo shares the yaw rate
        assert est == ({"beta", "yaw_rate", "psi_L", "y_L"} if kind == "nominal" else {"yaw_rate"})


def test_faults_are_detected(faulty):
    """Thresholds of car-healthy. Measured delays from the 0.5 s onset, both plants: f_psiL
    (0.0096 rad) 0.02 s; f_yL (0.22 m) 0.12 s and sensor 0.11 s: 0.5 sin 2 pi t passes 0.22 m
    asin(0.44) / 2 pi = 0.072 s after onset, plus the 0.05 s residual filter."""
    for kind, (_, doc) in faulty.items():
        det = doc["detection"]
        for key, delay in (("lk/f_psiL", 0.03), ("lk/f_yL", 0.13), ("lk/sensor", 0.13)):
            assert det[key]["detected_episodes"] == 1 and det[key]["missed_episodes"] == 0, (kind, key)
            assert det[key]["detection_delay_s"] <= delay, (kind, key, det[key]["detection_delay_s"])


def test_false_alarm_rate_on_held_out_seeds(healthy):
    """Issue target: FAR <= 1 % for every evaluated residual, both plants, seeds 5 and 6
    (the thresholds come from seeds 0-4). Measured: 0 false alarms everywhere; the largest
    healthy residual over threshold: f_yL 0.1772 / 0.22 m (MuJoCo), f_psiL 0.0077 / 0.0096."""
    for (kind, seed), result in healthy.items():
        det = metrics_for(result)["detection"]
        assert set(det) == {"lk/f_psiL", "lk/f_yL", "lk/sensor"}
        for key, d in det.items():
            assert d["fault_free_samples"] == result.n
            assert d["false_alarm_rate"] <= 0.01, (kind, seed, key, d["false_alarm_rate"])


def test_ftc_switch_and_config_errors():
    assert load_scenario(FAULTY, ["ftc=false"])["ftc"] is False
    with pytest.raises(ConfigError, match="'ftc' = 'maybe'; allowed: .*false, true"):
        load_scenario(FAULTY, ["ftc=maybe"])
    with pytest.raises(ConfigError, match="unknown key 'gain'"):
        Session(load_scenario(FAULTY, ["observers.0.gain=1"]), "nominal")
    for key, value, what in (("faults", '["a"]', "faults"), ("initial", "zero", "initial"),
                             ("schedule", "true_state", "schedule"), ("discount", "-1", "discount"),
                             ("vehicle", "seed009", "vehicle"), ("speed", "0", "speed")):
        with pytest.raises(ConfigError, match=what):
            Session(load_scenario(FAULTY, [f"observers.0.{key}={value}"]), "nominal")
    # the FTC input names an estimate the observer does not produce
    with pytest.raises(ConfigError, match="no such fault estimate"):
        Session(load_scenario(FAULTY, ['controller.estimates.y_L="lk/f_y"']), "nominal")


def test_from_spec_needs_the_plant_channels():
    from mjfault.observers.car_lane_keeping import from_spec

    ctx = ObserverContext("bicycle_car", "mujoco", 0.01, ("steer_front",), ("yaw_rate", "psi_L", "y_L"), ("x",))
    with pytest.raises(ConfigError, match="side_slip"):
        from_spec({"name": "lk", "kind": "car_lane_keeping"}, "here", ctx)


def test_design_summary():
    """``mjfault design``: the discounted LMI (34) at 1 /s, rechecked (lambda measured 915.9)."""
    from mjfault.observers.registry import design_summaries

    out = design_summaries(load_scenario(FAULTY), "mujoco")["lk"]
    assert out["solver_status"] == "optimal" and out["margin"] > 0
    assert out["certificate"]["lambda"] == pytest.approx(915.9, rel=0.03)
    assert out["certificate"]["discount"] == 1.0
