"""Seed 004's closed loop written plainly with scipy: the ``solve_ivp`` peer.

The nominal model (28) of seed 004 and the continuous-time observers (10)-(14),
(21)-(23) in one ``rhs(t, X)``, integrated by ``scipy.integrate.solve_ivp``
(RK45), as a paper author would simulate them in Python. It shares the design
object and the adaptation constants with the pipeline's observer, and reuses the
pipeline's realised noise, so that its estimates can be compared with the
pipeline's sample by sample (``benchmarks/flexible_link_peer.py``,
``tests/test_bench.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def paper_fa(t: float) -> float:
    """Actuator fault of seed 004 sec. 4 (after eq. 29), 0 after 16.3 s; from 2 s
    rather than the paper's 0, as the scenario has it (a fault-free second in its window)."""
    if t < 2.0:
        return 0.0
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
    """The peer's trajectory and estimates at the control instants, and what the
    integrator reports (its cost is the benchmark's figure, its status must be 0)."""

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

    from mjfault.design_models.flexible_link import design_model
    from mjfault.plants.flexible_link import perturbation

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


def paper_design(delta: float = 0.5):
    """The LMI design of the pipeline's ``flexible_link_smo`` observer with ``design =
    "paper"``: synthesis memoises it, so this is the very object the pipeline uses."""
    from mjfault.design_models.flexible_link import design_model
    from mjfault.synthesis import design_descriptor_smo

    return design_descriptor_smo(design_model("paper"), delta=delta)


def observer_constants(design, control_dt: float) -> dict:
    """The adaptation constants the pipeline's observer uses (read from it, not restated)."""
    from mjfault.observers.descriptor_smo import FlexibleLinkObserver

    obs = FlexibleLinkObserver(design, control_dt)
    smo, sto = obs.smo, obs.sto
    return {"alpha": smo.alpha, "eps": smo.eps, "gamma": smo.gamma, "beta0": smo.beta0,
            "beta_max": smo.beta_max, "boundary_layer": smo.bl, "omega1": sto.omega1,
            "omega2": sto.omega2, "eps1": sto.eps1, "alpha_m": sto.alpha_m, "lam": sto.lam,
            "k1_0": sto.k1_0, "k1_max": sto.k1_max}


def realised_noise(result) -> np.ndarray:
    """The noise the pipeline drew, recovered from its measured and clean outputs.

    y_meas = y_clean + D fs + w on the nominal plant, so w = y_meas - y_clean - D fs(t_k);
    the peer reuses it so that the estimate comparison sees the same noise.
    """
    from mjfault.design_models.flexible_link import PAPER_D

    fs = np.array([paper_fs(t) for t in result.t])
    return result.y_meas - result.y_clean - np.outer(fs, PAPER_D)
