"""Seed 004 runtime observers: one-step values, the paper scenario, allocation and cost.

The nominal plant is integrated here by a small RK4 loop of the design model
(eq. 28-29), independent of the project's runner.
"""

import math
import time
import tracemalloc
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from mjfault.errors import ConfigError
from mjfault.observers.descriptor_smo import DescriptorSMO, FlexibleLinkObserver
from mjfault.observers.kalman import AugmentedKalmanFilter
from mjfault.observers.super_twisting import SuperTwistingObserver
from mjfault.design_models.flexible_link import J_L, design_model
from mjfault.plants.flexible_link import S_L
from mjfault.synthesis import design_descriptor_smo

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

DT, H = 1e-3, 1e-4
NOISE = 1e-3  # std of the Gaussian measurement noise on every output [rad, rad/s]
X0 = np.array([3.0, 2.75, 0.75, 1.5])


def fa_paper(t):
    if t <= 10:
        return 0.5 * math.sin(10 * t)
    if t <= 16.3:
        return -0.25 + 2 * math.sin(t - 10)
    return 0.0


def fs_paper(t):
    return 0.1 * math.sin(20 * t) + (math.sin(5 * (t - 5)) if t > 5 else 0.0)


def u_motor(t):
    """Not given in the paper; gives |theta_m| <= 3, |omega_m| <= 11, |theta_l| <= 1.5, |omega_l| <= 3.7."""
    return 0.6 * math.sin(t) + 0.4 * math.sin(2.7 * t)


def run(model, obs, T=20.0, faults=True, link_friction=S_L, seed=0):
    A, B, E, G, C, D = model.A, model.B, model.E[:, 0], model.Gamma[:, 0], model.C, model.D[:, 0]
    rng = np.random.default_rng(seed)
    n = int(round(T / DT))
    nsub = int(round(DT / H))

    def f(x, u, fa):
        xi = -(link_friction / J_L) * x[3]
        return A @ x + B[:, 0] * u + B[:, 1] * math.sin(x[2]) + E * fa + G * xi

    x = X0.copy()
    t = np.arange(n + 1) * DT
    out = {k: np.zeros(n + 1) for k in ("fa", "fs", "fa_hat", "fs_hat", "res_fa", "res_fs")}

    def meas(tk, x):
        fs = fs_paper(tk) if faults else 0.0
        return C @ x + D * fs + NOISE * rng.standard_normal(3), fs

    y, fs = meas(0.0, x)
    uvec = np.array([u_motor(0.0), 0.0])  # [motor voltage, fault_input pseudo input]
    e = obs.reset(0.0, y, uvec)
    for k in range(n + 1):
        fa = fa_paper(t[k]) if faults else 0.0
        out["fa"][k], out["fs"][k] = fa, fs
        out["fa_hat"][k], out["fs_hat"][k] = e.faults["fa"], e.faults["fs"]
        out["res_fa"][k], out["res_fs"][k] = e.residuals["fa"], e.residuals["fs"]
        if k == n:
            break
        uvec[0] = u_motor(t[k])
        for _ in range(nsub):
            k1 = f(x, uvec[0], fa)
            k2 = f(x + H / 2 * k1, uvec[0], fa)
            k3 = f(x + H / 2 * k2, uvec[0], fa)
            k4 = f(x + H * k3, uvec[0], fa)
            x = x + H / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        y, fs = meas(t[k + 1], x)
        e = obs.update(t[k + 1], uvec, y)
    out["t"] = t
    return out


def nrmse(r, name, t0=1.0):
    m = r["t"] >= t0
    true, est = r[name][m], r[name + "_hat"][m]
    return float(np.sqrt(np.mean((est - true) ** 2)) / (true.max() - true.min()))


@pytest.fixture(scope="module")
def paper_design():
    return design_descriptor_smo(design_model("paper"))


