"""Runtime sliding-mode observer of seed 000 (actuator fault of the hydraulic slider).

Built from :func:`mjfault.synthesis.hydraulic_smo.design_hydraulic_smo`.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.errors import ConfigError
from mjfault.observers.base import (Estimate, Observer, Selecting, register_observer, require_input,
                                   spec_number)
from mjfault.linear import discretize


def _solve_into(M: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = M^-1 b; the 2 x 2 case (this plant) in closed form, since
    np.linalg.solve costs ~8 us per call and runs twice per control step."""
    if M.shape == (2, 2):
        a, c, d, e = M[0, 0], M[0, 1], M[1, 0], M[1, 1]
        det = a * e - c * d
        b0, b1 = b[0], b[1]
        out[0] = (e * b0 - c * b1) / det
        out[1] = (a * b1 - d * b0) / det
    else:
        out[:] = np.linalg.solve(M, b)


class HydraulicSMO(Observer):
    """SMO (18) with the boundary-layer injection (46) and the reconstruction (50).

    Seed ``000_8930b98878fd397e.txt``, in the coordinates z = T T_Y chi of (16)-(17):

    .. math::

        \\dot{\\hat z}_1 = \\bar\\Phi_{11}\\hat z_1 + \\bar\\Phi_{12} y + \\bar\\Theta_1 u

        \\dot{\\hat z}_2 = \\bar\\Phi_{21}\\hat z_1 + \\bar\\Phi_{22}\\hat z_2 + \\bar\\Theta_2 u
            + (\\bar\\Phi_{22} - \\bar\\Phi_0)(y - \\hat z_2) + v \\quad (18)

        v = k\\,\\frac{U_0 (y - \\hat y)}{\\|U_0 (y - \\hat y)\\| + \\delta} \\quad (46), \\qquad
        \\hat f_a = F_2^+ v = k\\,\\frac{F_2^+ U_0 (y - \\hat y)}{\\|U_0 (y - \\hat y)\\| + \\delta}
        \\quad (50)

    The nonlinear term :math:`T f(T^{-1}\\hat z)` of (18) is zero: the design model is
    the linear (8) (friction is what the Lipschitz margin lambda of the design covers).

    Discretisation at the control step dt (``update(t_k, u_{k-1}, y_k)``). (18) is
    rewritten as the model plus output-error corrections,
    :math:`\\dot{\\hat z} = \\Phi_z\\hat z + \\Theta_z u + \\Lambda e + [0; v]`,
    :math:`\\Lambda = [\\bar\\Phi_{12}; \\bar\\Phi_{22} - \\bar\\Phi_0]`, :math:`e = y - \\hat z_2`.
    The model part is integrated exactly (zero-order hold of u_{k-1}, as applied to the
    plant); the corrections are held over the step at their *end* values and solved
    implicitly,

    .. math::

        (I + W C_2)\\hat z_k = A_d\\hat z_{k-1} + B_d u_{k-1} + W y_k, \\qquad
        W = \\Gamma(\\Lambda + c\\,[0; I]U_0), \\qquad c = \\frac{k}{\\|U_0 e\\| + \\delta},

    :math:`\\Gamma = \\int_0^{dt} e^{\\Phi_z s}ds`, c from the previous iterate
    (``iterations`` fixed-point passes, default 2). Why: holding the measured y in the
    :math:`\\bar\\Phi_{12}y` and :math:`(\\bar\\Phi_{22} - \\bar\\Phi_0)y` feeds (the form
    (18) is written in) costs O(||Phi|| ydot dt) ~ 1 in the velocity equation at
    dt = 1e-3, six orders above F2 f_a (~1e-6 with the paper's F and eq. 88): measured
    NRMSE 0.99. Inside the boundary layer the injection is a gain k ||U0|| / delta far
    above 1/dt; an explicit hold diverges there, the implicit one is stable for every
    delta and keeps the continuous observer's equilibrium (the equivalent injection).

    delta: default ``delta_rel * k * lambda_min(U0) / rho(Phi0)``. In the layer the
    steady reconstruction is :math:`\\hat f_a \\approx F_2^+(I + \\delta\\,|\\bar\\Phi_0|
    U_0^{-1}/k)^{-1}F_2 f_a`, so delta_rel is about the relative bias (default 1e-3).

    Estimate: ``faults = {"fa": fhat_a}``, ``xhat`` = T_c^-1 zhat (design-model
    state), residuals ``{"fa": |fhat_a|, "output": ||y - yhat||}`` (eq. 81 for the
    SMO's yhat = zhat_2).
    """

    name = "seed000_smo"
    fault_names = ("fa",)
    residual_names = ("fa", "output")

    def __init__(self, design, dt: float, *, delta: float | None = None,
                 delta_rel: float = 1e-3, k: float | None = None, iterations: int = 2,
                 fault_name: str = "fa"):
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"HydraulicSMO: dt = {dt!r}; allowed: finite > 0")
        if not (isinstance(iterations, (int, np.integer)) and iterations >= 1):
            raise ConfigError(f"HydraulicSMO: iterations = {iterations!r}; allowed: int >= 1")
        g = design.gains
        m, p = design.n - design.p, design.p
        self.m, self.p, self.n = m, p, design.n
        self.dt = float(dt)
        U0, Phi0 = g["U0"], g["Phi0"]
        self.k = float(g["k"][0]) if k is None else float(k)
        if not (np.isfinite(self.k) and self.k > 0):
            raise ConfigError(f"HydraulicSMO: k = {k!r}; allowed: finite > 0 or None")
        if delta is None:
            if not (np.isfinite(delta_rel) and delta_rel > 0):
                raise ConfigError(f"HydraulicSMO: delta_rel = {delta_rel!r}; allowed: > 0")
            rho0 = float(np.abs(np.linalg.eigvals(Phi0)).max())
            delta = delta_rel * self.k * float(np.linalg.eigvalsh(U0).min()) / rho0
        if not (np.isfinite(delta) and delta > 0):
            raise ConfigError(f"HydraulicSMO: delta = {delta!r}; allowed: finite > 0")
        self.delta = float(delta)
        self.fault_name = str(fault_name)
        self.fault_names = (self.fault_name,)
        self.residual_names = (self.fault_name, "output")
        q = g["Theta1b"].shape[1]
        self.q = q
        # zhat' = Phi_z zhat + Theta_z u + j,  j = Lam e + [0; v],  Lam = [Phi12b; Phi22b - Phi0]
        Phiz = np.block([[g["Phi11b"], g["Phi12b"]], [g["Phi21b"], g["Phi22b"]]])
        Thz = np.vstack([g["Theta1b"], g["Theta2b"]])
        Ad, Bd = discretize(Phiz, self.dt, zoh=np.hstack([Thz, np.eye(m + p)]))[:2]
        Gam = Bd[:, q:]
        Lam = np.vstack([g["Phi12b"], g["Phi22b"] - Phi0])
        self.Ad = Ad
        self.Bd = Bd[:, :q].copy()
        self.WL = Gam @ Lam  # Gamma Lam
        self.GU0 = Gam[:, m:] @ U0  # Gamma [0; I] U0
        self.W = np.zeros((m + p, p))
        self.U0 = U0.copy()
        self.F2pinv = g["F2pinv"].copy()
        self.Tcinv = g["Tcinv"].copy()
        self.design = design
        # preallocated buffers
        self.z = np.zeros(m + p)
        self.zpred = np.zeros(m + p)
        self.w = np.zeros(q)
        self.e = np.zeros(p)
        self.U0e = np.zeros(p)
        self.v = np.zeros(p)
        self.rhs = np.zeros(m + p)
        self.Msys = np.eye(m + p)
        self.fa_vec = np.zeros(F2r := self.F2pinv.shape[0])
        self._nf = F2r
        self.xhat = np.zeros(self.n)
        self.c = self.k / self.delta
        self.iterations = int(iterations)
        self.est = Estimate(xhat=self.xhat, faults={self.fault_name: 0.0},
                            residuals={self.fault_name: 0.0, "output": 0.0})

    def _inject(self, y: np.ndarray) -> None:
        """e, v (46) and fhat (50) at the current zhat and measurement y."""
        np.subtract(y, self.z[self.m:], out=self.e)
        np.dot(self.U0, self.e, out=self.U0e)
        nu = math.sqrt(float(self.U0e @ self.U0e))
        self.c = self.k / (nu + self.delta)
        np.multiply(self.U0e, self.c, out=self.v)
        np.dot(self.F2pinv, self.v, out=self.fa_vec)

    def _fill(self) -> Estimate:
        np.dot(self.Tcinv, self.z, out=self.xhat)
        fa = float(self.fa_vec[0]) if self._nf == 1 else float(np.linalg.norm(self.fa_vec))
        est = self.est
        est.faults[self.fault_name] = fa
        est.residuals[self.fault_name] = abs(fa)
        est.residuals["output"] = math.sqrt(float(self.e @ self.e))
        return est

    def reset(self, t0: float, y0: np.ndarray, xhat0: np.ndarray | None = None) -> Estimate:
        """zhat(t0) = [T_c xhat0]_1 on z1 (xhat0 default 0) and zhat_2 = y0 (on S, eq. 39)."""
        y0 = np.asarray(y0, float)
        if y0.shape != (self.p,):
            raise ConfigError(f"HydraulicSMO.reset: y0 has shape {y0.shape}; allowed: ({self.p},)")
        self.z[:] = 0.0
        if xhat0 is not None:
            self.z[:] = self.design.gains["Tc"] @ np.asarray(xhat0, float)
        self.z[self.m:] = y0
        self._inject(y0)
        return self._fill()

    def update(self, t: float, u: np.ndarray, y: np.ndarray) -> Estimate:
        q = self.q
        self.w[:] = u[:q]
        np.dot(self.Ad, self.z, out=self.zpred)
        self.zpred += self.Bd @ self.w
        M, W, m = self.Msys, self.W, self.m
        for _ in range(self.iterations):
            # (I + W C2) z = zpred + W y,  W = Gamma (Lam + c [0; I] U0)
            np.multiply(self.GU0, self.c, out=W)
            W += self.WL
            M[:, :] = 0.0
            M.flat[:: M.shape[0] + 1] = 1.0
            M[:, m:] += W
            np.dot(W, y, out=self.rhs)
            self.rhs += self.zpred
            _solve_into(M, self.rhs, self.z)
            self._inject(y)
        return self._fill()


