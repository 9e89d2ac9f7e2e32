"""Seed 001 (sensor-fault-tolerant lane keeping): design model, LMI design, observer, FTC.

The closed loop is simulated here on the paper's own TS model (13) (memberships at
the true |alpha_f|, classic RK4 at 1 ms, control and observer at 10 ms), following a
double lane change, with the sensor faults (35) on psi_L and (36) on y_L. The MuJoCo
plant is another module's business; the numbers asserted below were measured
(values in the comments) and the margins are stated.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from mjfault.control.lane_keeping import LaneKeepingController
from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.observers.car_lane_keeping import LaneKeepingObserver
from mjfault.synthesis.car_lane_keeping import (
    descriptor_matrices,
    design_lane_keeping_observer,
    paper_lane_keeping_model,
)

DT = 0.01  # control period [s]
H = 1e-3  # plant RK4 step [s]
T_END = 15.0
SPEC = {"kind": "lane_keeping", "input": "steer", "sigma": 1.0, "kp": -0.1, "ki": -0.01, "kd": -0.02,
        "derivative_tau": 0.05, "limits": [-0.5, 0.5],
        "estimates": {"psi_L": "seed001_descriptor/f_psiL", "y_L": "seed001_descriptor/f_yL"}}
Y_NAMES = ("beta", "yaw_rate", "psi_L", "y_L", "rho_ref")


def dlc_curvature(X1=60.0, X2=140.0, w=3.5, Lc=12.0, length=400.0, dx=0.05):
    """Double lane change: centreline Y = w/2 (tanh((X-X1)/Lc) - tanh((X-X2)/Lc)),
    one 3.5 m lane to the left and back; curvature as a function of arc length.
    Peak curvature 9.4e-3 1/m (3.7 m/s^2 at 20 m/s)."""
    X = np.arange(0.0, length, dx)
    Y = w / 2 * (np.tanh((X - X1) / Lc) - np.tanh((X - X2) / Lc))
    d1 = np.gradient(Y, dx)
    d2 = np.gradient(d1, dx)
    s = np.concatenate([[0.0], np.cumsum(np.sqrt(1 + d1**2)[:-1] * dx)])
    return s, d2 / (1 + d1**2) ** 1.5


def f_psi(t, t0=0.5, tau=0.5):
    """(35): 1 - exp(-(t - 0.5)/0.5), read as starting at t0 = 0.5 s (0 before) [rad]."""
    return 0.0 if t < t0 else 1.0 - math.exp(-(t - t0) / tau)


def f_y(t, t0=0.5):
    """(36): 0.5 sin(2 pi t) [m], from the same onset."""
    return 0.0 if t < t0 else 0.5 * math.sin(2 * math.pi * t)


def simulate(plant_model, design, ftc, faults=True, spec=SPEC):
    s_tab, k_tab = dlc_curvature()
    V = plant_model.V

    def rho(t):
        return float(np.interp(V * t, s_tab, k_tab))

    obs = LaneKeepingObserver(design, DT)
    ctrl = LaneKeepingController(spec, "test", ("steer",), Y_NAMES, ftc=ftc)
    ctrl.bind(DT)
    ctrl.check_references([obs])
    ctrl.reset()
    x = np.zeros(4)
    nsub, N = int(round(DT / H)), int(round(T_END / DT))
    keys = ("t", "ycg", "fpsi", "fy", "fpsi_hat", "fy_hat", "u", "u_ftc", "res_psi", "res_y")
    log = {k: np.zeros(N + 1) for k in keys}
    u = np.zeros(1)
    y = np.zeros(5)
    for k in range(N + 1):
        t = k * DT
        fp, fv = (f_psi(t), f_y(t)) if faults else (0.0, 0.0)
        y[:4] = x
        y[2] += fp
        y[3] += fv
        y[4] = rho(t)
        est = obs.reset(t, y) if k == 0 else obs.update(t, u, y)
        ctrl.command(t, y, {obs.name: est}, u)
        row = (t, x[3] - plant_model.ls * x[2], fp, fv, est.faults["f_psiL"], est.faults["f_yL"],
               u[0], ctrl.u_ftc, est.residuals["f_psiL"], est.residuals["f_yL"])
        for key, v in zip(keys, row):
            log[key][k] = v
        if k == N:
            break
        st = u[0]
        for i in range(nsub):
            tt = t + i * H
            r0, r1, r2 = rho(tt), rho(tt + H / 2), rho(tt + H)
            k1 = plant_model.rhs(x, st, r0)
            k2 = plant_model.rhs(x + H / 2 * k1, st, r1)
            k3 = plant_model.rhs(x + H / 2 * k2, st, r1)
            k4 = plant_model.rhs(x + H * k3, st, r2)
            x = x + H / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return log


def nrmse(est, true, mask):
    """RMSE over the range (max - min) of the true fault."""
    e = est[mask] - true[mask]
    return float(np.sqrt(np.mean(e**2)) / (true[mask].max() - true[mask].min()))


@pytest.fixture(scope="module")
def model():
    return paper_lane_keeping_model()


@pytest.fixture(scope="module")
def design(model):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return design_lane_keeping_observer(model)


@pytest.fixture(scope="module")
def runs(model, design):
    return {"healthy": simulate(model, design, ftc=False, faults=False),
            "pid": simulate(model, design, ftc=False),
            "ftc": simulate(model, design, ftc=True)}


# --- design model -----------------------------------------------------------------------------

def test_ts_model_matches_table_i(model):
    m, V, J, lf, lr = 1500.0, 20.0, 2208.0, 1.0065, 1.4625
    cf, cr = 60712.7, 60088.0
    A = model.A[0]
    assert A[0, 0] == pytest.approx(-2 * (cf + cr) / (m * V))  # -8.053
    assert A[1, 1] == pytest.approx(-2 * (lf**2 * cf + lr**2 * cr) / (J * V))  # -8.606
    assert A[1, 0] == pytest.approx(2 * (lr * cr - lf * cf) / J)  # 24.25
    assert model.B[1][1, 0] == pytest.approx(2 * lf * 4814.0 / J)
    np.testing.assert_array_equal(model.A[0][2:], [[0, 1, 0, 0], [20, 5, 20, 0]])
    np.testing.assert_array_equal(model.B[0][2:, 1], [-20, -100])
    np.testing.assert_array_equal(model.C, np.eye(4))
    # integrators: double eigenvalue 0 in both rules (the reason (34) is infeasible)
    for j in range(2):
        assert np.sort(np.abs(np.linalg.eigvals(model.A[j])))[:2] == pytest.approx([0, 0], abs=1e-12)


def test_memberships_and_tyre_curve(model):
    for a in np.linspace(0, 1, 21):
        h = model.memberships(a)
        assert sum(h) == pytest.approx(1.0) and min(h) >= 0
    assert model.memberships(0.0)[0] == pytest.approx(0.839, abs=1e-3)
    # the generalised-bell reading of (12) gives a saturating tyre: peak ~2.9 kN near 0.15 rad
    alphas = np.linspace(0.0, 0.4, 401)
    F = np.array([model.tyre_forces(a, 0.0)[0] for a in alphas])
    assert F.max() == pytest.approx(2893, rel=0.01)
    assert 0.10 < alphas[F.argmax()] < 0.18


def test_model_input_errors():
    with pytest.raises(ConfigError, match="vehicle"):
        paper_lane_keeping_model(vehicle="seed999")
    with pytest.raises(ConfigError, match="outputs"):
        paper_lane_keeping_model(outputs=("beta", "yaw_rate", "psi_L"))
    with pytest.raises(ConfigError, match="speed"):
        paper_lane_keeping_model(speed=-1.0)
    with pytest.raises(ConfigError, match="c_yf"):
        paper_lane_keeping_model(c_yf=(1.0, -2.0))


def test_design_model_comes_from_the_plant(model):
    """No second copy of Table I / the TS parameters: the plant's design model is used."""
    from mjfault.design_models.lane_keeping import design_model_lane_keeping
    from mjfault.design_models.vehicle import TS_A, TS_CYF, VEHICLES

    pm = design_model_lane_keeping()
    np.testing.assert_array_equal(model.A, pm.A_rules)
    np.testing.assert_array_equal(model.B[:, :, 0:1], pm.B_rules)
    np.testing.assert_array_equal(model.B[0][:, 1], pm.Bd[:, 1])
    np.testing.assert_array_equal(model.Bd[:, 0], pm.Bd[:, 0])
    assert (model.m, model.J, model.lf) == (VEHICLES["seed001"].mass, VEHICLES["seed001"].yaw_inertia,
                                            VEHICLES["seed001"].a)
    assert model.a == TS_A and model.cyf == TS_CYF and model.V == VEHICLES["seed001"].speed


