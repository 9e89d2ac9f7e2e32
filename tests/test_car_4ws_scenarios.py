"""Seed 002 end to end: the car-4ws-* scenarios on the nominal (paper) and MuJoCo plants.

Every number asserted here was measured first (``/tmp/venv1/bin/python`` runs of the
shipped scenarios, seed 0 unless stated) and is asserted with the margin stated next to it.
Targets (issue 4, the paper's claims): yaw-rate error <= 0.006 deg/s and side-slip error <=
0.002 deg after the transient that follows each fault onset (``metrics.output_windows``,
0.5 s settle), front / rear fault NRMSE <= 0.15 (RMSE over [0, 10] s / range of the fault)
on the nominal plant; false-alarm rate <= 1 % on car-4ws-healthy, held-out seeds, both plants.
"""

import copy
import math
import warnings

import numpy as np
import pytest

from mjfault.config import load_scenario
from mjfault.control.car_4ws import CAR_4WS_FTC_MODES, Car4WSController
from mjfault.errors import ConfigError
from mjfault.metrics import metrics_for
from mjfault.design_models.car_4ws import design_model_4ws
from mjfault.plants.bicycle_car import BicycleCarNominal
from mjfault.sim.runner import ObserverContext, run_scenario

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

DEG = 180.0 / math.pi
PLANTS = ("nominal", "mujoco")
FAULT_SCENARIOS = ("car-4ws-faults-apart-dry", "car-4ws-faults-together-dry", "car-4ws-faults-together-wet")
TARGET_YAW, TARGET_BETA, TARGET_NRMSE = 0.006, 0.002, 0.15

# measured (seed 0): max |error| in the output windows [deg/s, deg], NRMSE front, rear
MEASURED = {
    ("car-4ws-faults-apart-dry", "nominal"): (8.9e-4, 9.3e-4, 0.070, 0.063),
    ("car-4ws-faults-together-dry", "nominal"): (8.9e-4, 9.3e-4, 0.120, 0.067),
    ("car-4ws-faults-together-wet", "nominal"): (8.9e-4, 9.3e-4, 0.097, 0.062),
    ("car-4ws-faults-apart-dry", "mujoco"): (8.9e-4, 9.3e-4, 0.204, 0.185),
    ("car-4ws-faults-together-dry", "mujoco"): (8.9e-4, 9.3e-4, 0.406, 0.227),
    ("car-4ws-faults-together-wet", "mujoco"): (8.9e-4, 9.3e-4, 0.376, 0.219),
}


def _realloc(scenario):
    """The scenario with ftc = "reallocation" (set after validation: the lead adds the mode
    to mjfault.control.FTC_MODES; the controller checks it itself)."""
    s = copy.deepcopy(scenario)
    s["ftc"] = "reallocation"
    return s


def _fault_windows(r, settle=0.5):
    w = np.zeros(r.t.shape, bool)
    for name, a in r.faults_active.items():
        idx = np.flatnonzero(a)
        if name.startswith("f_") and idx.size:
            w |= (r.t >= r.t[idx[0]]) & (r.t <= r.t[idx[-1]] + settle)
    return w


def yaw_tracking(r):
    """|r - r_ref| over the fault windows (onset to clearance + 0.5 s): RMS, max [deg/s]."""
    e = np.abs(r.y_clean[:, r.output_names.index("yaw_rate")] - r.controller_signals["r_ref"]) * DEG
    w = _fault_windows(r)
    return float(np.sqrt(np.mean(e[w] ** 2))), float(e[w].max())


@pytest.fixture(scope="module")
def scenarios():
    return {n: load_scenario(n) for n in (*FAULT_SCENARIOS, "car-4ws-healthy")}


@pytest.fixture(scope="module")
def runs(scenarios):
    out = {}
    for n in FAULT_SCENARIOS:
        for pk in PLANTS:
            out[(n, pk, "none")] = run_scenario(scenarios[n], pk)
    for n in FAULT_SCENARIOS:
        for pk in PLANTS:
            out[(n, pk, "reallocation")] = run_scenario(_realloc(scenarios[n]), pk)
    return out


@pytest.fixture(scope="module")
def healthy(scenarios):
    return {(pk, seed): run_scenario(scenarios["car-4ws-healthy"], pk, seed)
            for pk in PLANTS for seed in range(8)}