# -- scenario tables ---------------------------------------------------------------------------

def hydraulic_smo_design(variant: str, rho_a: float):
    """The LMI design (memoised and cached by ``synthesis.common.lmi_design``)."""
    from mjfault.plants.hydraulic_slider import design_model
    from mjfault.synthesis import design_hydraulic_smo

    m = design_model(variant)
    return design_hydraulic_smo(m.Phi, m.Theta, m.F, m.Y, lipschitz=m.lipschitz, rho_a=rho_a)


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    from mjfault.plants.hydraulic_slider import design_variant

    variant = design_variant(spec.get("design", "auto"), plant_kind, where)
    return variant, hydraulic_smo_design(variant, spec_number(spec, "rho_a", 0.05, where))


@register_observer("hydraulic_smo", plant="hydraulic_slider", keys={"design", "fault", "rho_a"},
                   design=_design)
def _build(spec: dict, where: str, context) -> Selecting:
    """``design`` = "auto" | "paper" | "pressure" (``plants.hydraulic_slider.design_variant``),
    ``fault`` (the fault name it estimates, default "fa"), ``rho_a`` (bound of |fa| in its units,
    sets the switching gain k of (19); default 0.05)."""
    from mjfault.plants.hydraulic_slider import LOAD_PRESSURE, OUTPUT_NAMES, STATE_NAMES, design_variant

    index = require_input(context, LOAD_PRESSURE, where)
    variant = design_variant(spec.get("design", "auto"), context.plant_kind, where)
    fault = spec.get("fault", "fa")
    if not isinstance(fault, str) or not fault:
        raise ConfigError(f"{where}: key 'fault' = {fault!r}: expected a fault name")
    design = hydraulic_smo_design(variant, spec_number(spec, "rho_a", 0.05, where))
    observer = Selecting(HydraulicSMO(design, context.control_dt, fault_name=fault), index, context,
                         OUTPUT_NAMES, STATE_NAMES, where)
    observer.design_variant = variant
    return observer
