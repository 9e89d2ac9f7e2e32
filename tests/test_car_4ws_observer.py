"""Seed 002 (four-wheel steering): design model, LMIs (26)-(27), runtime observer (18).

Evidence is a self-contained closed-loop simulation of the paper's model (13): RK4 of
x' = (A + sigma D1) x + (B + sigma D2)(u + f) + G~ d + phi~(x) at dt / 10, control period
dt = 10 ms with zero-order hold, u = u_ff(t) - M xhat (23), the paper's faults of
sections 4.1.1 / 4.1.2 / 4.2 (read in degrees, see the synthesis module) added to the
commanded steering. u_ff is ours (the paper's CarSim driver is not given): a double
lane change as two opposite full sine periods of front steering, 2 deg amplitude,
T = 3 s, starting at 0.5 s and 4.5 s, no rear feed-forward; with the feedback the front
wheel peaks at ~1.5 deg, the paper's Fig. 4a range (-1.5 .. 1.8 deg).

"After the transient": samples at least SETTLE = 0.5 s after t = 0 and after every
fault onset and clearance. NRMSE: RMSE over the whole 10 s run / range of the true fault
(mjfault.metrics' normalisation).
"""

import dataclasses
import math
import warnings

import numpy as np
import pytest

from mjfault.errors import ConfigError
from mjfault.observers.car_4ws import Car4WSObserver
from mjfault.design_models.car_4ws import design_model_4ws
from mjfault.synthesis.car_4ws import (
    MEASURED,
    PAPER_ABAR_DRY,
    PAPER_ABAR_WET,
    PAPER_L1,
    PAPER_L2,
    augmented_4ws,
    compare_with_paper,
    design_4ws_observer,
    observability_rank,
    paper_4ws_model,
)

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

DEG = math.pi / 180.0
DT = 0.01
SUB = 10
T_END = 10.0
SETTLE = 0.5
# issue 4 / the paper's claims
TARGET_YAW_DEG_S = 0.006
TARGET_BETA_DEG = 0.002
TARGET_NRMSE = 0.15

CASES = {
    # name: (speed km/h, mu, fault profile); sections 4.1.1, 4.1.2, 4.2
    "apart-dry": (120.0, 0.85, "apart"),
    "together-dry": (120.0, 0.85, "together"),
    "together-wet": (80.0, 0.5, "together"),
}
EVENTS = {"apart": (1.0, 2.0, 3.0, 5.0), "together": (3.0, 5.0), "healthy": ()}


def faults(t, profile):
    """f_af1 = 0.6 deg on [1, 2] s, f_ar1 = 0.35 deg on [3, 5] s (section 4.1.1);
    f_af2 = f_ar2 = 0.25 deg on [3, 5] s (4.1.2 and 4.2)."""
    tol = 1e-9
    if profile == "apart":
        return (0.6 * DEG if 1 - tol <= t <= 2 + tol else 0.0,
                0.35 * DEG if 3 - tol <= t <= 5 + tol else 0.0)
    if profile == "together":
        v = 0.25 * DEG if 3 - tol <= t <= 5 + tol else 0.0
        return v, v
    return 0.0, 0.0


def u_ff(t, amp=2.0 * DEG, period=3.0):
    if 0.5 <= t < 0.5 + period:
        s = math.sin(2 * math.pi * (t - 0.5) / period)
    elif 4.5 <= t < 4.5 + period:
        s = -math.sin(2 * math.pi * (t - 4.5) / period)
    else:
        s = 0.0
    return np.array([amp * s, 0.0])


def simulate(model, design, profile, *, sigma=None, dt=DT):
    At, Bt = model.true_AB(sigma)
    Gt = model.G_tilde[:, 0]

    def f(t, x, ua):
        return At @ x + Bt @ ua + Gt * model.disturbance(t) + model.phi(x)

    obs = Car4WSObserver(design, dt)
    M = design.gains["M"]
    ident = design.measured == "paper_identity"
    nk = int(round(T_END / dt)) + 1
    t = np.arange(nk) * dt
    X, XH, FH, F, U = (np.zeros((nk, 2)) for _ in range(5))
    x = np.zeros(2)
    fv = np.array(faults(0.0, profile))
    est = obs.reset(0.0, np.r_[x, fv] if ident else x.copy())
    h = dt / SUB
    for k in range(nk):
        fv = np.array(faults(t[k], profile))
        X[k], XH[k], F[k] = x, est.xhat, fv
        FH[k] = est.faults["f_front"], est.faults["f_rear"]
        u = u_ff(t[k]) - M @ est.xhat
        U[k] = u
        if k == nk - 1:
            break
        ua = u + fv
        for j in range(SUB):
            tt = t[k] + j * h
            k1 = f(tt, x, ua)
            k2 = f(tt + h / 2, x + h / 2 * k1, ua)
            k3 = f(tt + h / 2, x + h / 2 * k2, ua)
            k4 = f(tt + h, x + h * k3, ua)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        fn = np.array(faults(t[k + 1], profile))
        est = obs.update(t[k + 1], u, np.r_[x, fn] if ident else x.copy())
    return dict(t=t, x=X, xh=XH, fh=FH, f=F, u=U)


