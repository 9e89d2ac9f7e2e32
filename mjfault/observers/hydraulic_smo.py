"""Runtime sliding-mode observer of seed 000 (actuator fault of the hydraulic slider).

Built from :func:`mjfault.synthesis.hydraulic_smo.design_hydraulic_smo`.
"""

from __future__ import annotations

import math


import numpy as np

from mjfault.design_models.hydraulic_slider import (LOAD_PRESSURE, OUTPUT_NAMES, STATE_NAMES, design_model,
                                                    design_variant)
from mjfault.errors import ConfigError
from mjfault.kernels import compiled, dot, mv, solve
from mjfault.observers.base import (Estimate, EstimateRows, RowBacked, Selecting, design_units,
                                    register_observer, row_form_of, require_input, spec_number)
from mjfault.linear import discretize


class HydraulicSMO(RowBacked):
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
        self.U0 = U0.copy()
        self.F2pinv = g["F2pinv"].copy()
        self.Tcinv = g["Tcinv"].copy()
        self.design = design
        self._nf = self.F2pinv.shape[0]
        self.iterations = int(iterations)
        self._rows = SMORows([self])
        self.xhat = self._rows.xhat[0]
        self.est = Estimate(xhat=self.xhat, faults={self.fault_name: 0.0},
                            residuals={self.fault_name: 0.0, "output": 0.0})

    @property
    def z(self) -> np.ndarray:
        """zhat, the observer's state in the coordinates of (16)-(17)."""
        return self._rows.z[0]

    @property
    def c(self) -> float:
        """The injection's current gain k / (||U0 e|| + delta)."""
        return self._rows.c.item(0)

    def _fill(self) -> Estimate:
        rows, est = self._rows, self.est
        est.faults[self.fault_name] = rows.fa.item(0)
        est.residuals[self.fault_name] = rows.res_fa.item(0)
        est.residuals["output"] = rows.res_out.item(0)
        return est

    def reset(self, t0: float, y0: np.ndarray, xhat0: np.ndarray | None = None) -> Estimate:
        """zhat(t0) = [T_c xhat0]_1 on z1 (xhat0 default 0) and zhat_2 = y0 (on S, eq. 39)."""
        y0 = np.asarray(y0, float)
        if y0.shape != (self.p,):
            raise ConfigError(f"HydraulicSMO.reset: y0 has shape {y0.shape}; allowed: ({self.p},)")
        z0 = None if xhat0 is None else (self.design.gains["Tc"] @ np.asarray(xhat0, float))[None]
        self._rows.reset(t0, y0[None], z0)
        return self._fill()


@row_form_of(HydraulicSMO)
class SMORows:
    """(18), (46), (50) and the implicit step above over rows of runs: the single observer is
    its own row (N = 1), a batch stacks the runs' (the same computation, mjfault.kernels)."""

    def __init__(self, smos):
        o0 = smos[0]
        shape = ("m", "p", "n", "q", "_nf", "iterations", "fault_name")
        if any(getattr(o, k) != getattr(o0, k) for o in smos for k in shape):
            raise ConfigError("HydraulicSMO rows: the runs' observers differ in structure")
        self.m, self.p, self.n, self.q, self.iterations = o0.m, o0.p, o0.n, o0.q, o0.iterations
        N, n, p = len(smos), o0.n, o0.p
        for name in ("Ad", "Bd", "WL", "GU0", "U0", "F2pinv", "Tcinv"):
            setattr(self, name, np.stack([getattr(o, name) for o in smos]))
        self.k = np.array([o.k for o in smos])
        self.delta = np.array([o.delta for o in smos])
        self.z, self.zpred, self.rhs = (np.zeros((N, n)) for _ in range(3))
        self.w = np.zeros((N, o0.q))
        self.e, self.U0e, self.v = np.zeros((N, p)), np.zeros((N, p)), np.zeros((N, p))
        self.c = self.k / self.delta
        self.fa_vec = np.zeros((N, o0._nf))
        self.xhat = np.zeros((N, n))
        self.W, self.M, self.work = np.zeros((N, n, p)), np.zeros((N, n, n)), np.zeros((n, n + 1))
        self.fa, self.res_fa, self.res_out = np.zeros(N), np.zeros(N), np.zeros(N)
        self.est = EstimateRows(xhat=self.xhat, faults={o0.fault_name: self.fa},
                                residuals={o0.fault_name: self.res_fa, "output": self.res_out})

    def _args(self):
        return (self.Ad, self.Bd, self.WL, self.GU0, self.U0, self.F2pinv, self.Tcinv, self.k, self.delta,
                self.m, self.iterations, self.z, self.zpred, self.rhs, self.e, self.U0e, self.c, self.v,
                self.fa_vec, self.xhat, self.W, self.M, self.work, self.fa, self.res_fa, self.res_out)

    def reset(self, t0: float, y0, z0=None) -> EstimateRows:
        self.z[:] = 0.0 if z0 is None else z0
        self.z[:, self.m:] = y0
        _smo_rows(*self._args(), self.w, y0, True)
        return self.est

    def update(self, t: float, u, y) -> EstimateRows:
        self.w[:] = u[:, :self.q]
        _smo_rows(*self._args(), self.w, y, False)
        return self.est