# ------------------------------------------------------------------------------- nominal plant
def test_paper_model_nominal_plant_is_seed_002_eq_13():
    """Linearised in (beta, r): A + sigma D1 + d phi/dx, B + sigma D2 (sigma = 0.25)."""
    n = BicycleCarNominal(vehicle="seed002", speed=120 / 3.6, model="paper_4ws")
    assert n.disturbance_inputs == ("gust_force", "d")
    dm = design_model_4ws(120 / 3.6)
    At, Bt = dm.true_AB()
    lin = n.linearize()
    A, B = lin.A, lin.B
    P = np.array([[0, 1], [1, 0]])  # (beta, r) <-> (omega_r, beta)
    np.testing.assert_allclose(P @ A[:2, :2] @ P, At + np.array([[0, 0.1], [0, 0.8]]), atol=1e-7)
    np.testing.assert_allclose(P @ B[:2], Bt, atol=1e-7)
    # d enters through G~ = (pi/180)[1, 1]
    n.set_disturbance_inputs([0.0, 2.0])
    dx = n._rhs(n._x, [0.0, 0.0, 0.0, 2.0], n._coef)
    assert dx[0] == pytest.approx(2 * math.pi / 180) and dx[1] == pytest.approx(2 * math.pi / 180)
    with pytest.raises(ConfigError, match="model = 'car'"):
        BicycleCarNominal(model="car")
    with pytest.raises(ConfigError, match="sigma"):
        BicycleCarNominal(sigma=0.1)
    with pytest.raises(ConfigError, match="linear"):
        BicycleCarNominal(model="paper_4ws", tire="pacejka")
    with pytest.raises(ConfigError, match="sigma"):
        design_model_4ws(sigma=2.0)


# ------------------------------------------------------------------------------- headline claims
@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_nominal_meets_the_papers_claims(runs, name):
    m = metrics_for(runs[(name, "nominal", "none")])
    yaw = m["outputs"]["hinf/yaw_rate"]["max_abs_error"] * DEG
    beta = m["outputs"]["hinf/side_slip"]["max_abs_error"] * DEG
    nf, nr = m["faults"]["hinf/f_front"]["nrmse"], m["faults"]["hinf/f_rear"]["nrmse"]
    y0, b0, nf0, nr0 = MEASURED[(name, "nominal")]
    # noise-dominated state errors (std 5e-6 = 2.9e-4 deg): measured x 1.2, inside the claims
    assert yaw <= 1.2 * y0 <= TARGET_YAW and beta <= 1.2 * b0 <= TARGET_BETA
    assert nf <= nf0 + 0.01 <= TARGET_NRMSE and nr <= nr0 + 0.01 <= TARGET_NRMSE


@pytest.mark.parametrize("name", FAULT_SCENARIOS)
def test_mujoco_numbers_beside_them(runs, name):
    """MuJoCo: the state errors stay within the claims (noise-dominated), the fault NRMSE
    does not (0.18-0.41): mostly the paper's phi~ in the observer, which the car does not
    have (the linear-bicycle nominal plant gives the same numbers), then the servo lag
    (docs/reproductions/bicycle_car.md, "The MuJoCo gap, measured")."""
    m = metrics_for(runs[(name, "mujoco", "none")])
    yaw = m["outputs"]["hinf/yaw_rate"]["max_abs_error"] * DEG
    beta = m["outputs"]["hinf/side_slip"]["max_abs_error"] * DEG
    nf, nr = m["faults"]["hinf/f_front"]["nrmse"], m["faults"]["hinf/f_rear"]["nrmse"]
    y0, b0, nf0, nr0 = MEASURED[(name, "mujoco")]
    assert yaw <= 1.2 * y0 and beta <= 1.2 * b0
    assert nf == pytest.approx(nf0, abs=0.01) and nr == pytest.approx(nr0, abs=0.01)
    assert nf > TARGET_NRMSE  # not met on MuJoCo (reported)