def settled(t, profile):
    ok = t >= SETTLE
    for e in EVENTS[profile]:
        ok &= ~((t >= e - 1e-9) & (t < e + SETTLE))
    return ok


def evaluate(r, profile):
    ok = settled(r["t"], profile)
    er = np.abs(r["x"][:, 0] - r["xh"][:, 0]) / DEG
    eb = np.abs(r["x"][:, 1] - r["xh"][:, 1]) / DEG
    out = dict(yaw_err=float(er[ok].max()), beta_err=float(eb[ok].max()),
               yaw_err_all=float(er.max()), beta_err_all=float(eb.max()))
    for i, nm in enumerate(("front", "rear")):
        e = r["fh"][:, i] - r["f"][:, i]
        rng = float(np.ptp(r["f"][:, i]))
        out["nrmse_" + nm] = float(np.sqrt(np.mean(e * e)) / rng) if rng > 0 else None
    return out


@pytest.fixture(scope="module")
def models():
    return {120.0: paper_4ws_model(120, 0.85), 80.0: paper_4ws_model(80, 0.5)}


@pytest.fixture(scope="module")
def designs(models):
    return {(v, meas): design_4ws_observer(m, measured=meas)
            for v, m in models.items() for meas in MEASURED}


@pytest.fixture(scope="module")
def runs(models, designs):
    out = {}
    for name, (v, _mu, prof) in CASES.items():
        for meas in MEASURED:
            out[(name, meas)] = simulate(models[v], designs[(v, meas)], prof)
    return out


# ---------------------------------------------------------------- design model


def test_design_model_reproduces_printed_matrices(models):
    """c1 = 84 800, c2 = 144 000 N/rad reproduce every printed entry of section 4."""
    for v, printed in ((120.0, PAPER_ABAR_DRY), (80.0, PAPER_ABAR_WET)):
        Abar = augmented_4ws(models[v]).Abar
        np.testing.assert_allclose(Abar, printed, atol=6e-5)
    m = models[120.0]
    assert m.vx == pytest.approx(33.3333, abs=1e-4)
    np.testing.assert_allclose(m.D1, 0.25 * (m.A - np.array([[0, 0], [-1, 0]])))
    np.testing.assert_allclose(m.D2, 0.25 * m.B)
    # F = sigma I: the true model has stiffness (1 + sigma N) k (eq. 4)
    At, Bt = m.true_AB()
    np.testing.assert_allclose(Bt, 1.0625 * m.B)
    # the matrices are the plant module's design model (one source of the vehicle numbers)
    np.testing.assert_array_equal(m.A_bar, design_model_4ws(120 / 3.6).A_bar)
    mu_m = paper_4ws_model(120, 0.5, k1=m.k1 * 0.5 / 0.85, k2=m.k2 * 0.5 / 0.85)
    np.testing.assert_allclose(mu_m.B, m.B * 0.5 / 0.85)


def test_model_config_errors():
    with pytest.raises(ConfigError, match="speed_kmh"):
        paper_4ws_model(-1, 0.85)
    with pytest.raises(ConfigError, match="sigma"):
        paper_4ws_model(120, 0.85, sigma=1.5)
    with pytest.raises(ConfigError, match="unknown parameter"):
        paper_4ws_model(120, 0.85, mass=1000)
    m = paper_4ws_model(120, 0.85)
    with pytest.raises(ConfigError, match="measured"):
        design_4ws_observer(m, measured="faults")
    with pytest.raises(ConfigError, match="alphas"):
        design_4ws_observer(m, alphas=(1, 2))
    with pytest.raises(ConfigError, match="2 - alpha4"):
        design_4ws_observer(m, alphas=(1, 1, 1, 1, 1, 1, 1, 1, 1))
    with pytest.raises(ConfigError, match="FourWheelSteeringDesignModel"):
        design_4ws_observer("car")