# --- LMI design -------------------------------------------------------------------------------

def test_paper_lmi_is_infeasible(model):
    """(34) without discount: eig(A_j) = 0 are eigenvalues of E-bar^-1 S_j for every gain."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for x_channel in ("plant", "exogenous"):
            with pytest.raises(InfeasibleDesign, match="eig"):
                design_lane_keeping_observer(model, discount=0.0, x_channel=x_channel)


def test_design_rechecked(model, design):
    c = design.certificate
    assert design.solver_status == "optimal"
    assert design.margin > 0  # imposed lmi_eps = 1e-2, rechecked with numpy
    assert all(check.passed for check in design.checks.values())
    assert all(v < 1e-8 for v in design.residuals.values()), design.residuals
    assert [r.stage for r in design.solves] == ["(34), discount 1.0"]  # one solve, no fallback
    assert design.solves[0].fallback is None
    # discounted attenuation levels (discount 1/s): lambda is the optimal value (measured
    # 920.5, 915.9 before the margins of issue 9); gamma is not what the objective
    # minimises first, so only its bound is asserted (measured 0.0717 /N)
    assert c["lambda"] == pytest.approx(920.5, rel=0.03)
    assert 0 < c["gamma"] <= 0.08
    # output-error poles: -R^-1 left of -r_inv_min = -1
    assert c["eig_R_inv_real"].min() >= 1.0 - 1e-6
    # structural fact: eig(S~_j) = eig(A_j) U eig(-R^-1)
    Rinv = np.linalg.inv(design.gains["R"])
    for j in range(2):
        want = np.sort_complex(np.r_[np.linalg.eigvals(model.A[j]), np.linalg.eigvals(-Rinv)])
        got = np.sort_complex(c["eig_Stilde_real"][j] + 1j * c["eig_Stilde_imag"][j])
        np.testing.assert_allclose(got, want, atol=1e-6 * max(1, np.abs(want).max()))


def test_lambda_decreases_with_discount(model):
    """The paper's lambda = 4.23 is only reached for a large discount (measured:
    lambda(1) = 920.5, lambda(2) = 153.2, lambda(5) = 27.4, lambda(15) = 6.34)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        lam = [design_lane_keeping_observer(model, discount=a).certificate["lambda"]
               for a in (2.0, 5.0, 15.0)]
    assert lam[0] > lam[1] > lam[2] > 4.23
    assert lam == pytest.approx([153.2, 27.4, 6.34], rel=0.05)


