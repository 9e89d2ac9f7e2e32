"""Augmented extended Kalman filter: the baseline for seed 004's fault estimators.

Not from the paper: a reviewer's baseline. The design model (seed 004 eq. 28-29)
is augmented with the actuator and sensor faults as random walks.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.design_models.flexible_link import design_model, design_variant
from mjfault.errors import ConfigError
from mjfault.linear import discretize
from mjfault.kernels import compiled, dot
from mjfault.observers.base import (Estimate, EstimateRows, RowBacked, design_units, register_observer, row_form_of,
                                    require_input, spec_number)


class AugmentedKalmanFilter(RowBacked):
    """Discrete EKF on z = [x; fa; fs] for x' = A x + B phi(x, u) + E fa + Gamma xi, y = C x + D fs.

    .. math::

        z_{k} = F_d z_{k-1} + G_u u_{k-1} + G_s \\sin(x_{3,k-1}) + w_{k-1},
        \\qquad y_k = [C\\ \\ 0\\ \\ D] z_k + v_k

        F_d = e^{A_z dt},\\ A_z = \\begin{bmatrix} A & E & 0 \\\\ 0 & 0 & 0 \\\\ 0 & 0 & 0
              \\end{bmatrix}, \\quad [G_u\\ G_s] = \\int_0^{dt} e^{A_z \\tau} d\\tau\\,
              [B;\\ 0;\\ 0]

        P^- = J P J^T + Q_d,\\ J = F_d + G_s \\cos(\\hat x_3) e_3^T; \\quad
        K = P^- H^T (H P^- H^T + R)^{-1}

    The only nonlinearity, the gravity torque sin(theta_l), is held over the
    step like u (zero-order hold) and linearised for the covariance
    (the EKF Jacobian J). The perturbation xi (unknown link friction) is not
    modelled: ``q_x`` (continuous process noise density on the states, default
    on omega_l, where Gamma acts) covers it. ``q_fa``, ``q_fs`` are the
    random-walk intensities of the faults: they set the tracking bandwidth of
    the fault estimates (larger = faster, noisier). Q_d = Q_c dt (first
    order), R = diag(noise_std^2).

    Residuals: {"fa": LPF(|f̂a|), "fs": LPF(|f̂s|)} with time constant
    ``residual_tau``, as in ``FlexibleLinkObserver``.
    """

    name = "augmented_ekf"
    fault_names = ("fa", "fs")
    disturbance_names = ()
    residual_names = ("fa", "fs")

    def __init__(self, model, dt: float, *, noise_std=1e-3, q_fa: float = 1e2, q_fs: float = 1e2,
                 q_x=(0.0, 0.0, 0.0, 1.0), p0: float = 10.0, input_index: int = 0,
                 residual_tau: float = 0.05):
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"AugmentedKalmanFilter: dt = {dt!r}; allowed: finite > 0")
        ny = model.C.shape[0]
        nstd = np.broadcast_to(np.asarray(noise_std, float), (ny,)).copy()
        if np.any(~np.isfinite(nstd)) or np.any(nstd <= 0):
            raise ConfigError(f"AugmentedKalmanFilter: noise_std = {noise_std!r}; allowed: > 0")
        qx = np.asarray(q_x, float)
        if qx.shape != (model.nx,) or np.any(qx < 0):
            raise ConfigError(f"AugmentedKalmanFilter: q_x = {q_x!r}; allowed: {model.nx} values >= 0")
        for name, v in (("q_fa", q_fa), ("q_fs", q_fs), ("p0", p0), ("residual_tau", residual_tau)):
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"AugmentedKalmanFilter: {name} = {v!r}; allowed: finite > 0")
        if model.E.shape[1] != 1 or model.D.shape[1] != 1:
            raise ConfigError("AugmentedKalmanFilter: one actuator and one sensor fault expected")
        n = model.nx
        nz = n + 2
        self.n, self.nz, self.ny = n, nz, ny
        Az = np.zeros((nz, nz))
        Az[:n, :n] = model.A
        Az[:n, n] = model.E[:, 0]
        Bz = np.zeros((nz, 2))
        Bz[:n] = model.B
        self.F, Gamma = discretize(Az, dt, zoh=Bz)[:2]
        self.Gu = Gamma[:, 0].copy()
        self.Gs = Gamma[:, 1].copy()
        self.H = np.zeros((ny, nz))
        self.H[:, :n] = model.C
        self.H[:, n + 1] = model.D[:, 0]
        self.HT = self.H.T.copy()
        self.Qd = np.diag(np.r_[qx, q_fa, q_fs]) * dt
        self.R = np.diag(nstd**2)
        self.p0 = float(p0)
        self.iu = int(input_index)
        self.a_res = dt / (residual_tau + dt)
        self.z_rows, self.P_rows = np.zeros((1, nz)), (np.eye(nz) * self.p0)[None].copy()
        self.z, self.P = self.z_rows[0], self.P_rows[0]
        self._rows = KalmanRows([self], (self.z_rows, self.P_rows))
        self.xhat = self.z[:n]
        self.est = Estimate(xhat=self.xhat, faults={"fa": 0.0, "fs": 0.0}, disturbances={},
                            residuals={"fa": 0.0, "fs": 0.0})

    def _fill(self) -> Estimate:
        rows, e = self._rows, self.est
        e.faults["fa"] = rows.fa.item(0)
        e.faults["fs"] = rows.fs.item(0)
        e.residuals["fa"] = rows.res_fa.item(0)
        e.residuals["fs"] = rows.res_fs.item(0)
        return e

    def reset(self, t0: float, y0: np.ndarray, u0=None) -> Estimate:
        """x̂(0) = 0, f̂(0) = 0 (as the paper's observer), P(0) = p0 I, then correct with y0."""
        self._rows.reset(t0, np.asarray(y0, float).reshape(1, -1))
        return self._fill()


@row_form_of(AugmentedKalmanFilter)
class KalmanRows:
    """The EKF's predict and correct steps over rows of runs (one compiled kernel): the single
    filter is its own row (N = 1), a batch stacks the runs'."""

    def __init__(self, filters, state=None):
        f0 = filters[0]
        if any((f.n, f.nz, f.ny, f.iu) != (f0.n, f0.nz, f0.ny, f0.iu) for f in filters):
            raise ConfigError("AugmentedKalmanFilter rows: the runs' filters differ in structure")
        N, nz, ny = len(filters), f0.nz, f0.ny
        if ny > nz:
            raise ConfigError(f"AugmentedKalmanFilter rows: {ny} outputs for {nz} states; allowed: at most {nz}")
        self.n, self.iu = f0.n, f0.iu
        st = lambda k: np.stack([getattr(f, k) for f in filters])  # noqa: E731
        self.F, self.Gu, self.Gs, self.H, self.Qd, self.R = st("F"), st("Gu"), st("Gs"), st("H"), st("Qd"), st("R")
        self.p0 = np.array([f.p0 for f in filters])
        self.a_res = np.array([f.a_res for f in filters])
        self.z, self.P = state if state is not None else (np.zeros((N, nz)), np.zeros((N, nz, nz)))
        self.work = np.zeros((6, nz, nz))
        self.work_y = np.zeros((3, max(nz, ny), max(nz, ny)))
        self.fa, self.fs, self.res_fa, self.res_fs = (np.zeros(N) for _ in range(4))
        self.est = EstimateRows(xhat=self.z[:, :self.n], faults={"fa": self.fa, "fs": self.fs},
                                residuals={"fa": self.res_fa, "fs": self.res_fs})

    def _step(self, u, y, first: bool) -> EstimateRows:
        _kalman_rows(self.F, self.Gu, self.Gs, self.H, self.Qd, self.R, self.a_res, self.n, self.iu,
                     self.z, self.P, self.work, self.work_y, self.fa, self.fs, self.res_fa, self.res_fs,
                     u, y, first)
        return self.est

    def reset(self, t0: float, y0) -> EstimateRows:
        self.z[:] = 0.0
        self.P[:] = np.eye(self.z.shape[1]) * self.p0[:, None, None]
        self.res_fa[:] = self.res_fs[:] = 0.0
        return self._step(np.zeros((self.z.shape[0], self.iu + 1)), y0, True)

    def update(self, t: float, u, y) -> EstimateRows:
        return self._step(u, y, False)


@compiled
def _mm(A, B, out, trans_b):
    """out = A @ B (or A @ B.T), each entry summed over k in order from the first product."""
    m = A.shape[0]
    p = B.shape[0] if trans_b else B.shape[1]
    for i in range(m):
        for j in range(p):
            out[i, j] = dot(A[i], B[j] if trans_b else B[:, j])


@compiled
def _inv_small(S, out):
    """Inverse of a small symmetric positive definite matrix: closed form for 3 x 3 (as the
    single filter always had), Gauss-Jordan with partial pivoting otherwise."""
    n = S.shape[0]
    if n == 3:
        a, b, c = S[0, 0], S[0, 1], S[0, 2]
        d, e, f = S[1, 1], S[1, 2], S[2, 2]
        A = d * f - e * e
        B = c * e - b * f
        Cc = b * e - c * d
        det = a * A + b * B + c * Cc
        out[0, 0] = A / det
        out[0, 1] = out[1, 0] = B / det
        out[0, 2] = out[2, 0] = Cc / det
        out[1, 1] = (a * f - c * c) / det
        out[1, 2] = out[2, 1] = (b * c - a * e) / det
        out[2, 2] = (a * d - b * b) / det
        return
    W = np.zeros((n, 2 * n))
    for i in range(n):
        for j in range(n):
            W[i, j] = S[i, j]
        W[i, n + i] = 1.0
    for col in range(n):
        piv, best = col, abs(W[col, col])
        for i in range(col + 1, n):
            if abs(W[i, col]) > best:
                piv, best = i, abs(W[i, col])
        for j in range(2 * n):
            W[col, j], W[piv, j] = W[piv, j], W[col, j]
        d = W[col, col]
        for j in range(2 * n):
            W[col, j] /= d
        for i in range(n):
            if i != col:
                f = W[i, col]
                for j in range(2 * n):
                    W[i, j] -= f * W[col, j]
    for i in range(n):
        for j in range(n):
            out[i, j] = W[i, n + j]


@compiled
def _kalman_rows(F, Gu, Gs, H, Qd, R, a_res, n, iu, z, P, work, work_y, fa, fs, res_fa, res_fs, u, y, first):
    """Every row's EKF step (predict with the held input and sin(x3) and its Jacobian, then the
    correction with y), or (``first``) the correction alone, then the estimates."""
    N, nz, ny = z.shape[0], z.shape[1], y.shape[1]
    J, A, Pp, KH = work[0], work[1], work[2], work[3]
    for r in range(N):
        if first:
            for i in range(nz):
                for j in range(nz):
                    Pp[i, j] = P[r, i, j]
        else:
            uk, x3 = u[r, iu], z[r, 2]
            c3, s3 = math.cos(x3), math.sin(x3)
            for i in range(nz):
                for j in range(nz):
                    J[i, j] = F[r, i, j]
                J[i, 2] = F[r, i, 2] + Gs[r, i] * c3
            zp = work[4][0]
            for i in range(nz):
                zp[i] = (dot(F[r, i], z[r]) + Gu[r, i] * uk) + Gs[r, i] * s3
            for i in range(nz):
                z[r, i] = zp[i]
            _mm(J, P[r], A, False)
            _mm(A, J, Pp, True)
            for i in range(nz):
                for j in range(nz):
                    Pp[i, j] += Qd[r, i, j]
        # correction: K = P- H^T (H P- H^T + R)^-1
        PHt = work_y[0][:nz, :ny]
        Sm = work_y[1][:ny, :ny]
        Si = work_y[2][:ny, :ny]
        _mm(Pp, H[r], PHt, True)
        _mm(H[r], PHt, Sm, False)
        for i in range(ny):
            for j in range(ny):
                Sm[i, j] += R[r, i, j]
        _inv_small(Sm, Si)
        K = work[5][:nz, :ny]
        _mm(PHt, Si, K, False)
        inn = work[4][1]
        for i in range(ny):
            inn[i] = y[r, i] - dot(H[r, i], z[r])
        for i in range(nz):
            z[r, i] += dot(K[i], inn)
        _mm(K, H[r], KH, False)
        for i in range(nz):
            for j in range(nz):
                KH[i, j] = (1.0 if i == j else 0.0) - KH[i, j]
        _mm(KH, Pp, A, False)
        for i in range(nz):
            for j in range(nz):
                P[r, i, j] = (A[i, j] + A[j, i]) * 0.5
        fa[r], fs[r] = z[r, n], z[r, n + 1]
        if not first:
            res_fa[r] += a_res[r] * (abs(fa[r]) - res_fa[r])
            res_fs[r] += a_res[r] * (abs(fs[r]) - res_fs[r])


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    return design_variant(spec.get("design", "auto"), plant_kind, where), None  # no LMI


@register_observer("flexible_link_kf", plant="flexible_link",
                   keys={"design", "noise_std", "q_fa", "q_fs", "residual_tau"}, design=_design,
                   baseline=True)
def _build(spec: dict, where: str, context) -> AugmentedKalmanFilter:
    """``design`` as for ``flexible_link_smo``, ``noise_std`` (the measurement std it assumes,
    default 1e-3), ``q_fa``, ``q_fs`` (random-walk intensities, default 1e2: the EKF of seed 004
    tracks fa best there), ``residual_tau``."""
    motor = require_input(context, "motor", where)
    variant = design_variant(spec.get("design", "auto"), context.plant_kind, where)
    residual_tau = spec_number(spec, "residual_tau", 0.05, where)
    model = design_model(variant)
    observer = AugmentedKalmanFilter(
        model, context.control_dt,
        noise_std=spec_number(spec, "noise_std", 1e-3, where),
        q_fa=spec_number(spec, "q_fa", 1e2, where), q_fs=spec_number(spec, "q_fs", 1e2, where),
        input_index=motor, residual_tau=residual_tau,
    )
    observer.design_variant = variant
    observer.units = design_units(model.linear, {"fa": "fa", "fs": "fs"})
    return observer