def test_lipschitz_constant_of_phi(models):
    """phi~ = [0.1 sin x2, 0.8 sin x2] has epsilon = 0.806, not the printed 0.3."""
    m = models[120.0]
    assert m.lipschitz == pytest.approx(math.hypot(0.1, 0.8))
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(2000):
        x1, x2 = rng.normal(size=2), rng.normal(size=2)
        worst = max(worst, np.linalg.norm(m.phi(x1) - m.phi(x2)) / np.linalg.norm(x1 - x2))
    assert 0.3 < worst <= m.lipschitz + 1e-12


# ---------------------------------------------------------------- structure


def test_augmented_pair_observable_through_yaw_and_side_slip(models):
    """Cbar = [C 0]: rank 4 because det B != 0; with a singular B it would not be."""
    for m in models.values():
        aug = augmented_4ws(m, "yaw_side_slip")
        assert aug.Cbar.shape == (2, 4)
        assert abs(np.linalg.det(m.B)) > 100.0  # 486.9 at 120 km/h, 730.3 at 80 km/h
        assert observability_rank(aug.Abar, aug.Cbar) == 4
        Abad = aug.Abar.copy()
        Abad[:2, 3] = Abad[:2, 2]  # B with two equal columns: f_af - f_ar unobservable
        assert observability_rank(Abad, aug.Cbar) == 3
        assert augmented_4ws(m, "paper_identity").Cbar.shape == (4, 4)


def test_printed_27_is_infeasible_on_the_augmented_system(models):
    """The fault states are uncontrollable modes at 0 of (Abar, Bbar): v = [0, 0, w]
    has v^T Abar = 0 and v^T Bbar = 0, so no Q makes (27) negative along Q^-1 v. The
    design therefore solves (27) on (A, B) (see the synthesis docstring)."""
    m = models[120.0]
    aug = augmented_4ws(m)
    a = (1.0, 1.0, 1.0, 0.25, 3.0, 3.0, 0.25, 1.0, 2.0)  # the design's default alphas
    gamma = 0.01
    c = gamma * (2.0 - a[3] - a[6] - 1.0 / a[8])
    const = (np.eye(4) / a[4] + aug.D1bar @ aug.D1bar.T / a[5]
             + gamma * (1.0 / a[6] + 1.0 / a[7]) * aug.D2bar @ aug.D2bar.T)
    for w in (np.array([1.0, 0.0]), np.array([0.0, 1.0])):
        v = np.r_[0.0, 0.0, w]
        assert np.abs(v @ aug.Abar).max() == 0.0
        assert np.abs(v @ aug.Bbar).max() == 0.0
        # so v^T (Abar Y + Y Abar^T - c Bbar Bbar^T + const) v = v^T const v >= 1/alpha5 > 0 for
        # every Y: [v; 0]^T (27) [v; 0] > 0 (the remaining terms, e.g. 2 G G^T / lambda^2, are
        # positive semidefinite), so (27) in Y = Q^-1 has no solution on the augmented system
        assert v @ const @ v >= 1.0 / a[4]


# ---------------------------------------------------------------- LMIs


@pytest.mark.parametrize("meas", MEASURED)
@pytest.mark.parametrize("v", [120.0, 80.0])
def test_design_certificates(designs, v, meas):
    d = designs[(v, meas)]
    c = d.certificate
    assert d.solver_status == "optimal"
    assert c["margin26"] > 0 and c["margin27"] > 0
    assert d.margin == min(c["margin26"], c["margin27"])
    assert np.linalg.eigvalsh(c["P"]).min() > 0 and np.linalg.eigvalsh(c["Qx"]).min() > 0
    L = d.gains["L"]
    assert L.shape == (4, d.p) and d.p == (2 if meas == "yaw_side_slip" else 4)
    np.testing.assert_allclose(c["P"] @ L, c["X"], rtol=1e-8, atol=1e-8 * np.abs(c["X"]).max())
    # decay rate 40 of (26): every observer eigenvalue at Re <= -40
    assert c["eig_obs"].real.max() <= -40.0 * (1 - 1e-6)
    # the sampled feedback: the fast closed-loop pole of A - B M is -55 .. -80 rad/s
    assert -100.0 < c["eig_ctrl"].real.min() and c["eig_ctrl"].real.max() < -4.0
    np.testing.assert_allclose(d.gains["M"], c["gamma"] * d.gains["Bbar"][:2].T @ c["Qx"])
    assert c["lambda_ctrl"] <= 1.0 and 0 < c["lambda_obs"] < 0.05