def test_fault_cancellation_any_theta_r(model):
    """(28): S_j (I - L C-bar) = diag(A_j, 0) for every Theta, R."""
    rng = np.random.default_rng(1)
    dm = descriptor_matrices(model, rng.normal(size=(4, 4)), rng.normal(size=(4, 4)) + 3 * np.eye(4))
    for j in range(2):
        lhs = dm.S[j] @ (np.eye(8) - dm.L @ dm.Cbar)
        np.testing.assert_allclose(lhs[:4, :4], model.A[j])
        assert np.abs(lhs[4:]).max() == 0 and np.abs(lhs[:, 4:]).max() == 0
    np.testing.assert_allclose(dm.Ebar @ dm.Ebar_inv, np.eye(8), atol=1e-10)


def test_design_input_errors(model):
    with pytest.raises(ConfigError, match="x_channel"):
        design_lane_keeping_observer(model, x_channel="nope")
    with pytest.raises(ConfigError, match="discount"):
        design_lane_keeping_observer(model, discount=-1.0)
    with pytest.raises(ConfigError, match="LaneKeepingModel"):
        design_lane_keeping_observer({"A": 1})


# --- observer and controller ------------------------------------------------------------------

def test_observer_contract(design):
    obs = LaneKeepingObserver(design, DT)
    est = obs.reset(0.0, np.array([0.01, 0.02, 0.03, 0.4, 0.0]))
    np.testing.assert_allclose(est.xhat, [0.01, 0.02, 0.03, 0.4])
    assert est.faults == {"f_psiL": 0.0, "f_yL": 0.0}
    assert set(est.residuals) == {"output", "sensor", "f_psiL", "f_yL"}
    with pytest.raises(ConfigError, match="shape"):
        obs.update(DT, np.zeros(1), np.zeros(4))
    with pytest.raises(ConfigError, match="schedule"):
        LaneKeepingObserver(design, DT, schedule="true")
    with pytest.raises(ConfigError, match="fault_names"):
        LaneKeepingObserver(design, DT, fault_names=("a",))


