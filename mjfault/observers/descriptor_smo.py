"""Adaptive descriptor sliding-mode observer of seed 004 and the combined observer.

``DescriptorSMO`` estimates x2, the perturbation xi and the sensor fault fs
(eqs. 10-14); ``FlexibleLinkObserver`` runs it together with the adaptive
super-twisting observer (eqs. 21-25) and returns one ``Estimate``.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.errors import ConfigError
from mjfault.linear import discretize
from mjfault.observers.base import Estimate, Observer, register_observer, require_input, spec_number
from mjfault.observers.super_twisting import SuperTwistingObserver


def phi_flexible_link(x: np.ndarray, u: float, out: np.ndarray) -> None:
    """phi(x, u) = [u, sin(x3)] of seed 004 eq. (28), written into ``out``."""
    out[0] = u
    out[1] = math.sin(x[2])


class DescriptorSMO:
    """Adaptive descriptor SMO, seed 004_429384d5be43a514.txt eqs. (10)-(14).

    .. math::

        S \\dot z = (\\bar A_4 - L_2 \\bar C) z - G y_2 + \\bar B_1 y_1
            + \\bar B_2 \\phi(C_{11}^{-1} y_1, \\hat x_2, u)
            + k \\bar B_2 M (y_2 - \\bar C \\hat{\\bar x}) + \\bar\\Gamma \\nu_1 \\quad (10)

        \\hat{\\bar x} = z + S^{-1} L_1 y_2, \\qquad
        \\nu_1 = -\\beta\\,\\mathrm{sign}(s) \\quad (12), \\qquad
        s = N \\bar C \\bar e = N (\\bar C \\hat{\\bar x} - y_2) \\quad (13)

        \\dot\\beta = \\alpha \\|s\\|\\,\\mathrm{sign}(\\|s\\| - \\varepsilon)
            \\text{ if } \\beta > \\gamma, \\ \\gamma \\text{ otherwise} \\quad (14)

    By Lemma 1 (C̄ S⁻¹ L1 = I), y2 - C̄ x̂̄ = -C̄ z exactly, so the k-term is
    folded into the linear part, which is integrated exactly (zero-order hold
    of y1, y2, u, phi and nu1 over the step): z_k = Phi z_{k-1} + Psi w_{k-1}.
    The estimates at t_k then use the newest y2 through S⁻¹L1 y2.

    ``boundary_layer`` (default 0 = the paper's sign): with bl > 0,
    sign(s) is replaced by s / (|s| + bl) componentwise. A deviation from the
    paper, only used if chosen; the reply/report says what it changes.
    β is clipped at ``beta_max`` (default inf = the paper).

    Outputs: x̂2, ξ̂ (second block), D2 f̂s (third block) and
    f̂s = (D2ᵀD2)⁻¹D2ᵀ (third block) (Remark 5).
    """

    def __init__(self, design, dt: float, *, alpha: float = 1000.0, eps: float = 1e-4,
                 gamma: float = 1e-4, beta0: float = 0.1, boundary_layer: float = 0.0,
                 beta_max: float = math.inf, phi=phi_flexible_link):
        for name, v in (("dt", dt), ("alpha", alpha), ("eps", eps), ("gamma", gamma),
                        ("beta0", beta0)):
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"DescriptorSMO: {name} = {v!r}; allowed: finite > 0")
        if not (boundary_layer >= 0 and np.isfinite(boundary_layer)):
            raise ConfigError(f"DescriptorSMO: boundary_layer = {boundary_layer!r}; allowed: >= 0")
        if not beta_max > beta0:
            raise ConfigError(f"DescriptorSMO: beta_max = {beta_max!r}; allowed: > beta0 = {beta0}")
        ts, ds, g = design.ts, design.ds, design.gains
        self.design = design
        self.dt = float(dt)
        self.alpha, self.eps, self.gamma = float(alpha), float(eps), float(gamma)
        self.beta0, self.bl, self.beta_max = float(beta0), float(boundary_layer), float(beta_max)
        self.phi = phi
        self.nm = ts.A4.shape[0]
        self.r = ts.Gamma2.shape[1]
        self.q = ds.Cbar.shape[0]
        self.m1 = ts.m1
        self.nphi = ds.B2bar.shape[1]
        self.ng = ds.Gammabar.shape[1]
        k = float(g["k"][0])
        Az = ds.Sinv @ (ds.A4bar - g["L2"] @ ds.Cbar - k * ds.B2bar @ g["M"] @ ds.Cbar)
        Bw = ds.Sinv @ np.hstack([-ds.G, ds.B1bar, ds.B2bar, ds.Gammabar])
        self.Phi, self.Psi = discretize(Az, self.dt, zoh=Bw)[:2]
        self.Az, self.Bw = Az, Bw
        self.SiL1 = ds.Sinv @ ds.L1
        self.NC = g["N"] @ ds.Cbar
        self.C11inv = np.linalg.inv(ts.C11)
        self.Tinv = ts.Tinv
        self.H = ts.H
        D2 = ts.D2
        self.D2pinv = np.linalg.solve(D2.T @ D2, D2.T)
        nz = ds.S.shape[0]
        # preallocated work and output buffers
        self.z = np.zeros(nz)
        self.xbar = np.zeros(nz)
        self.w = np.zeros(self.q + self.m1 + self.nphi + self.ng)
        self._tmp = np.zeros(nz)
        self._tmp2 = np.zeros(nz)
        self._ns = 0.0
        self.s = np.zeros(self.ng)
        self.nu1 = np.zeros(self.ng)
        self.phi_buf = np.zeros(self.nphi)
        self.yt = np.zeros(self.q + self.m1)
        self.x1 = np.zeros(self.m1)
        self.x12 = np.zeros(self.m1 + self.nm)
        self.xorig = np.zeros(self.Tinv.shape[0])
        self.fs = np.zeros(D2.shape[1])
        self.beta = self.beta0
        self._iy2 = slice(0, self.q)
        self._iy1 = slice(self.q, self.q + self.m1)
        self._iphi = slice(self.q + self.m1, self.q + self.m1 + self.nphi)
        self._inu = slice(self.q + self.m1 + self.nphi, self.w.shape[0])

    # views of the estimate
    @property
    def x2hat(self) -> np.ndarray:
        return self.xbar[: self.nm]

    @property
    def xihat(self) -> np.ndarray:
        return self.xbar[self.nm: self.nm + self.r]

    @property
    def D2fs(self) -> np.ndarray:
        return self.xbar[self.nm + self.r:]

    def _measure(self, y: np.ndarray) -> None:
        """[y1; y2] = H y and x1 = C11^-1 y1 (into preallocated buffers)."""
        np.dot(self.H, y, out=self.yt)
        np.dot(self.C11inv, self.yt[: self.m1], out=self.x1)

    def _post(self) -> None:
        """Estimate, s and nu1 at the current instant; fills w (but phi) for the next step."""
        y2 = self.yt[self.m1:]
        np.dot(self.SiL1, y2, out=self._tmp)
        np.add(self.z, self._tmp, out=self.xbar)
        np.dot(self.NC, self.z, out=self.s)  # s = N (Cbar xbar - y2) = N Cbar z
        ns = math.sqrt(float(self.s @ self.s))
        if self.bl > 0.0:
            np.multiply(self.s, -self.beta, out=self.nu1)
            self.nu1 /= (np.abs(self.s) + self.bl)
        else:
            np.sign(self.s, out=self.nu1)
            self.nu1 *= -self.beta
        self.x12[: self.m1] = self.x1
        self.x12[self.m1:] = self.xbar[: self.nm]
        np.dot(self.Tinv, self.x12, out=self.xorig)
        w = self.w
        w[self._iy2] = y2
        w[self._iy1] = self.yt[: self.m1]
        w[self._inu] = self.nu1
        np.dot(self.D2pinv, self.xbar[self.nm + self.r:], out=self.fs)
        self._ns = ns

    def _adapt(self) -> None:
        ns = self._ns
        if self.beta > self.gamma:
            self.beta += self.dt * self.alpha * ns * (1.0 if ns > self.eps else -1.0)
        else:
            self.beta += self.dt * self.gamma
        # Euler can step past gamma when |s| < eps; (14) keeps beta >= gamma > 0.
        if self.beta < self.gamma:
            self.beta = self.gamma
        elif self.beta > self.beta_max:
            self.beta = self.beta_max

    def reset(self, y0: np.ndarray, xbar0: np.ndarray | None = None) -> None:
        """Start with x̂̄(0) = xbar0 (default 0, the paper's x̂(0) = 0)."""
        self._measure(y0)
        self.beta = self.beta0
        y2 = self.yt[self.m1:]
        np.dot(self.SiL1, y2, out=self._tmp)
        if xbar0 is None:
            np.negative(self._tmp, out=self.z)
        else:
            np.subtract(xbar0, self._tmp, out=self.z)
        self._post()

    def step(self, u_prev: float, y: np.ndarray) -> None:
        """z over [t_{k-1}, t_k] with w held from t_{k-1} (input u_prev), then the estimate at t_k.

        phi is evaluated at the t_{k-1} estimate (x1 = C11^-1 y1, x̂2) with u_prev.
        """
        self.phi(self.xorig, u_prev, self.phi_buf)
        self.w[self._iphi] = self.phi_buf
        np.dot(self.Phi, self.z, out=self._tmp)
        np.dot(self.Psi, self.w, out=self._tmp2)
        np.add(self._tmp, self._tmp2, out=self.z)
        self._adapt()
        self._measure(y)
        self._post()


# Deviations from the paper's eps = 1e-4 / unbounded beta, measured on the
# nominal paper scenario at dt = 1e-3: in discrete time the sliding variable
# chatters with amplitude ~ beta dt |N Cbar S^-1 Gammabar_fs| plus the output
# noise seen through N (std ~4e-3 at 1e-3 rad noise), so |s| never falls
# below 1e-4, law (14) only increases beta, the chattering grows with beta and
# beta ran away (1.6e4 at 20 s, estimates diverged). eps = 0.02 sits above
# both; beta_max = 5 (> the sensor-fault bound ~1.1 the injection must
# dominate) stops the initial transient from pushing beta into that regime.
DEFAULT_SMO_KWARGS = {"eps": 0.02, "beta_max": 5.0}


class FlexibleLinkObserver(Observer):
    """Seed 004's full scheme: descriptor SMO (10)-(14) + adaptive STO (21)-(25).

    At each ``update(t_k, u_{k-1}, y_k)``: the SMO advances over
    [t_{k-1}, t_k] (inputs held at u_{k-1}, measurements of t_{k-1}), then the
    STO advances with the SMO's x̂2 of t_{k-1}; the estimate at t_k uses y_k.

    Estimate: faults {"fa": f̂a (eq. 25), "fs": f̂s (Remark 5)},
    disturbances {"xi": ξ̂}, xhat = T⁻¹[x̂1; x̂2] in (theta_m, omega_m,
    theta_l, omega_l) with x̂1 from the STO (``x1_from="sto"``) or from y1
    (``"y1"``), residuals {"fa": LPF(|f̂a|), "fs": LPF(|f̂s|)} with a first-
    order low-pass of time constant ``residual_tau`` (Euler at dt).

    ``smo_kwargs`` default to ``DEFAULT_SMO_KWARGS`` (eps = 0.02, beta_max = 5;
    see there why these depart from the paper).

    ``u`` is the plant input vector; ``input_index`` picks the motor voltage
    (the nominal plant's ``fault_input`` pseudo input is ignored).
    """

    name = "seed004_smo_sto"
    fault_names = ("fa", "fs")
    disturbance_names = ("xi",)
    residual_names = ("fa", "fs")

    def __init__(self, design, dt: float, *, input_index: int = 0, x1_from: str = "sto",
                 residual_tau: float = 0.05, smo_kwargs: dict | None = None,
                 sto_kwargs: dict | None = None, phi=phi_flexible_link):
        if x1_from not in ("sto", "y1"):
            raise ConfigError(f"FlexibleLinkObserver: x1_from = {x1_from!r}; allowed: 'sto', 'y1'")
        if not (isinstance(input_index, (int, np.integer)) and input_index >= 0):
            raise ConfigError(f"FlexibleLinkObserver: input_index = {input_index!r}; allowed: int >= 0")
        if not (np.isfinite(residual_tau) and residual_tau > 0):
            raise ConfigError(f"FlexibleLinkObserver: residual_tau = {residual_tau!r}; allowed: > 0")
        kw = dict(DEFAULT_SMO_KWARGS)
        kw.update(smo_kwargs or {})
        self.design = design
        self.smo = DescriptorSMO(design, dt, phi=phi, **kw)
        ts = design.ts
        self.sto = SuperTwistingObserver(ts.A1, ts.A2, ts.B1, ts.E1, ts.C11, dt,
                                         **(sto_kwargs or {}))
        self.dt = float(dt)
        self.iu = int(input_index)
        self.x1_from = x1_from
        self.a_res = self.dt / (residual_tau + self.dt)
        self.phi = phi
        self._x12 = np.zeros(ts.m1 + ts.A4.shape[0])
        self._phi = np.zeros(design.ds.B2bar.shape[1])
        self._xo = np.zeros(ts.Tinv.shape[0])
        self.xhat = np.zeros(ts.Tinv.shape[0])
        self.est = Estimate(xhat=self.xhat, faults={"fa": 0.0, "fs": 0.0},
                            disturbances={"xi": 0.0}, residuals={"fa": 0.0, "fs": 0.0})
        self._res_fa = 0.0
        self._res_fs = 0.0
        self._y1_prev = 0.0

    def _fill(self) -> Estimate:
        smo, sto = self.smo, self.sto
        m1 = smo.m1
        if self.x1_from == "sto":
            self._x12[0] = sto.x1
        else:
            self._x12[:m1] = smo.x1
        self._x12[m1:] = smo.x2hat
        np.dot(smo.Tinv, self._x12, out=self.xhat)
        fs = float(smo.fs[0])
        fa = sto.fa
        e = self.est
        e.faults["fa"] = fa
        e.faults["fs"] = fs
        e.disturbances["xi"] = float(smo.xihat[0])
        e.residuals["fa"] = self._res_fa
        e.residuals["fs"] = self._res_fs
        return e

    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray | None = None) -> Estimate:
        """Estimates at t0 from y0 with x̂(0) = 0 (paper); ``u0`` is accepted and unused
        (phi is evaluated with the held input at each update)."""
        y0 = np.asarray(y0, float)
        self.smo.reset(y0)
        self.sto.reset(0.0)
        self._y1_prev = float(self.smo.yt[0])
        self._res_fa = 0.0
        self._res_fs = 0.0
        return self._fill()

    def update(self, t: float, u: np.ndarray, y: np.ndarray) -> Estimate:
        uk = float(u[self.iu])
        smo, sto = self.smo, self.sto
        # STO step uses x2hat and y1 of t_{k-1}: take them before the SMO moves on.
        self._x12[0] = sto.x1
        self._x12[1:] = smo.x2hat
        np.dot(smo.Tinv, self._x12, out=self._xo)
        self.phi(self._xo, uk, self._phi)
        sto.step(self._y1_prev, smo.x2hat, self._phi)
        smo.step(uk, y)
        self._y1_prev = float(smo.yt[0])
        a = self.a_res
        self._res_fa += a * (abs(sto.fa) - self._res_fa)
        self._res_fs += a * (abs(float(smo.fs[0])) - self._res_fs)
        return self._fill()


# -- scenario tables ---------------------------------------------------------------------------

def flexible_link_smo_design(variant: str, delta: float):
    """The LMI design (memoised and cached by ``synthesis.common.lmi_design``)."""
    from mjfault.plants.flexible_link import design_model
    from mjfault.synthesis import design_descriptor_smo

    return design_descriptor_smo(design_model(variant), delta=delta)


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    from mjfault.plants.flexible_link import design_variant

    variant = design_variant(spec.get("design", "auto"), plant_kind, where)
    return variant, flexible_link_smo_design(variant, spec_number(spec, "delta", 0.5, where))


@register_observer("flexible_link_smo", plant="flexible_link", keys={"design", "delta", "residual_tau"},
                   design=_design)
def _build(spec: dict, where: str, context) -> FlexibleLinkObserver:
    """``design`` = "auto" | "paper" | "motor" (``plants.flexible_link.design_variant``),
    ``delta`` (> 0, default 0.5 as in the paper), ``residual_tau`` (s, default 0.05): the
    low-pass of the |f^| residuals."""
    from mjfault.plants.flexible_link import design_variant

    motor = require_input(context, "motor", where)
    variant = design_variant(spec.get("design", "auto"), context.plant_kind, where)
    residual_tau = spec_number(spec, "residual_tau", 0.05, where)
    design = flexible_link_smo_design(variant, spec_number(spec, "delta", 0.5, where))
    observer = FlexibleLinkObserver(design, context.control_dt, input_index=motor,
                                    residual_tau=residual_tau)
    observer.design_variant = variant
    return observer