# ---------------------------------------------------------------- one-step values
def test_sto_one_step_by_hand():
    sto = SuperTwistingObserver([[0.5]], [[1.0, 2.0, 0.0]], [[0.0, 3.0]], [[2.0]], [[1.0]],
                                dt=0.01, k1_0=4.0, lam=1.5)
    sto.reset(0.3)
    x2 = np.array([0.1, -0.2, 0.4])
    phi = np.array([1.0, 0.25])
    fa = sto.step(0.2, x2, phi)
    e1 = 0.1
    nu2 = -4.0 * math.sqrt(e1)
    dx1 = 0.5 * 0.3 + (0.1 - 0.4) + 3.0 * 0.25 + nu2
    assert sto.x1 == pytest.approx(0.3 + 0.01 * dx1, abs=1e-15)
    assert sto.v == pytest.approx(-0.01 * 1.5 * 4.0, abs=1e-15)
    assert fa == pytest.approx(sto.v / 2.0, abs=1e-15)  # (25): E1^-1 times the integral term
    assert sto.k1 == pytest.approx(4.0 + 0.01 * 0.5)  # |e1| > eps1: k1 grows at omega1
    sto.reset(0.2)
    sto.step(0.2 + 1e-6, x2, phi)  # |e1| < eps1: k1 decreases
    assert sto.k1 == pytest.approx(4.0 - 0.01 * 0.5)


def test_descriptor_smo_one_step_against_ode(paper_design):
    d = paper_design
    smo = DescriptorSMO(d, dt=1e-3, beta0=0.3, eps=1e-4, alpha=1000.0)
    y0 = np.array([0.4, -1.0, 0.5])
    y1 = np.array([0.41, -0.9, 0.45])
    smo.reset(y0)
    ds, g = d.ds, d.gains
    yt = d.ts.H @ y0
    x2 = smo.x2hat.copy()
    np.testing.assert_allclose(smo.xbar, 0, atol=1e-14)  # xbar(0) = 0 as the paper's xhat(0)
    s = g["N"] @ (ds.Cbar @ smo.xbar - yt[1:])
    np.testing.assert_allclose(smo.s, s, atol=1e-14)
    nu1 = -0.3 * np.sign(s)
    u = 0.7
    xo = d.ts.Tinv @ np.r_[yt[0] / d.ts.C11[0, 0], x2]
    phi = np.array([u, math.sin(xo[2])])
    z0 = smo.z.copy()

    def rhs(_t, z):  # eq. (10) solved for z', inputs held
        xbar = z + ds.Sinv @ ds.L1 @ yt[1:]
        r = ((ds.A4bar - g["L2"] @ ds.Cbar) @ z - ds.G @ yt[1:] + ds.B1bar @ yt[:1]
             + ds.B2bar @ phi + g["k"][0] * ds.B2bar @ g["M"] @ (yt[1:] - ds.Cbar @ xbar)
             + ds.Gammabar @ nu1)
        return ds.Sinv @ r

    ref = solve_ivp(rhs, (0, 1e-3), z0, rtol=1e-12, atol=1e-14, method="DOP853").y[:, -1]
    smo.step(u, y1)
    np.testing.assert_allclose(smo.z, ref, atol=1e-11)
    np.testing.assert_allclose(smo.xbar, ref + ds.Sinv @ ds.L1 @ (d.ts.H @ y1)[1:], atol=1e-11)
    ns = np.linalg.norm(s)
    assert smo.beta == pytest.approx(0.3 + 1e-3 * 1000.0 * ns)  # (14), |s| > eps
    np.testing.assert_allclose(smo.fs, np.linalg.pinv(d.ts.D2) @ smo.D2fs, atol=1e-14)