def test_controller_errors_and_switch():
    with pytest.raises(ConfigError, match="unknown key"):
        LaneKeepingController({**SPEC, "gain": 1}, "s", ("steer",), Y_NAMES)
    with pytest.raises(ConfigError, match="estimates"):
        LaneKeepingController({k: v for k, v in SPEC.items() if k != "estimates"}, "s",
                              ("steer",), Y_NAMES, ftc=True)
    with pytest.raises(ConfigError, match="ftc"):
        LaneKeepingController(SPEC, "s", ("steer",), Y_NAMES, ftc="maybe")
    c = LaneKeepingController(SPEC, "s", ("steer",), Y_NAMES, ftc=True)
    with pytest.raises(ConfigError, match="no such fault"):
        c.check_references([])


def test_ftc_halves_the_lateral_deviation(runs):
    """Issue target: max |lateral deviation| with FTC <= 1/2 of without.
    Measured (CG deviation from the centreline): healthy 0.393 m, PID under the
    faults 1.517 m, FTC 0.394 m (ratio 0.26)."""
    dev = {k: float(np.abs(v["ycg"]).max()) for k, v in runs.items()}
    assert dev["ftc"] <= 0.35 * dev["pid"], dev
    assert dev["pid"] == pytest.approx(1.517, rel=0.05)
    assert dev["ftc"] == pytest.approx(dev["healthy"], rel=0.02)
    assert np.abs(runs["pid"]["u_ftc"]).max() == 0.0
    assert np.abs(runs["ftc"]["u_ftc"]).max() > 0.05


def test_fault_estimates_track(runs):
    """NRMSE over t > 1 s (normalised by the fault's range). Measured on the TS
    plant: f_psiL 2.2e-4, f_yL 3.5e-3 (zero-order-hold blending of the two rules)."""
    L = runs["ftc"]
    mask = L["t"] > 1.0
    assert nrmse(L["fpsi_hat"], L["fpsi"], mask) < 1e-3
    assert nrmse(L["fy_hat"], L["fy"], mask) < 1e-2
    # healthy run: fault estimates stay at the discretisation level
    H0 = runs["healthy"]
    assert np.abs(H0["fpsi_hat"]).max() < 1e-3 and np.abs(H0["fy_hat"]).max() < 2e-2


def test_stiffness_mismatch_drifts(model, design):
    """Robustness beyond the paper: plant stiffnesses 20 % below the design model.
    The observer's state estimate is an open-loop TS model (structural), so the
    f_yL estimate drifts with the integrated model error. Measured: NRMSE f_psiL
    0.011, f_yL 0.143; deviation PID 1.675 m, FTC 0.536 m (ratio 0.32)."""
    plant = paper_lane_keeping_model(c_yf=(0.8 * 60712.7, 0.8 * 4814.0),
                                     c_yr=(0.8 * 60088.0, 0.8 * 3425.0))
    pid = simulate(plant, design, ftc=False)
    ftc = simulate(plant, design, ftc=True)
    mask = ftc["t"] > 1.0
    assert np.abs(ftc["ycg"]).max() <= 0.5 * np.abs(pid["ycg"]).max()
    assert nrmse(ftc["fy_hat"], ftc["fy"], mask) == pytest.approx(0.143, rel=0.15)
    assert nrmse(ftc["fpsi_hat"], ftc["fpsi"], mask) < 0.02