def test_gains_next_to_the_papers(models, designs):
    """The printed L1 (57), L2 (58) are for Cbar = I4. Their fault block is 151.72 I /
    119.23 I and their (x, f) block is B / 2 to 0.01 (2.55 vs 2.543); both are
    stabilising. Ours (paper_identity) is faster: measured [-11456, -417, -302, -278]
    vs the paper's [-5162, -2391, -152, -152] at 120 km/h (issue 9's tie term, the least
    tr P, picks the fast end of the flat optimal face; before it [-5888, -1687, -92, -89])."""
    for v, Lp in ((120.0, PAPER_L1), (80.0, PAPER_L2)):
        B = models[v].B
        np.testing.assert_allclose(Lp[:2, 2:], B / 2, atol=0.01)
        cmp = compare_with_paper(designs[(v, "paper_identity")])
        np.testing.assert_array_equal(cmp["L_paper"], Lp)
        ep = np.sort(cmp["eig_paper"].real)
        eo = np.sort(cmp["eig_ours"].real)
        assert ep.max() < 0 and eo.max() < 0
        # ours at least as fast as the paper's, and within the decay-rate certificate
        assert eo.max() <= -40.0 * (1 - 1e-6) and eo.max() <= ep.max(), (eo, ep)


# ---------------------------------------------------------------- runtime


def test_observer_config_errors(designs):
    d = designs[(120.0, "yaw_side_slip")]
    with pytest.raises(ConfigError, match="dt"):
        Car4WSObserver(d, 0.0)
    with pytest.raises(ConfigError, match="input_index"):
        Car4WSObserver(d, DT, input_index=(0,))
    with pytest.raises(ConfigError, match="output_index"):
        Car4WSObserver(d, DT, output_index=(0, 1, 2))
    obs = Car4WSObserver(d, DT)
    with pytest.raises(ConfigError, match="shape"):
        obs.reset(0.0, np.zeros(3))
    with pytest.raises(ConfigError, match="xbar0"):
        obs.reset(0.0, np.zeros(2), xbar0=np.zeros(2))


def test_observer_interface_and_index_maps(designs):
    d = designs[(120.0, "yaw_side_slip")]
    a = Car4WSObserver(d, DT)
    b = Car4WSObserver(d, DT, input_index=(2, 0), output_index=(3, 1))
    assert a.fault_names == ("f_front", "f_rear")
    assert a.residual_names == ("output", "f_front", "f_rear")
    y = np.array([0.01, -0.002])
    ea = a.reset(0.0, y)
    np.testing.assert_array_equal(ea.xhat, y)
    b.reset(0.0, np.array([9.0, -0.002, 9.0, 0.01]))
    rng = np.random.default_rng(2)
    for k in range(1, 50):
        u = rng.normal(size=2) * 0.01
        y = rng.normal(size=2) * 0.01
        ea = a.update(k * DT, u, y)
        eb = b.update(k * DT, np.array([u[1], 7.0, u[0]]), np.array([5.0, y[1], 5.0, y[0]]))
        np.testing.assert_array_equal(ea.xhat, eb.xhat)
        assert ea.faults == eb.faults
    assert set(ea.faults) == {"f_front", "f_rear"}
    assert ea.residuals["f_front"] == abs(ea.faults["f_front"])


# ---------------------------------------------------------------- closed loop


# measured (yaw_side_slip, dt = 10 ms): yaw err / beta err after the transient (deg/s, deg),
# NRMSE front / rear (re-measured with issue 9's design; before it 4.4e-5 / 3.6e-5 / 0.066 /
# 0.055, 4.5e-5 / 3.6e-5 / 0.120 / 0.062, 3.9e-5 / 3.1e-5 / 0.098 / 0.055)
MEASURED_NUMBERS = {
    "apart-dry": (6.0e-6, 3.6e-5, 0.070, 0.063),
    "together-dry": (6.1e-6, 3.6e-5, 0.119, 0.067),
    "together-wet": (1.1e-5, 5.3e-5, 0.096, 0.062),
}


@pytest.mark.parametrize("case", list(CASES))
def test_closed_loop_meets_the_papers_claims(runs, case):
    """Yaw-rate error <= 0.006 deg/s and side-slip error <= 0.002 deg after the
    transients, fault NRMSE <= 0.15, with only yaw rate and side slip measured."""
    prof = CASES[case][2]
    e = evaluate(runs[(case, "yaw_side_slip")], prof)
    yaw, beta, nf, nr = MEASURED_NUMBERS[case]
    # measured value with a 50 % margin, itself far inside the target
    assert e["yaw_err"] <= 1.5 * yaw <= TARGET_YAW_DEG_S, e
    assert e["beta_err"] <= 1.5 * beta <= TARGET_BETA_DEG, e
    # even through the transients the state errors stay below the targets (~5e-4)
    assert e["yaw_err_all"] < TARGET_YAW_DEG_S and e["beta_err_all"] < TARGET_BETA_DEG
    # fault NRMSE: measured + 0.02, and the 0.15
    assert e["nrmse_front"] <= min(nf + 0.02, TARGET_NRMSE), e
    assert e["nrmse_rear"] <= min(nr + 0.02, TARGET_NRMSE), e


