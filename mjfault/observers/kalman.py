"""Augmented extended Kalman filter: the baseline for seed 004's fault estimators.

Not from the paper: a reviewer's baseline. The design model (seed 004 eq. 28-29)
is augmented with the actuator and sensor faults as random walks.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.errors import ConfigError
from mjfault.linear import discretize
from mjfault.observers.base import Estimate, Observer, register_observer, require_input, spec_number


def _inv_spd_into(S: np.ndarray, out: np.ndarray) -> None:
    """Inverse of a small symmetric matrix into ``out`` (closed form for 3x3, no allocation)."""
    if S.shape == (3, 3):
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
    else:
        out[:] = np.linalg.inv(S)


class AugmentedKalmanFilter(Observer):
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
        # preallocated state and work arrays
        self.z = np.zeros(nz)
        self.P = np.eye(nz) * self.p0
        self.J = self.F.copy()
        self._zp = np.zeros(nz)
        self._A = np.zeros((nz, nz))
        self._Pp = np.zeros((nz, nz))
        self._PHt = np.zeros((nz, ny))
        self._Sm = np.zeros((ny, ny))
        self._K = np.zeros((nz, ny))
        self._KH = np.zeros((nz, nz))
        self._inn = np.zeros(ny)
        self._Si = np.zeros((ny, ny))
        self._dz = np.zeros(nz)
        self._I = np.eye(nz)
        self.xhat = self.z[:n]
        self.est = Estimate(xhat=self.xhat, faults={"fa": 0.0, "fs": 0.0}, disturbances={},
                            residuals={"fa": 0.0, "fs": 0.0})
        self._res = [0.0, 0.0]

    def _correct(self, y: np.ndarray, Pp: np.ndarray) -> None:
        np.dot(Pp, self.HT, out=self._PHt)
        np.dot(self.H, self._PHt, out=self._Sm)
        self._Sm += self.R
        # K = P H^T S^-1; S is symmetric positive definite (ny x ny)
        _inv_spd_into(self._Sm, self._Si)
        np.dot(self._PHt, self._Si, out=self._K)
        np.dot(self.H, self.z, out=self._inn)
        np.subtract(y, self._inn, out=self._inn)
        np.dot(self._K, self._inn, out=self._dz)
        self.z += self._dz
        # Joseph form would cost two more products; the simple form is kept
        # symmetric explicitly instead.
        np.dot(self._K, self.H, out=self._KH)
        np.subtract(self._I, self._KH, out=self._KH)
        np.dot(self._KH, Pp, out=self.P)
        np.add(self.P, self.P.T, out=self._Pp)
        np.multiply(self._Pp, 0.5, out=self.P)

    def _fill(self) -> Estimate:
        n = self.n
        e = self.est
        fa, fs = float(self.z[n]), float(self.z[n + 1])
        e.faults["fa"] = fa
        e.faults["fs"] = fs
        e.residuals["fa"] = self._res[0]
        e.residuals["fs"] = self._res[1]
        return e

    def reset(self, t0: float, y0: np.ndarray, u0=None) -> Estimate:
        """x̂(0) = 0, f̂(0) = 0 (as the paper's observer), P(0) = p0 I, then correct with y0."""
        self.z[:] = 0.0
        self.P[:] = np.eye(self.nz) * self.p0
        self._res[:] = [0.0, 0.0]
        self._correct(np.asarray(y0, float), self.P.copy())
        return self._fill()

    def update(self, t: float, u: np.ndarray, y: np.ndarray) -> Estimate:
        uk = float(u[self.iu])
        x3 = float(self.z[2])
        # Jacobian of the held sin term with respect to theta_l
        self.J[:, 2] = self.F[:, 2] + self.Gs * math.cos(x3)
        np.dot(self.F, self.z, out=self._zp)
        np.multiply(self.Gu, uk, out=self._dz)
        self._zp += self._dz
        np.multiply(self.Gs, math.sin(x3), out=self._dz)
        self._zp += self._dz
        self.z[:] = self._zp
        np.dot(self.J, self.P, out=self._A)
        np.dot(self._A, self.J.T, out=self._Pp)
        self._Pp += self.Qd
        self._correct(y, self._Pp)
        a = self.a_res
        n = self.n
        self._res[0] += a * (abs(float(self.z[n])) - self._res[0])
        self._res[1] += a * (abs(float(self.z[n + 1])) - self._res[1])
        return self._fill()


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    from mjfault.plants.flexible_link import design_variant

    return design_variant(spec.get("design", "auto"), plant_kind, where), None  # no LMI


@register_observer("flexible_link_kf", plant="flexible_link",
                   keys={"design", "noise_std", "q_fa", "q_fs", "residual_tau"}, design=_design,
                   baseline=True)
def _build(spec: dict, where: str, context) -> AugmentedKalmanFilter:
    """``design`` as for ``flexible_link_smo``, ``noise_std`` (the measurement std it assumes,
    default 1e-3), ``q_fa``, ``q_fs`` (random-walk intensities, default 1e2: the EKF of seed 004
    tracks fa best there), ``residual_tau``."""
    from mjfault.plants.flexible_link import design_model, design_variant

    motor = require_input(context, "motor", where)
    variant = design_variant(spec.get("design", "auto"), context.plant_kind, where)
    residual_tau = spec_number(spec, "residual_tau", 0.05, where)
    observer = AugmentedKalmanFilter(
        design_model(variant), context.control_dt,
        noise_std=spec_number(spec, "noise_std", 1e-3, where),
        q_fa=spec_number(spec, "q_fa", 1e2, where), q_fs=spec_number(spec, "q_fs", 1e2, where),
        input_index=motor, residual_tau=residual_tau,
    )
    observer.design_variant = variant
    return observer
