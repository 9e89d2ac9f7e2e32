"""Adaptive descriptor sliding-mode observer of seed 004 and the combined observer.

``DescriptorSMO`` estimates x2, the perturbation xi and the sensor fault fs
(eqs. 10-14); ``FlexibleLinkObserver`` runs it together with the adaptive
super-twisting observer (eqs. 21-25) and returns one ``Estimate``.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.design_models.flexible_link import design_model, design_variant
from mjfault.errors import ConfigError
from mjfault.kernels import compiled, dot, matvec, mv
from mjfault.linear import discretize
from mjfault.observers.base import (Estimate, EstimateRows, RowBacked, design_units, register_observer,
                                    require_input, spec_number)
from mjfault.observers.super_twisting import STORows, SuperTwistingObserver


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
        self.nz = nz
        self.nw = self.q + self.m1 + self.nphi + self.ng
        self.nfs = D2.shape[1]
        self._rows = DSMORows([self])
        rows = self._rows
        self.z, self.xbar, self.w, self.s, self.nu1 = rows.z[0], rows.xbar[0], rows.w[0], rows.s[0], rows.nu1[0]
        self.yt, self.x1, self.xorig, self.fs = rows.yt[0], rows.x1[0], rows.xorig[0], rows.fs[0]

    beta = property(lambda self: self._rows.beta.item(0))

    @beta.setter
    def beta(self, value: float) -> None:
        self._rows.beta[0] = value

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

    def reset(self, y0: np.ndarray, xbar0: np.ndarray | None = None) -> None:
        """Start with x̂̄(0) = xbar0 (default 0, the paper's x̂(0) = 0)."""
        self._rows.reset(np.asarray(y0, float).reshape(1, -1), None if xbar0 is None else
                         np.asarray(xbar0, float).reshape(1, -1))

    def step(self, u_prev: float, y: np.ndarray) -> None:
        """z over [t_{k-1}, t_k] with w held from t_{k-1} (input u_prev), then the estimate at t_k.

        phi is evaluated at the t_{k-1} estimate (x1 = C11^-1 y1, x̂2) with u_prev.
        """
        if self.phi is not phi_flexible_link:  # another phi: evaluated here, then the kernel
            buf = np.zeros(self.nphi)
            self.phi(self.xorig, u_prev, buf)
            self._rows.w[0, self._rows.iphi] = buf
            self._rows.step(np.full(1, float(u_prev)), np.asarray(y, float).reshape(1, -1), phi=False)
        else:
            self._rows.step(np.full(1, float(u_prev)), np.asarray(y, float).reshape(1, -1))


class DSMORows:
    """(10)-(14) over rows of runs (one compiled kernel per step): the single SMO is its own row
    (N = 1), a batch stacks the runs'. phi is seed 004's [u, sin(x3)] (``phi_flexible_link``)."""

    _PARAMS = ("alpha", "eps", "gamma", "beta0", "bl", "beta_max", "dt")

    def __init__(self, smos):
        o0 = smos[0]
        shape = ("nm", "r", "q", "m1", "nphi", "ng", "nz", "nw", "nfs")
        if any(getattr(o, k) != getattr(o0, k) for o in smos for k in shape):
            raise ConfigError("DescriptorSMO rows: the runs' observers differ in structure")
        N = len(smos)
        for k in shape:
            setattr(self, k, getattr(o0, k))
        for k in ("Phi", "Psi", "SiL1", "NC", "C11inv", "Tinv", "H", "D2pinv"):
            setattr(self, k, np.stack([getattr(o, k) for o in smos]))
        self.p = np.array([[getattr(o, k) for k in self._PARAMS] for o in smos])
        q, m1, nphi = o0.q, o0.m1, o0.nphi
        self.iphi = slice(q + m1, q + m1 + nphi)
        self.z, self.xbar, self.tmp = (np.zeros((N, o0.nz)) for _ in range(3))
        self.w = np.zeros((N, o0.nw))
        self.s, self.nu1 = np.zeros((N, o0.ng)), np.zeros((N, o0.ng))
        self.yt, self.x1 = np.zeros((N, q + m1)), np.zeros((N, m1))
        self.x12, self.xorig = np.zeros((N, m1 + o0.nm)), np.zeros((N, o0.Tinv.shape[0]))
        self.fs = np.zeros((N, o0.nfs))
        self.beta, self.ns = self.p[:, 3].copy(), np.zeros(N)

    def _args(self):
        return (self.Phi, self.Psi, self.SiL1, self.NC, self.C11inv, self.Tinv, self.H, self.D2pinv, self.p,
                self.nm, self.r, self.q, self.m1, self.nphi, self.z, self.xbar, self.tmp, self.w, self.s,
                self.nu1, self.yt, self.x1, self.x12, self.xorig, self.fs, self.beta, self.ns)

    def reset(self, y0, xbar0=None) -> None:
        start = np.zeros_like(self.z) if xbar0 is None else xbar0
        self.beta[:] = self.p[:, 3]
        _dsmo_rows(*self._args(), np.zeros(self.z.shape[0]), y0, start, 0)

    def step(self, u_prev, y, phi: bool = True) -> None:
        _dsmo_rows(*self._args(), u_prev, y, self.z, 1 if phi else 2)


@compiled
def _dsmo_rows(Phi, Psi, SiL1, NC, C11inv, Tinv, H, D2pinv, p, nm, rr, q, m1, nphi, z, xbar, tmp, w, s, nu1,
               yt, x1, x12, xorig, fs, beta, ns, u_prev, y, start, mode):
    """Every row's SMO: ``mode`` 0 the start (z = start - S^-1 L1 y2), 1 a step with phi =
    [u, sin(x3)] of the previous estimate, 2 a step with phi already in w; then measure y and
    post (s, nu1 (12), w for the next step, fhat_s)."""
    N, nz = z.shape[0], z.shape[1]
    for r in range(N):
        alpha, eps, gamma, bl, beta_max, dt = p[r, 0], p[r, 1], p[r, 2], p[r, 4], p[r, 5], p[r, 6]
        if mode != 0:
            if mode == 1:
                w[r, q + m1] = u_prev[r]
                w[r, q + m1 + 1] = math.sin(xorig[r, 2])
            for i in range(nz):
                tmp[r, i] = dot(Phi[r, i], z[r]) + dot(Psi[r, i], w[r])
            for i in range(nz):
                z[r, i] = tmp[r, i]
            # (14), Euler, kept in [gamma, beta_max]
            nsr, bt = ns[r], beta[r]
            if bt > gamma:
                bt += dt * alpha * nsr * (1.0 if nsr > eps else -1.0)
            else:
                bt += dt * gamma
            if bt < gamma:
                bt = gamma
            elif bt > beta_max:
                bt = beta_max
            beta[r] = bt
        # measure: [y1; y2] = H y, x1 = C11^-1 y1
        mv(H[r], y[r], yt[r])
        mv(C11inv[r], yt[r, :m1], x1[r])
        mv(SiL1[r], yt[r, m1:], tmp[r])  # S^-1 L1 y2
        if mode == 0:
            for i in range(nz):
                z[r, i] = start[r, i] - tmp[r, i]
        for i in range(nz):
            xbar[r, i] = z[r, i] + tmp[r, i]
        # post: s = N Cbar z, ||s||, nu1 (12)
        mv(NC[r], z[r], s[r])
        for i in range(s.shape[1]):
            si = s[r, i]
            if bl > 0.0:
                nu1[r, i] = si * -beta[r] / (abs(si) + bl)
            else:
                sign = si if si != si else (1.0 if si > 0.0 else (-1.0 if si < 0.0 else 0.0))
                nu1[r, i] = sign * -beta[r]
        for i in range(m1):
            x12[r, i] = x1[r, i]
        for i in range(nm):
            x12[r, m1 + i] = xbar[r, i]
        mv(Tinv[r], x12[r], xorig[r])
        for i in range(q):
            w[r, i] = yt[r, m1 + i]
        for i in range(m1):
            w[r, q + i] = yt[r, i]
        for i in range(s.shape[1]):
            w[r, q + m1 + nphi + i] = nu1[r, i]
        mv(D2pinv[r], xbar[r, nm + rr:], fs[r])
        ns[r] = math.sqrt(dot(s[r], s[r]))


# Deviations from the paper's eps = 1e-4 / unbounded beta, measured on the
# nominal paper scenario at dt = 1e-3: in discrete time the sliding variable
# chatters with amplitude ~ beta dt |N Cbar S^-1 Gammabar_fs| plus the output
# noise seen through N (std ~4e-3 at 1e-3 rad noise), so |s| never falls
# below 1e-4, law (14) only increases beta, the chattering grows with beta and
# beta ran away (1.6e4 at 20 s, estimates diverged). eps = 0.02 sits above
# both; beta_max = 5 (> the sensor-fault bound ~1.1 the injection must
# dominate) stops the initial transient from pushing beta into that regime.
DEFAULT_SMO_KWARGS = {"eps": 0.02, "beta_max": 5.0}


class FlexibleLinkObserver(RowBacked):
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
        self._rows = FlexRows([self], self.smo._rows, self.sto._rows)
        self.xhat = self._rows.xhat[0]
        self.est = Estimate(xhat=self.xhat, faults={"fa": 0.0, "fs": 0.0},
                            disturbances={"xi": 0.0}, residuals={"fa": 0.0, "fs": 0.0})

    def _fill(self) -> Estimate:
        rows, e = self._rows, self.est
        e.faults["fa"] = rows.fa.item(0)
        e.faults["fs"] = rows.fs.item(0)
        e.disturbances["xi"] = rows.xi.item(0)
        e.residuals["fa"] = rows.res_fa.item(0)
        e.residuals["fs"] = rows.res_fs.item(0)
        return e

    def reset(self, t0: float, y0: np.ndarray, u0: np.ndarray | None = None) -> Estimate:
        """Estimates at t0 from y0 with x̂(0) = 0 (paper); ``u0`` is accepted and unused
        (phi is evaluated with the held input at each update)."""
        self._rows.reset(t0, np.asarray(y0, float).reshape(1, -1))
        return self._fill()

    @classmethod
    def rows(cls, observers):
        if any(o.phi is not phi_flexible_link for o in observers):
            return "a FlexibleLinkObserver with another phi has no batched update"
        return FlexRows(observers)


@compiled
def _phi_rows(xo, u, out):
    """phi_flexible_link of every row: [u, sin(x3)]."""
    for r in range(xo.shape[0]):
        out[r, 0] = u[r]
        out[r, 1] = math.sin(xo[r, 2])


class FlexRows:
    """The SMO + STO scheme above over rows of runs (the SMO's and STO's rows, the composition
    here): the single observer is its own row (N = 1), a batch stacks the runs'."""

    def __init__(self, observers, smo_rows=None, sto_rows=None):
        o0 = observers[0]
        if any((o.x1_from, o.iu) != (o0.x1_from, o0.iu) for o in observers):
            raise ConfigError("FlexibleLinkObserver rows: the runs' observers differ in structure")
        self.smo = smo_rows or DSMORows([o.smo for o in observers])
        self.sto = sto_rows or STORows([o.sto for o in observers])
        N, nm, m1 = len(observers), o0.smo.nm, o0.smo.m1
        self.nm, self.m1, self.iu, self.x1_from = nm, m1, o0.iu, o0.x1_from
        self.Tinv = np.stack([o.smo.Tinv for o in observers])
        self.a_res = np.array([o.a_res for o in observers])
        self.x12, self.xo = np.zeros((N, m1 + nm)), np.zeros((N, self.Tinv.shape[1]))
        self.phi = np.zeros((N, o0.smo.nphi))
        self.xhat = np.zeros((N, self.Tinv.shape[1]))
        self.y1_prev, self.res_fa, self.res_fs, self.fa, self.fs, self.xi = (np.zeros(N) for _ in range(6))
        self.est = EstimateRows(xhat=self.xhat, faults={"fa": self.fa, "fs": self.fs},
                                disturbances={"xi": self.xi}, residuals={"fa": self.res_fa, "fs": self.res_fs})

    def _fill(self) -> EstimateRows:
        smo, sto, m1 = self.smo, self.sto, self.m1
        if self.x1_from == "sto":
            self.x12[:, 0] = sto.x1
        else:
            self.x12[:, :m1] = smo.x1
        self.x12[:, m1:] = smo.xbar[:, :self.nm]
        matvec(self.Tinv, self.x12, self.xhat)
        self.fs[:] = smo.fs[:, 0]
        self.fa[:] = sto.fa
        self.xi[:] = smo.xbar[:, self.nm]
        return self.est

    def reset(self, t0: float, y) -> EstimateRows:
        self.smo.reset(y)
        self.sto.reset(np.zeros(y.shape[0]))
        self.y1_prev[:] = self.smo.yt[:, 0]
        self.res_fa[:] = self.res_fs[:] = 0.0
        return self._fill()

    def update(self, t: float, u, y) -> EstimateRows:
        smo, sto = self.smo, self.sto
        uk = u[:, self.iu].copy()
        # the STO step uses x2hat and y1 of t_{k-1}: taken before the SMO moves on
        self.x12[:, 0] = sto.x1
        self.x12[:, 1:] = smo.xbar[:, :self.nm]
        matvec(self.Tinv, self.x12, self.xo)
        _phi_rows(self.xo, uk, self.phi)
        sto.step(self.y1_prev, smo.xbar[:, :self.nm], self.phi)
        smo.step(uk, y)
        self.y1_prev[:] = smo.yt[:, 0]
        self.res_fa += self.a_res * (np.abs(sto.fa) - self.res_fa)
        self.res_fs += self.a_res * (np.abs(smo.fs[:, 0]) - self.res_fs)
        return self._fill()


# -- scenario tables ---------------------------------------------------------------------------

def flexible_link_smo_design(variant: str, delta: float):
    """The LMI design (memoised and cached by ``synthesis.common.lmi_design``)."""
    from mjfault.synthesis import design_descriptor_smo

    return design_descriptor_smo(design_model(variant), delta=delta)


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    variant = design_variant(spec.get("design", "auto"), plant_kind, where)
    return variant, flexible_link_smo_design(variant, spec_number(spec, "delta", 0.5, where))


@register_observer("flexible_link_smo", plant="flexible_link", keys={"design", "delta", "residual_tau"},
                   design=_design)
def _build(spec: dict, where: str, context) -> FlexibleLinkObserver:
    """``design`` = "auto" | "paper" | "motor" (``design_models.flexible_link.design_variant``),
    ``delta`` (> 0, default 0.5 as in the paper), ``residual_tau`` (s, default 0.05): the
    low-pass of the |f^| residuals."""
    motor = require_input(context, "motor", where)
    variant = design_variant(spec.get("design", "auto"), context.plant_kind, where)
    residual_tau = spec_number(spec, "residual_tau", 0.05, where)
    design = flexible_link_smo_design(variant, spec_number(spec, "delta", 0.5, where))
    observer = FlexibleLinkObserver(design, context.control_dt, input_index=motor,
                                    residual_tau=residual_tau)
    observer.design_variant = variant
    observer.units = design_units(design_model(variant).linear, {"fa": "fa", "fs": "fs", "xi": "xi"})
    return observer