def test_faults_are_detected(runs):
    """Every episode detected on both plants; measured delays [s] front / rear: nominal 0.01 /
    0.01; MuJoCo 0.06 / 0.03 (apart), 0.04 / 0.03 (together dry), 0.07 / 0.04 (together
    wet). On MuJoCo f_af2 = 0.25 deg is below the 0.258 deg threshold (its servo lag) and
    crosses it only through the estimate's overshoot."""
    for n in FAULT_SCENARIOS:
        for pk in PLANTS:
            d = metrics_for(runs[(n, pk, "none")])["detection"]
            for key in ("hinf/f_front", "hinf/f_rear"):
                assert d[key]["episodes"] == 1 and d[key]["missed_episodes"] == 0, (n, pk, key)
                bound = 0.025 if pk == "nominal" else (0.11 if key.endswith("front") else 0.05)
                assert d[key]["detection_delay_s"] <= bound + 1e-9, (n, pk, key, d[key])
                assert d[key]["false_alarm_rate"] <= 0.02  # measured <= 0.0077 nominal, 0.014 MuJoCo


# ------------------------------------------------------------------------------- false alarms
def test_thresholds_are_1_25_x_the_healthy_maximum(healthy, scenarios):
    """Per plant: the nominal detector would be blind to the 0.25 deg front fault of 4.1.2 /
    4.2 under MuJoCo's threshold (0.263 deg, set by phi~ and the servo lag)."""
    thr = {d["residual"]: d["threshold"] for d in scenarios["car-4ws-healthy"]["metrics"]["detection"]}
    realloc = scenarios["car-4ws-healthy"]["controller"]["reallocation"]["thresholds"]
    for j, key in enumerate(("hinf/f_front", "hinf/f_rear")):
        for pk in PLANTS:
            peak = max(float(np.max(r.residuals[key][(r.t >= 0.5)]))
                       for (kind, seed), r in healthy.items() if seed < 5 and kind == pk)
            assert thr[key][pk] == pytest.approx(1.25 * peak, rel=2e-3)
            assert realloc[pk][j] == thr[key][pk]  # the controller diagnoses with the same
        for n in FAULT_SCENARIOS:  # the same thresholds everywhere (detection and controller)
            d = {x["residual"]: x["threshold"] for x in scenarios[n]["metrics"]["detection"]}
            assert d[key] == thr[key]
            assert scenarios[n]["controller"]["reallocation"]["thresholds"] == realloc


@pytest.mark.parametrize("pk", PLANTS)
def test_false_alarm_rate_on_held_out_seeds(healthy, pk):
    for seed in (5, 6, 7):
        for key, d in metrics_for(healthy[(pk, seed)])["detection"].items():
            assert d["false_alarm_rate"] <= 0.01, (pk, seed, key, d)
    # measured healthy peaks |f_hat| [deg]: nominal 0.060 / 0.022 (stiffness uncertainty
    # sigma N = 6.25 % of the slip angle, B^-1 G~ d), MuJoCo 0.21 / 0.104 (phi~ + servo lag)
    r = healthy[(pk, 5)]
    peak = float(np.max(r.residuals["hinf/f_front"][r.t >= 0.5])) * DEG
    assert peak == pytest.approx(0.060 if pk == "nominal" else 0.206, rel=0.05)


# ------------------------------------------------------------------------------- reallocation
def test_reallocation_improves_yaw_rate_tracking_apart(runs):
    """RMS |r - r_ref| over the fault windows, apart-dry: measured nominal 0.473 -> 0.179,
    MuJoCo 0.456 -> 0.266 deg/s. The maxima (onset transients) do not improve: measured
    0.620 -> 0.622 nominal, 0.784 -> 0.923 MuJoCo (diagnosis + 0.2 s filter lag)."""
    for pk, (rms0, rms1) in (("nominal", (0.473, 0.179)), ("mujoco", (0.456, 0.266))):
        a = yaw_tracking(runs[("car-4ws-faults-apart-dry", pk, "none")])
        b = yaw_tracking(runs[("car-4ws-faults-apart-dry", pk, "reallocation")])
        assert a[0] == pytest.approx(rms0, rel=0.05) and b[0] == pytest.approx(rms1, rel=0.05)
        assert b[0] < 0.6 * a[0]
        # the estimates are unharmed by the compensation (NRMSE within 0.01)
        ma = metrics_for(runs[("car-4ws-faults-apart-dry", pk, "none")])["faults"]
        mb = metrics_for(runs[("car-4ws-faults-apart-dry", pk, "reallocation")])["faults"]
        for k in ma:
            assert abs(ma[k]["nrmse"] - mb[k]["nrmse"]) < 0.011


