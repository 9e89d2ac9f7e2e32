"""Seed 000 (hydraulic slider): SMO (section 3) and UIO (section 4) designs and runtime observers.

The design model is a local fixture with the paper's section-6 numbers (the plant
module's ``design_model()`` is wired in by the lead). The evidence is a standalone
nominal simulation: plain RK4 of the linear model (8)-(9) with a PI position loop,
the faults of eqs. (88), (89) and f_v of section 6.3.1, y_r = 1.5 sin(0.975 t) + 1.5.
"""

import dataclasses
import time
import warnings

import numpy as np
import pytest

from mjfault.design_models.hydraulic_slider import design_model
from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.observers.hydraulic_smo import HydraulicSMO
from mjfault.observers.hydraulic_uio import HydraulicUIO
from mjfault.synthesis import check_printed_smo, design_hydraulic_smo, design_hydraulic_uio

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

# --- section 6.1 / 6.2.1 / 6.3.1 as printed ---
PHI = np.array([[0.0, 1.0], [-554.57, -1464.2857]])
THETA = np.array([[0.0], [1.857e-4]])
PSI = np.array([[0.25e-4], [-1.42861e-4]])
Y2 = np.eye(2)  # position and velocity sensors (the UIO's P is 4x4: n = 2, s = 2)
# Actuator-fault distribution: Psi of eq. (8) is [0; -1/M_p]; the printed 0.25e-4 is
# read as garbled (it would make f_a drive the position derivative directly).
F_ACT = np.array([[0.0], [-1.42861e-4]])
# The same channel with f_a in m/s^2 (F = [0; -1]): with F_ACT and eq. (88) the fault
# moves the acceleration by <= 1.8e-6 m/s^2, below the RK4 truncation error of the
# plant at 1e-4 s (see test_paper_fault_scale_below_rk4_floor).
F_ACC = np.array([[0.0], [-1.0]])
# The 3-state observer model of section 6.2.1 (Phi_z, Theta_z, F_z); its output matrix
# is implied by T_Y's last two rows: y = [chi1 + chi3, chi2].
PHI3 = np.zeros((3, 3))
PHI3[:2, :2] = PHI
THETA3 = np.array([[0.0], [1.857e-4], [0.0]])
F3 = np.array([[0.25e-4], [-1.42861e-4], [0.001]])
Y3 = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
TY_PRINTED = np.array([[-0.707, -0.707, -0.707], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
PRINTED_SMO = dict(U11=np.array([[4.145e-3]]), U12=np.array([[-5.09e-11, -5.308e-4]]),
                   U0=np.array([[1.589e-1, -1.609e-13], [-1.609e-13, 1.202e-3]]),
                   Phi0=np.array([[-5.3735, -7.60078e-10], [-5.62e-8, -7.5075e2]]))
PRINTED_P = np.array([[7.8101, 0.0057, 8.0832, -0.0546], [0.0057, 0.0982, -0.0243, 0.0247],
                      [8.0832, -0.0243, 8.3963, -0.0524], [-0.0546, 0.0247, -0.0524, 0.0363]])
PRINTED_Q = np.array([[51.9785, -99.8584], [0.3824, -1.1467], [80.7266, -5.8503],
                      [76.1973, 108.0462]])
PRINTED_L = np.array([[225.1138, -111.2963], [-725.6963, -877.7046], [-192.6286, 120.0004],
                      [2654.0404, 3580.4874]])



def model(Phi, Theta, F=None, Y=None, Psi=None, S=None):
    """Seed 000's design model with other matrices (the syntheses take a design model)."""
    m = design_model("pressure")
    n = Phi.shape[0]
    return dataclasses.replace(m, Phi=Phi, Theta=Theta, F=F if F is not None else np.zeros((n, 1)),
                               Psi=Psi if Psi is not None else np.zeros((n, 1)), Y=Y,
                               S=S if S is not None else np.eye(Y.shape[0]))


DT = 1e-3  # control / observer step
H_PLANT = 1e-4  # RK4 step of the nominal plant
KP, KI = 2.4e8, 4.8e8  # PI on position (ours; the paper gives no PID gains)


def f_a(t):
    """Eq. (88)."""
    if 2.5 <= t <= 3.0:
        return 0.05 * t - 11 / 80
    if 3.0 < t <= 3.5:
        return -0.05 * t + 7 / 40
    return 0.0


def f_p(t):
    """Eq. (89) as printed (0 after 13.05 s, which the paper leaves open)."""
    if t < 5.65:
        return 0.0
    if t <= 6.71015:
        return 0.05 * np.sin(7.5 * t) + 0.50025
    if t <= 11.79:
        return 0.53
    if t <= 12.35:
        return 0.918 * t - 10.6373
    if t <= 12.7:
        return 22.3125 - 1.75 * t
    if t <= 13.05:
        return 0.9 * t - 11.3425
    return 0.0


def f_v(t):
    """f_v of section 6.3.1 as printed (0.5 from 10.25 s on)."""
    if t < 9.85:
        return 0.0
    if t <= 10.0:
        return 2.5 * t - 197 / 8
    if t <= 10.25:
        return 165 / 8 - 2 * t
    return 0.5


def simulate(smo, uio, duration=15.0, fa=None, fp=None, fv=None, smo_y=None, F=F_ACT,
             exact=False):
    """RK4 of chi' = Phi chi + Theta u + F fa, y = chi + [fp; fv]; PI on the measured position.

    Returns t, true faults, estimates and residuals per control step, and the mean
    update cost of each observer (s).
    """
    fa = fa or (lambda t: 0.0)
    fp = fp or (lambda t: 0.0)
    fv = fv or (lambda t: 0.0)
    N = int(round(duration / DT))
    ns = int(round(DT / H_PLANT))
    x = np.zeros(2)
    integ = 0.0
    out = {k: np.zeros(N + 1) for k in ("t", "fa", "fp", "fv", "fa_hat", "fp_hat", "fv_hat",
                                        "r_smo", "r_uio_sensor", "r_uio_output", "e_track")}
    y = x + np.array([fp(0.0), fv(0.0)])
    ysmo = smo_y(x, y) if smo_y else y
    es = smo.reset(0.0, ysmo)
    eu = uio.reset(0.0, y)
    u = np.zeros(1)
    c_smo = c_uio = 0.0

    def rhs(xx, uu, ff):
        return PHI @ xx + THETA[:, 0] * uu + F[:, 0] * ff

    if exact:  # exact ZOH of u over H_PLANT (fa sampled at the step start)
        from mjfault.linear import discretize

        Ax, Bx = discretize(PHI, H_PLANT, zoh=np.hstack([THETA, F]))[:2]

    for k in range(N + 1):
        t = k * DT
        if k > 0:
            for j in range(ns):  # plant over [t_{k-1}, t_k] with u held, fa sampled per RK4 stage
                tj = t - DT + j * H_PLANT
                if exact:
                    x = Ax @ x + Bx @ np.array([u[0], fa(tj + H_PLANT / 2)])
                    continue
                f0, fm, f1 = fa(tj), fa(tj + H_PLANT / 2), fa(tj + H_PLANT)
                k1 = rhs(x, u[0], f0)
                k2 = rhs(x + H_PLANT / 2 * k1, u[0], fm)
                k3 = rhs(x + H_PLANT / 2 * k2, u[0], fm)
                k4 = rhs(x + H_PLANT * k3, u[0], f1)
                x = x + H_PLANT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            y = x + np.array([fp(t), fv(t)])
            ysmo = smo_y(x, y) if smo_y else y
            t0 = time.perf_counter()
            es = smo.update(t, u, ysmo)
            t1 = time.perf_counter()
            eu = uio.update(t, u, y)
            t2 = time.perf_counter()
            c_smo += t1 - t0
            c_uio += t2 - t1
        yr = 1.5 * np.sin(0.975 * t) + 1.5
        err = yr - y[0]
        integ += err * DT
        u = np.array([KP * err + KI * integ])
        for key, val in (("t", t), ("fa", fa(t)), ("fp", fp(t)), ("fv", fv(t)),
                         ("fa_hat", es.faults["fa"]), ("fp_hat", eu.faults["fs_position"]),
                         ("fv_hat", eu.faults["fs_velocity"]), ("r_smo", es.residuals["fa"]),
                         ("r_uio_sensor", eu.residuals["sensor"]),
                         ("r_uio_output", eu.residuals["output"]), ("e_track", yr - x[0])):
            out[key][k] = val
    out["cost_smo"] = c_smo / N
    out["cost_uio"] = c_uio / N
    return out


def nrmse(t, true, est, t0, t1):
    w = (t >= t0) & (t <= t1)
    e = est[w] - true[w]
    return float(np.sqrt(np.mean(e**2)) / (true[w].max() - true[w].min()))


@pytest.fixture(scope="module")
def smo_design():
    return design_hydraulic_smo(model(PHI, THETA, F_ACC, Y2))


@pytest.fixture(scope="module")
def smo_design_paper_f():
    return design_hydraulic_smo(model(PHI, THETA, F_ACT, Y2))


@pytest.fixture(scope="module")
def smo3_design():
    return design_hydraulic_smo(model(PHI3, THETA3, F3, Y3))


@pytest.fixture(scope="module")
def uio_design():
    return design_hydraulic_uio(model(PHI, THETA, Y=Y2, Psi=PSI))


def observers(smo_design, uio_design):
    return HydraulicSMO(smo_design, DT), HydraulicUIO(uio_design, DT)


# ------------------------------------------------------------------ synthesis: SMO


def test_smo_design_rechecked(smo_design, smo3_design):
    for d in (smo_design, smo3_design):
        assert d.solver_status == "optimal"
        assert d.margin >= 0.5e-3  # (26) <= -1e-3 I, rechecked with numpy
        assert d.certificate["Phi0_abscissa"] <= -1.0 + 1e-6  # decay bound
        assert np.abs(np.linalg.eigvals(d.gains["Phi0"])).max() <= 1000.0 * (1 + 1e-6)
        # F_z = [0; F2] (Lemma 1 / eq. 27)
        assert d.residuals["Fz1"] < 1e-9
    # 3-state model of section 6.2.1: the z1 dynamics (Phi11bar) are stable
    assert smo3_design.certificate["Phi11b_abscissa"] < -100.0
    np.testing.assert_allclose(smo3_design.TY[0], [-np.sqrt(0.5), 0, np.sqrt(0.5)], atol=1e-12)
    # U of eq. (29) in chi coordinates is positive definite
    assert np.linalg.eigvalsh(smo3_design.certificate["U"]).min() > 0


def test_smo_lmi38_route_agrees(smo3_design):
    d = design_hydraulic_smo(model(PHI3, THETA3, F3, Y3), eq25="lmi38")
    assert d.certificate["mu38"] < 1e-6
    assert d.residuals["Fz1"] < 1e-6


def test_printed_smo_gains_do_not_meet_the_paper_conditions():
    # printed T_Y is singular: row 1 = -0.707 (row 2 + row 3)
    assert abs(np.linalg.det(TY_PRINTED)) < 1e-12
    with pytest.raises(InfeasibleDesign, match="singular"):
        check_printed_smo(TY_PRINTED, PHI3, F3, **PRINTED_SMO)
    ty = np.array([[-0.707, 0.0, 0.707], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    c = check_printed_smo(ty, PHI3, F3, **PRINTED_SMO)
    # (25) violated by 57 % of ||U11|| ||F||; the printed U11, U12 still give a stable
    # Phi11bar (-50.2) and the printed Phi0 is stable (-5.37, -750.75)
    assert c["eq25"] == pytest.approx(0.569, abs=0.005)
    assert c["Phi11b_abscissa"] == pytest.approx(-50.22, abs=0.05)
    assert c["Phi0_abscissa"] == pytest.approx(-5.3735, abs=1e-3)
    # the printed U has U33 = -750.75 (Phi0's entry): not positive definite
    U = np.array([[4.145e-3, -5.091e-11, -5.308e-4], [-5.091e-11, 1.58945e-1, 6.3584e-10],
                  [-5.308e-4, 6.3584e-10, -7.5075e2]])
    assert np.linalg.eigvalsh(U).min() < 0


def test_smo_refuses_bad_input():
    with pytest.raises(InfeasibleDesign, match="rank"):
        design_hydraulic_smo(model(PHI, THETA, F_ACT, np.array([[1.0, 0.0]])))  # position only: YF = 0
    with pytest.raises(ConfigError, match="eq25"):
        design_hydraulic_smo(model(PHI, THETA, F_ACT, Y2), eq25="nope")
    with pytest.raises(ConfigError, match="lipschitz"):
        design_hydraulic_smo(model(PHI, THETA, F_ACT, Y2), lipschitz=-1)


# ------------------------------------------------------------------ synthesis: UIO


def test_uio_design_rechecked(uio_design):
    d = uio_design
    assert d.solver_status == "optimal"
    assert d.certificate["margin70"] > -1e-6 and d.certificate["margin71"] > -1e-6
    eig = np.sort(d.certificate["eig_Ae"].real)
    # structural: eig(Phi) = -1463.9, -0.379 stay eigenvalues of G Phibar - K Ybar
    phi_eig = np.sort(np.linalg.eigvals(PHI).real)
    for lam in phi_eig:
        assert np.min(np.abs(eig - lam)) < 1e-6 * max(1.0, abs(lam))
    assert np.all(np.abs(d.certificate["eig_Ae"] - d.certificate["alpha_s"]) <= d.certificate["rho_s"])
    assert d.residuals["GSbar"] == 0.0 and d.residuals["GE_plus_HY"] < 1e-12


def test_uio_structural_eigenvalues_hold_for_the_printed_gain():
    from mjfault.synthesis.hydraulic_uio import augmented_descriptor

    _, Phibar, _, _, _, Ybar = augmented_descriptor(PHI, THETA, PSI, Y2)
    G = np.block([[np.eye(2), np.zeros((2, 2))], [-Y2, np.zeros((2, 2))]])
    for Lg in (PRINTED_L, np.linalg.solve(PRINTED_P, PRINTED_Q)):
        eig = np.sort(np.linalg.eigvals(G @ Phibar - Lg @ Ybar).real)
        assert np.min(np.abs(eig + 0.37883)) < 1e-4 and np.min(np.abs(eig + 1463.9)) < 0.1
    # printed L ~ P^-1 Q in its first column (1 %), not in its second
    K = np.linalg.solve(PRINTED_P, PRINTED_Q)
    np.testing.assert_allclose(K[:, 0], PRINTED_L[:, 0], rtol=0.012)
    assert np.abs(K[:, 1] - PRINTED_L[:, 1]).max() > 1000


@pytest.mark.parametrize("kw", [dict(alpha_s=0.1, rho_s=0.1), dict(alpha_s=-0.1, rho_s=0.1),
                                dict(f_columns=None)])
def test_uio_paper_settings_infeasible(kw):
    # the printed disk (alpha = r = 0.1) excludes eig(Phi); delta_s = 5 with the
    # unstructured Lipschitz block would need Phi + Delta stable for all ||Delta|| <= 5
    with pytest.raises(InfeasibleDesign):
        design_hydraulic_uio(model(PHI, THETA, Y=Y2, Psi=PSI), **kw)


def test_uio_refuses_bad_input():
    with pytest.raises(ConfigError, match="S must be"):
        design_hydraulic_uio(model(PHI, THETA, Y=Y2, Psi=PSI, S=np.array([[1.0, 0.0], [0.0, 2.0]])))
    with pytest.raises(ConfigError, match="f_columns"):
        design_hydraulic_uio(model(PHI, THETA, Y=Y2, Psi=PSI), f_columns=(5,))


# ------------------------------------------------------------------ runtime, nominal evidence


@pytest.fixture(scope="module")
def runs(smo_design, uio_design):
    res = {}
    for name, kw in (("healthy", {}), ("actuator", {"fa": f_a}), ("position", {"fp": f_p}),
                     ("velocity", {"fv": f_v})):
        smo, uio = observers(smo_design, uio_design)
        res[name] = simulate(smo, uio, F=F_ACC, **kw)
    return res


def test_actuator_fault_nrmse(runs):
    r = runs["actuator"]
    v = nrmse(r["t"], r["fa"], r["fa_hat"], 2.0, 5.0)
    print(f"fa NRMSE 2-5 s: {v:.4f}")
    assert v <= 0.012  # measured 0.0060 (dt = 1e-3); issue target 0.15


@pytest.mark.parametrize("exact, lo, hi", [(True, 0.0, 0.012), (False, 0.5, 1.0)])
def test_paper_fault_scale_below_rk4_floor(smo_design_paper_f, uio_design, exact, lo, hi):
    # F = Psi-scale (1.43e-4) and eq. (88): the SMO reconstructs f_a on an exactly
    # discretised plant (measured NRMSE 0.0062) but not on the RK4 plant (0.71): there
    # the healthy |fa_hat| already saturates at k / ||F2|| = 1.1 rho_a = 0.055.
    smo = HydraulicSMO(smo_design_paper_f, DT)
    uio = HydraulicUIO(uio_design, DT)
    r = simulate(smo, uio, duration=5.0, fa=f_a, F=F_ACT, exact=exact)
    v = nrmse(r["t"], r["fa"], r["fa_hat"], 2.0, 5.0)
    print(f"paper F, exact={exact}: fa NRMSE 2-5 s: {v:.4f}")
    assert lo <= v <= hi


def test_sensor_fault_nrmse(runs):
    rp, rv = runs["position"], runs["velocity"]
    vp = nrmse(rp["t"], rp["fp"], rp["fp_hat"], 5.0, 15.0)
    vv = nrmse(rv["t"], rv["fv"], rv["fv_hat"], 9.0, 15.0)
    print(f"fp NRMSE 5-15 s: {vp:.4f}; fv NRMSE 9-15 s: {vv:.4f}")
    # measured 3.4e-10 and 4.2e-9: the UIO's xhat is an exact model simulation of the
    # nominal plant (see HydraulicUIO), so f_s = y - Y xhat is exact up to RK4 error
    assert vp <= 1e-6 and vv <= 1e-6


def test_actuator_fault_pollutes_uio_as_the_paper_says(runs):
    # Fig. 6c: the actuator fault shows in the sensor-fault estimates (the UIO's model
    # has no F fa; its state error obeys e' = Phi e + F fa).
    r = runs["actuator"]
    assert np.abs(r["fv_hat"]).max() > 0


def test_healthy_residual_levels(runs):
    r = runs["healthy"]
    q_all = float(np.quantile(r["r_smo"], 0.99))
    w = r["t"] >= 0.5  # after the start-up kick of the PI (u(0) = 3.6e8)
    q_smo = float(np.quantile(r["r_smo"][w], 0.99))
    q_uio = float(np.quantile(r["r_uio_sensor"], 0.99))
    print(f"healthy 99th percentiles: |fa_hat| {q_all:.3e} (all), {q_smo:.3e} (t >= 0.5 s); "
          f"||y - Y xhat|| {q_uio:.3e}")
    # measured 5.5e-5, 5.6e-6 and 3.8e-8: thresholds with <= 1 % false alarms sit far
    # below the fault peaks (0.0125 for f_a, 0.5 for f_p, f_v)
    assert q_all < 0.1 * 0.0125 and q_smo < 1e-3 * 0.0125
    assert q_uio < 1e-6
    # eq. (81) with the UIO's own yhat carries no fault information (decays regardless)
    rp = runs["position"]
    assert rp["r_uio_output"][rp["t"] > 6.0].max() < 1e-2 * rp["r_uio_sensor"][rp["t"] > 6.0].max()


def test_paper_3state_smo_on_the_plant(smo3_design, uio_design):
    # The section-6.2.1 model (F_z3 = 0.001, y1 = chi1 + chi3) run on the plant: the
    # plant has no third-state fault channel, so F2^+ weighs a channel that carries no
    # fault: F2 = T F = [1.03e-3, -1.43e-4] weighs the fault-free position channel 7x
    # more than the velocity one. Measured: peak ratio 0.005, correlation 0.03.
    smo = HydraulicSMO(smo3_design, DT)
    uio = HydraulicUIO(uio_design, DT)
    r = simulate(smo, uio, fa=f_a, duration=5.0, exact=True)
    v = nrmse(r["t"], r["fa"], r["fa_hat"], 2.0, 5.0)
    w = (r["t"] >= 2.0) & (r["t"] <= 5.0)
    ratio = r["fa_hat"][w].max() / r["fa"][w].max()
    print(f"3-state paper model: fa NRMSE 2-5 s: {v:.3f}, peak ratio {ratio:.4f}")
    assert v > 0.15 and ratio < 0.05


def test_observers_reject_bad_arguments(smo_design, uio_design):
    with pytest.raises(ConfigError):
        HydraulicSMO(smo_design, 0.0)
    with pytest.raises(ConfigError):
        HydraulicUIO(uio_design, DT, fault_names=("a",))
    smo = HydraulicSMO(smo_design, DT)
    with pytest.raises(ConfigError):
        smo.reset(0.0, np.zeros(3))