def test_kalman_one_step_by_hand():
    m = design_model("paper")
    kf = AugmentedKalmanFilter(m, 1e-3, noise_std=1e-2, q_fa=10.0, q_fs=20.0, p0=2.0)
    y0 = np.array([0.1, 0.2, -0.1])
    kf.reset(0.0, y0)
    z0, P0 = kf.z.copy(), kf.P.copy()
    u = np.array([0.5, 0.0])
    y1 = np.array([0.12, 0.1, -0.05])
    kf.update(1e-3, u, y1)
    # independent computation
    n = 4
    Az = np.zeros((6, 6)); Az[:n, :n] = m.A; Az[:n, n] = m.E[:, 0]
    Bz = np.zeros((6, 2)); Bz[:n] = m.B
    M = np.zeros((8, 8)); M[:6, :6] = Az; M[:6, 6:] = Bz
    Ed = expm(M * 1e-3)
    F, Gd = Ed[:6, :6], Ed[:6, 6:]
    zp = F @ z0 + Gd @ np.array([0.5, math.sin(z0[2])])
    J = F.copy(); J[:, 2] += Gd[:, 1] * math.cos(z0[2])
    Q = np.diag([0, 0, 0, 1.0, 10.0, 20.0]) * 1e-3
    Pp = J @ P0 @ J.T + Q
    Hm = np.zeros((3, 6)); Hm[:, :n] = m.C; Hm[:, 5] = m.D[:, 0]
    K = Pp @ Hm.T @ np.linalg.inv(Hm @ Pp @ Hm.T + 1e-4 * np.eye(3))
    z1 = zp + K @ (y1 - Hm @ zp)
    P1 = (np.eye(6) - K @ Hm) @ Pp
    np.testing.assert_allclose(kf.z, z1, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(kf.P, 0.5 * (P1 + P1.T), rtol=1e-9, atol=1e-12)


def test_bad_arguments(paper_design):
    with pytest.raises(ConfigError, match="x1_from"):
        FlexibleLinkObserver(paper_design, 1e-3, x1_from="nope")
    with pytest.raises(ConfigError, match="dt"):
        DescriptorSMO(paper_design, dt=0.0)
    with pytest.raises(ConfigError, match="noise_std"):
        AugmentedKalmanFilter(design_model("paper"), 1e-3, noise_std=-1.0)


# ------------------------------------------------------------ the paper's scenario
def test_paper_scenario_nominal(paper_design):
    """Seed 004 section 4 on the design model (measured: NRMSE fa 0.033, fs 0.547).

    fs misses the 0.10 target: the perturbation xi cannot be separated from
    fs (zero of (fa, xi, fs) -> y at +6.87; the EKF below shows the same) and
    the sliding dynamics of the matched fs channel are slow (~ -0.5).
    """
    obs = FlexibleLinkObserver(paper_design, DT)
    r = run(design_model("paper"), obs)
    assert nrmse(r, "fa") <= 0.05
    assert nrmse(r, "fs") <= 0.65
    assert nrmse(r, "fs") >= 0.40  # documented shortfall, not silently improved


def test_kalman_baseline_shows_xi_limits_fs():
    """Measured on 10 s: EKF NRMSE fs 0.113 with the link friction, 0.053 without it (20 s: 0.167, 0.065)."""
    m = design_model("paper")
    with_xi = run(m, AugmentedKalmanFilter(m, DT, noise_std=NOISE, q_fa=1e2, q_fs=1e2), T=10.0)
    no_xi = run(m, AugmentedKalmanFilter(m, DT, noise_std=NOISE, q_fa=1e2, q_fs=1e2), T=10.0,
                link_friction=0.0)
    assert nrmse(no_xi, "fs") <= 0.10
    assert nrmse(with_xi, "fs") >= 1.5 * nrmse(no_xi, "fs")
    print("EKF 10 s NRMSE fs with/without xi:", nrmse(with_xi, "fs"), nrmse(no_xi, "fs"),
          "fa:", nrmse(with_xi, "fa"))


# ------------------------------------------------------------ allocation and cost
@pytest.mark.parametrize("which", ["smo_sto", "ekf"])
def test_no_allocation_growth_and_cost(paper_design, which):
    m = design_model("paper")
    obs = (FlexibleLinkObserver(paper_design, DT) if which == "smo_sto"
           else AugmentedKalmanFilter(m, DT, noise_std=NOISE))
    rng = np.random.default_rng(1)
    ys = 0.1 * rng.standard_normal((4000, 3))
    u = np.array([0.3, 0.0])
    obs.reset(0.0, ys[0], u)
    t0 = time.perf_counter()
    for k in range(1, 2000):
        obs.update(k * DT, u, ys[k])
    cost_plain = (time.perf_counter() - t0) / 1999
    obs.reset(0.0, ys[0], u)
    for k in range(1, 500):
        obs.update(k * DT, u, ys[k])
    tracemalloc.start()
    s0 = tracemalloc.take_snapshot()
    t0 = time.perf_counter()
    for k in range(500, 4000):
        obs.update(k * DT, u, ys[k])
    cost = (time.perf_counter() - t0) / 3500
    s1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    growth = sum(st.size_diff for st in s1.compare_to(s0, "filename"))
    print(f"{which}: {cost_plain * 1e6:.1f} us/update ({cost * 1e6:.1f} under tracemalloc),"
          f" growth {growth} B")
    assert growth < 4096