def test_reallocation_together(runs):
    """4.1.2 / 4.2: with its own plant's threshold the nominal diagnosis holds the front fault
    95 % of [3, 5) s: RMS |r - r_ref| 0.172 -> 0.070 (dry), 0.227 -> 0.087 deg/s (wet). On
    MuJoCo f_af2 = 0.25 deg sits at the servo-lag threshold (0.258 deg): the dry front is
    diagnosed 84 % of the episode and reallocation helps (0.162 -> 0.098), the wet one 20 %
    and reallocating the rear alone does not (0.215 -> 0.217) (measured; with the thresholds
    before issue 9, 0.263 deg, the dry case was diagnosed 18 % and got worse, 0.168 -> 0.183)."""
    expected = {("car-4ws-faults-together-dry", "nominal"): (0.172, 0.070),
                ("car-4ws-faults-together-wet", "nominal"): (0.227, 0.087),
                ("car-4ws-faults-together-dry", "mujoco"): (0.162, 0.098),
                ("car-4ws-faults-together-wet", "mujoco"): (0.215, 0.217)}
    diagnosed = {"nominal": (0.9, 1.0), "car-4ws-faults-together-dry": (0.75, 0.95),
                 "car-4ws-faults-together-wet": (0.1, 0.3)}  # measured 0.95, 0.84, 0.20
    for (n, pk), (rms0, rms1) in expected.items():
        a, b = yaw_tracking(runs[(n, pk, "none")]), yaw_tracking(runs[(n, pk, "reallocation")])
        assert a[0] == pytest.approx(rms0, rel=0.05) and b[0] == pytest.approx(rms1, rel=0.05), (n, pk)
        r = runs[(n, pk, "reallocation")]
        episode = (r.t >= 3.0) & (r.t < 5.0)
        front = float(np.mean(r.controller_signals["front_faulty"][episode] > 0))
        lo, hi = diagnosed["nominal" if pk == "nominal" else n]
        assert lo < front <= hi, (n, pk, front)


def test_reference_model_and_signals(runs):
    r = runs[("car-4ws-faults-apart-dry", "nominal", "reallocation")]
    assert set(r.controller_signals) == {"r_ref", "yaw_error", "front_faulty", "rear_faulty", "qp_status"}
    ff = r.controller_signals["front_faulty"]
    on = r.t[ff > 0]
    assert on.min() >= 1.0 and on.max() < 2.5  # diagnosed only around its episode
    assert set(np.unique(r.controller_signals["qp_status"])) <= {0.0, 1.0}  # 1 = osqp solved
    # the fault-free design loop peaks at 1.69 deg/s (measured; the feedback M of (23),
    # closed-loop poles -4.8 .. -80 rad/s, damps the 2 deg feed-forward; the paper's Fig. 2b
    # shows ~6 deg/s with an unknown CarSim driver)
    assert np.abs(r.controller_signals["r_ref"]).max() * DEG == pytest.approx(1.69, rel=0.02)


def test_paper_identity_form(scenarios):
    """Cbar = I4: the faults measured as road-wheel angle - command. Nominal NRMSE 0.055 /
    0.055 (the one-step lag of the measured fault), MuJoCo 0.140 / 0.142 (servo lag in
    the 'measurement')."""
    s = copy.deepcopy(scenarios["car-4ws-faults-apart-dry"])
    s["observers"][0]["measured"] = "paper_identity"
    for pk, ref in (("nominal", 0.055), ("mujoco", 0.141)):
        f = metrics_for(run_scenario(s, pk))["faults"]
        for k in ("hinf/f_front", "hinf/f_rear"):
            assert f[k]["nrmse"] == pytest.approx(ref, abs=0.01)


# ------------------------------------------------------------------------------- config errors
def _ctx(plant_kind="nominal"):
    from mjfault.design_models.vehicle import INPUT_NAMES, OUTPUT_NAMES
    from mjfault.plants.bicycle_car import NOMINAL_STATE_NAMES
    return ObserverContext("bicycle_car", plant_kind, 0.01, INPUT_NAMES, OUTPUT_NAMES, NOMINAL_STATE_NAMES)