def test_fault_estimates_follow_each_episode(runs):
    """Within 0.5 s of each onset the estimate is within 20 % of the fault's size."""
    r = runs[("apart-dry", "yaw_side_slip")]
    t = r["t"]
    for i, (t0, t1, size) in enumerate(((1.0, 2.0, 0.6 * DEG), (3.0, 5.0, 0.35 * DEG))):
        win = (t >= t0 + 0.5) & (t <= t1)
        assert np.abs(r["fh"][win, i] - size).max() < 0.2 * size
        other = 1 - i
        quiet = (t >= t0 + 0.5) & (t <= t1) & (np.abs(r["f"][:, other]) == 0)
        # the other channel stays small (isolation): < 20 % of this fault
        assert np.abs(r["fh"][quiet, other]).max() < 0.2 * size


def test_paper_identity_form_measures_the_faults(runs):
    """With Cbar = I4 the faults are fed in as measurements: the fault NRMSE drops to
    ~0.03 (the lag of a ~ -90 rad/s filter on the measured fault), while the state
    errors grow ~4x (the observer now trusts the fault channel and puts the model error
    into xhat). It is the paper's simulation, not a usable diagnoser."""
    for case, (_v, _mu, prof) in CASES.items():
        ours = evaluate(runs[(case, "yaw_side_slip")], prof)
        paper = evaluate(runs[(case, "paper_identity")], prof)
        assert paper["nrmse_front"] < 0.05 and paper["nrmse_rear"] < 0.05
        assert paper["nrmse_front"] < ours["nrmse_front"]
        assert paper["yaw_err"] > 2.0 * ours["yaw_err"]
        assert paper["yaw_err"] < TARGET_YAW_DEG_S  # still inside the paper's claim


def test_printed_L1_runs_in_the_paper_form(models, designs):
    """The paper's L1 as printed, in the Cbar = I4 observer: stable and as accurate as ours."""
    d = designs[(120.0, "paper_identity")]
    g = dict(d.gains)
    g["L"] = PAPER_L1.copy()
    r = simulate(models[120.0], dataclasses.replace(d, gains=g), "apart")
    e = evaluate(r, "apart")
    assert e["yaw_err"] < TARGET_YAW_DEG_S and e["beta_err"] < TARGET_BETA_DEG
    assert e["nrmse_front"] < 0.05 and e["nrmse_rear"] < 0.05


def test_fault_bias_is_the_stiffness_uncertainty(models, designs):
    """B invertible => every model error is matched and reads as a fault: after the
    transients f_hat - f ~ -sigma N alpha + B^-1 G~ d (alpha: axle slip angles of (5)).
    Healthy run: the estimate is that prediction to within 15 % of its (front) peak
    (measured 11.5 %, 7 % before issue 9's design: the rest, <= 1e-4 rad, is the
    observer's lag where du_ff/dt jumps);
    with sigma = 0 the estimate falls to the disturbance part plus that lag, a quarter of
    the sigma = 0.25 false fault or less."""
    m = models[120.0]
    d = designs[(120.0, "yaw_side_slip")]
    r = simulate(m, d, "healthy")
    t, x, u = r["t"], r["x"], r["u"]
    alpha = np.column_stack([x[:, 1] + m.a * x[:, 0] / m.vx - u[:, 0],
                             x[:, 1] - m.b * x[:, 0] / m.vx - u[:, 1]])
    dist = np.array([np.linalg.solve(m.B, m.G_tilde[:, 0] * m.disturbance(tk)) for tk in t])
    pred = -m.sigma * m.N * alpha + dist
    ok = t >= SETTLE
    peak = np.abs(pred[ok]).max(axis=0)
    assert np.all(peak > 0.01 * DEG)  # ~0.03 deg front: the false-alarm floor of |f_hat|
    assert np.all(np.abs(r["fh"][ok] - pred[ok]).max(axis=0) < 0.15 * peak.max())
    r0 = simulate(m, d, "healthy", sigma=0.0)
    err0 = np.abs(r0["fh"][ok] - dist[ok]).max(axis=0)
    assert np.all(err0 < 8e-5), err0  # measured 6.0e-5, 2.7e-5 rad (3.2e-5, 4.9e-5 before issue 9)
    assert np.abs(r0["fh"][ok]).max() < 0.25 * np.abs(r["fh"][ok]).max()