@compiled
def _inject(r, m, y, z, e, U0, U0e, k, delta, c, v, F2pinv, fa_vec):
    """Row r's e, v (46) and fhat (50) at its current zhat and measurement y."""
    p = e.shape[1]
    for i in range(p):
        e[r, i] = y[r, i] - z[r, m + i]
    mv(U0[r], e[r], U0e[r])
    c[r] = k[r] / (math.sqrt(dot(U0e[r], U0e[r])) + delta[r])
    for i in range(p):
        v[r, i] = U0e[r, i] * c[r]
    mv(F2pinv[r], v[r], fa_vec[r])


@compiled
def _smo_rows(Ad, Bd, WL, GU0, U0, F2pinv, Tcinv, k, delta, m, iterations, z, zpred, rhs, e, U0e, c, v,
              fa_vec, xhat, W, M, work, fa, res_fa, res_out, w, y, first):
    """Every row's step of the SMO above (or, ``first``, its start from the z already set): the
    model part, ``iterations`` implicit corrections, then the estimates, in a fixed order."""
    N, n, p = z.shape[0], z.shape[1], y.shape[1]
    for r in range(N):
        if not first:
            for i in range(n):
                zpred[r, i] = dot(Ad[r, i], z[r]) + dot(Bd[r, i], w[r])
            for _ in range(iterations):
                for i in range(n):
                    for j in range(p):
                        W[r, i, j] = GU0[r, i, j] * c[r] + WL[r, i, j]
                    for j in range(n):
                        M[r, i, j] = 1.0 if i == j else 0.0
                    for j in range(p):
                        M[r, i, m + j] += W[r, i, j]
                    rhs[r, i] = dot(W[r, i], y[r]) + zpred[r, i]
                solve(M[r:r + 1], rhs[r:r + 1], z[r:r + 1], work)
                _inject(r, m, y, z, e, U0, U0e, k, delta, c, v, F2pinv, fa_vec)
        else:
            _inject(r, m, y, z, e, U0, U0e, k, delta, c, v, F2pinv, fa_vec)
        mv(Tcinv[r], z[r], xhat[r])
        fa[r] = fa_vec[r, 0] if fa_vec.shape[1] == 1 else math.sqrt(dot(fa_vec[r], fa_vec[r]))
        res_fa[r] = abs(fa[r])
        res_out[r] = math.sqrt(dot(e[r], e[r]))


def hydraulic_smo_design(variant: str, rho_a: float):
    """The LMI design (memoised and cached by ``synthesis.common.lmi_design``)."""
    from mjfault.synthesis import design_hydraulic_smo

    return design_hydraulic_smo(design_model(variant), rho_a=rho_a)


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    variant = design_variant(spec.get("design", "auto"), plant_kind, where)
    return variant, hydraulic_smo_design(variant, spec_number(spec, "rho_a", 0.05, where))


@register_observer("hydraulic_smo", plant="hydraulic_slider", keys={"design", "fault", "rho_a"},
                   design=_design)
def _build(spec: dict, where: str, context) -> Selecting:
    """``design`` = "auto" | "paper" | "pressure" (``design_models.hydraulic_slider.design_variant``),
    ``fault`` (the fault name it estimates, default "fa"), ``rho_a`` (bound of |fa| in its units,
    sets the switching gain k of (19); default 0.05)."""
    index = require_input(context, LOAD_PRESSURE, where)
    variant = design_variant(spec.get("design", "auto"), context.plant_kind, where)
    fault = spec.get("fault", "fa")
    if not isinstance(fault, str) or not fault or "/" in fault or fault == "output":
        raise ConfigError(f"{where}: key 'fault' = {fault!r}: expected a fault name without '/', "
                          "not 'output' (the output residual's)")
    design = hydraulic_smo_design(variant, spec_number(spec, "rho_a", 0.05, where))
    observer = Selecting(HydraulicSMO(design, context.control_dt, fault_name=fault), index, context,
                         OUTPUT_NAMES, STATE_NAMES, where)
    observer.design_variant = variant
    observer.units = design_units(design_model(variant).linear, {fault: "fa"}, {"output": None})
    return observer