def test_config_errors(scenarios):
    from mjfault.observers import car_4ws as mod
    from mjfault.design_models.vehicle import INPUT_NAMES, OUTPUT_NAMES

    spec = {"name": "hinf", "kind": "car_4ws_hinf"}
    with pytest.raises(ConfigError, match="measured"):
        mod.from_spec({**spec, "measured": "faults"}, "here", _ctx())
    with pytest.raises(ConfigError, match="faults"):
        mod.from_spec({**spec, "faults": ["a", "a"]}, "here", _ctx())
    with pytest.raises(ConfigError, match="speed_kmh"):
        mod.from_spec({**spec, "speed_kmh": -3}, "here", _ctx())
    from mjfault.observers.registry import make_observer

    with pytest.raises(ConfigError, match="unknown key 'gain'"):
        make_observer({**spec, "gain": 1}, "here", _ctx())
    ctx = ObserverContext("bicycle_car", "nominal", 0.01, INPUT_NAMES, ("yaw_rate", "side_slip"), ("beta",))
    with pytest.raises(ConfigError, match="steer_front_angle"):
        mod.from_spec({**spec, "measured": "paper_identity"}, "here", ctx)
    obs = mod.from_spec(spec, "here", _ctx())
    assert obs.output_estimates == ("yaw_rate", "side_slip") and obs.estimated_states == (1, 0)
    ctrl = scenarios["car-4ws-faults-apart-dry"]["controller"]
    assert CAR_4WS_FTC_MODES == ("none", "reallocation")
    with pytest.raises(ConfigError, match="ftc = 'fast'"):
        Car4WSController(ctrl, "here", INPUT_NAMES, OUTPUT_NAMES, ftc="fast")
    with pytest.raises(ConfigError, match="unknown key 'gain'"):
        Car4WSController({**ctrl, "gain": 1}, "here", INPUT_NAMES, OUTPUT_NAMES)
    with pytest.raises(ConfigError, match="needs key 'thresholds'"):
        Car4WSController({**ctrl, "reallocation": {}}, "here", INPUT_NAMES, OUTPUT_NAMES, ftc="reallocation")
    with pytest.raises(ConfigError, match="faulty"):
        Car4WSController({**ctrl, "reallocation": {"thresholds": [1, 1], "faulty": "drop"}}, "here",
                         INPUT_NAMES, OUTPUT_NAMES)
    with pytest.raises(ConfigError, match="angle_limits"):
        Car4WSController({**ctrl, "angle_limits": [0.6]}, "here", INPUT_NAMES, OUTPUT_NAMES)
    with pytest.raises(ConfigError, match="feedforward.steer_middle"):
        Car4WSController({**ctrl, "feedforward": {"steer_middle": {}}}, "here", INPUT_NAMES, OUTPUT_NAMES)
    c = Car4WSController(ctrl, "here", INPUT_NAMES, OUTPUT_NAMES)
    c.bind(0.01)
    with pytest.raises(ConfigError, match="not a car_4ws_hinf observer"):
        c.check_references([])


def test_hold_mode_runs_and_holds(scenarios):
    """faulty = "hold": the diagnosed actuator is frozen at its command; measured nominal RMS
    0.48 -> 3.60 deg/s: frozen mid-manoeuvre, the front wheel stops following the lane change
    and the rear alone cannot meet both yaw moment and lateral force. Hence "compensate"
    is the default."""
    s = _realloc(scenarios["car-4ws-faults-apart-dry"])
    s["controller"]["reallocation"]["faulty"] = "hold"
    r = run_scenario(s, "nominal")
    on = r.controller_signals["front_faulty"] > 0
    u = r.u_cmd[:, 0]
    k = np.flatnonzero(on)
    run = k[: np.argmax(np.diff(k) > 1)] if np.any(np.diff(k) > 1) else k
    assert np.ptp(u[run[1:]]) < 1e-12  # frozen while diagnosed
    rms, _ = yaw_tracking(r)
    assert rms == pytest.approx(3.60, rel=0.05)
