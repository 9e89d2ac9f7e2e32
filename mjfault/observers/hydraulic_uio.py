"""Runtime unknown-input observer of seed 000 (position/velocity sensor faults).

Built from :func:`mjfault.synthesis.hydraulic_uio.design_hydraulic_uio`.
"""

from __future__ import annotations

import math


import numpy as np

from mjfault.design_models.hydraulic_slider import (LOAD_PRESSURE, OUTPUT_NAMES, STATE_NAMES, design_model,
                                                    design_variant)
from mjfault.errors import ConfigError
from mjfault.kernels import compiled, dot
from mjfault.observers.base import (Estimate, EstimateRows, RowBacked, Selecting, design_units,
                                    register_observer, row_form_of, require_input)
from mjfault.linear import discretize


class HydraulicUIO(RowBacked):
    """UIO (53) of seed ``000_8930b98878fd397e.txt`` on the augmented descriptor system (52).

    .. math::

        \\dot{\\bar z} = A_e\\bar z + (A_e H + K)\\bar y + G\\bar\\Theta u, \\qquad
        \\hat\\chi = \\bar z + H\\bar y, \\qquad A_e = G\\bar\\Phi - K\\bar Y

    (53) with M = G Phibar, N = Thetabar, f = 0 (linear design model (8)). With the
    paper's G = [[I, 0], [-Y, 0]], H = [0; I] one has Ybar G = 0, so (53) is *exactly*

    .. math::

        \\dot{\\hat x} = \\Phi\\hat x + \\Theta u + K_1\\varepsilon, \\qquad
        \\dot\\varepsilon = -(YK_1 + K_2)\\varepsilon, \\qquad
        \\hat f_s = y - Y\\hat x - \\varepsilon, \\qquad \\varepsilon = y - \\bar Y\\hat\\chi

    for every measurement signal y (eps = -Ybar z). Discretisation: exact zero-order
    hold of u_{k-1} for the pair [xhat; eps] -- no approximation at all, and no y held
    over the step (holding y in the z form costs O(||Ky|| ydot dt) ~ 1 at dt = 1e-3).
    The estimate at t_k uses y_k.

    Estimate: ``xhat`` = chi_hat[:n] (position, velocity), ``faults`` =
    {fault_names[i]: fhat_s[i]} (default ``("fs_position", "fs_velocity")``, the order of
    Y's rows), residuals:

    * ``"output"``: ||y - Ybar chi_hat|| -- eq. (81) with the UIO's yhat. With the
      paper's G, H this error obeys e_y' = -(Y K1 + K2) e_y (autonomous): it decays to
      the discretisation level whatever the faults, so it cannot detect them.
    * ``"sensor"``: ||y - Y xhat|| = ||S fhat_s||: eq. (81) with the fault-free output
      estimate Y xhat, the residual the FTC switch of section 5.1 can use.
    * one entry per fault name: |fhat_s[i]|.
    """

    name = "seed000_uio"
    residual_names = ("output", "sensor")

    def __init__(self, design, dt: float, *,
                 fault_names: tuple[str, ...] = ("fs_position", "fs_velocity")):
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigError(f"HydraulicUIO: dt = {dt!r}; allowed: finite > 0")
        self.design = design
        n, s = design.n, design.s
        if len(fault_names) != s or len(set(fault_names)) != s:
            raise ConfigError(f"HydraulicUIO: fault_names = {fault_names!r}; allowed: {s} "
                              "distinct names (one per sensor)")
        g = design.gains
        self.n, self.s = n, s
        self.p = g["Ybar"].shape[0]
        self.q = g["GTheta"].shape[1]
        self.dt = float(dt)
        self.fault_names = tuple(str(f) for f in fault_names)
        self.residual_names = ("output", "sensor") + self.fault_names
        K = g["K"]
        Y = g["Ybar"][:, :n]
        K1, K2 = K[:n], K[n:]
        Phi = g["Ae"][:n, :n] + K1 @ Y  # top-left block of G Phibar
        Theta = g["GTheta"][:n]
        # exact: [xhat; eps]' = [[Phi, K1], [0, -(Y K1 + K2)]] [xhat; eps] + [Theta; 0] u
        Aa = np.block([[Phi, K1], [np.zeros((self.p, n)), -(Y @ K1 + K2)]])
        Ba = np.vstack([Theta, np.zeros((self.p, self.q))])
        self.Ad, self.Bd = discretize(Aa, self.dt, zoh=Ba)[:2]
        self.H = g["H"].copy()
        self.Ybar = g["Ybar"].copy()
        self.Y = self.Ybar[:, :n].copy()
        self._rows = UIORows([self])
        self.chi = self._rows.chi[0]
        self.xhat = self.chi[:n]
        self.fs = self.chi[n:]
        self.est = Estimate(xhat=self.xhat, faults={f: 0.0 for f in self.fault_names},
                            residuals={r: 0.0 for r in self.residual_names})

    @property
    def xe(self) -> np.ndarray:
        """[xhat; eps], the exact-discretisation state."""
        return self._rows.xe[0]

    def _fill(self) -> Estimate:
        rows, est = self._rows, self.est
        est.residuals["output"] = rows.res_out.item(0)
        est.residuals["sensor"] = rows.res_sensor.item(0)
        for i, f in enumerate(self.fault_names):
            v = self.fs.item(i)
            est.faults[f] = v
            est.residuals[f] = abs(v)
        return est

    def reset(self, t0: float, y0: np.ndarray, xhat0: np.ndarray | None = None) -> Estimate:
        """chi_hat(t0) = [xhat0; 0] (xhat0 default 0: the paper's zero initial estimate),
        so eps(t0) = y0 - Y xhat0."""
        y0 = np.asarray(y0, float)
        if y0.shape != (self.p,):
            raise ConfigError(f"HydraulicUIO.reset: y0 has shape {y0.shape}; allowed: ({self.p},)")
        x0 = None if xhat0 is None else np.asarray(xhat0, float)[None]
        self._rows.reset(t0, y0[None], x0)
        return self._fill()


@row_form_of(HydraulicUIO)
class UIORows:
    """The exact step of [xhat; eps] and the estimates of (53) over rows of runs: the single
    observer is its own row (N = 1), a batch stacks the runs'."""

    def __init__(self, uios):
        o0 = uios[0]
        if any((o.n, o.s, o.p, o.q, o.fault_names) != (o0.n, o0.s, o0.p, o0.q, o0.fault_names) for o in uios):
            raise ConfigError("HydraulicUIO rows: the runs' observers differ in structure")
        N, n, p, q = len(uios), o0.n, o0.p, o0.q
        self.n, self.q = n, q
        self.Ad, self.Bd, self.Y = (np.stack([getattr(o, k) for o in uios]) for k in ("Ad", "Bd", "Y"))
        self.xe, self.tmp = np.zeros((N, n + p)), np.zeros((N, n + p))
        self.w = np.zeros((N, q))
        self.chi = np.zeros((N, n + o0.s))
        self.es = np.zeros((N, p))
        self.res_out, self.res_sensor, self.res_f = np.zeros(N), np.zeros(N), np.zeros((N, o0.s))
        fs = self.chi[:, n:]
        residuals = {"output": self.res_out, "sensor": self.res_sensor}
        residuals.update({f: self.res_f[:, i] for i, f in enumerate(o0.fault_names)})
        self.est = EstimateRows(xhat=self.chi[:, :n], faults={f: fs[:, i] for i, f in enumerate(o0.fault_names)},
                                residuals=residuals)
        self._names = o0.fault_names

    def _args(self):
        return (self.Ad, self.Bd, self.Y, self.xe, self.tmp, self.chi, self.es, self.res_out, self.res_sensor,
                self.res_f, self.n)

    def reset(self, t0: float, y0, x0=None) -> EstimateRows:
        self.xe[:] = 0.0
        if x0 is not None:
            self.xe[:, :self.n] = x0
        _uio_rows(*self._args(), self.w, y0, True)
        return self.est

    def update(self, t: float, u, y) -> EstimateRows:
        self.w[:] = u[:, :self.q]
        _uio_rows(*self._args(), self.w, y, False)
        return self.est


@compiled
def _uio_rows(Ad, Bd, Y, xe, tmp, chi, es, res_out, res_sensor, res_f, n, w, y, first):
    """Every row's exact step of [xhat; eps] (or, ``first``, eps(t0) = y0 - Y xhat0), then the
    estimates of (53): fhat_s = y - Y xhat - eps and the residuals, in a fixed order."""
    N, ne, p = xe.shape[0], xe.shape[1], y.shape[1]
    for r in range(N):
        if first:
            for i in range(p):
                xe[r, n + i] = y[r, i] - dot(Y[r, i], xe[r, :n])
        else:
            for i in range(ne):
                tmp[r, i] = dot(Ad[r, i], xe[r]) + dot(Bd[r, i], w[r])
            for i in range(ne):
                xe[r, i] = tmp[r, i]
        for i in range(n):
            chi[r, i] = xe[r, i]
        for i in range(p):
            es[r, i] = y[r, i] - dot(Y[r, i], chi[r, :n])  # y - Y xhat = fhat_s + eps
            f = es[r, i] - xe[r, n + i]  # fhat_s = y - Y xhat - eps
            chi[r, n + i] = f
            res_f[r, i] = abs(f)
        res_out[r] = math.sqrt(dot(xe[r, n:], xe[r, n:]))
        res_sensor[r] = math.sqrt(dot(es[r], es[r]))


# -- scenario tables ---------------------------------------------------------------------------

def hydraulic_uio_design(variant: str):
    """The LMI design (memoised and cached by ``synthesis.common.lmi_design``)."""
    from mjfault.synthesis import design_hydraulic_uio

    return design_hydraulic_uio(design_model(variant))


def _design(spec: dict, where: str, plant_kind: str, identify=None):
    variant = design_variant(spec.get("design", "auto"), plant_kind, where)
    return variant, hydraulic_uio_design(variant)


@register_observer("hydraulic_uio", plant="hydraulic_slider", keys={"design", "faults"}, design=_design)
def _build(spec: dict, where: str, context) -> Selecting:
    """``design`` as for ``hydraulic_smo``, ``faults`` = names of the position and velocity
    sensor faults (default ["fp", "fv"])."""
    index = require_input(context, LOAD_PRESSURE, where)
    variant = design_variant(spec.get("design", "auto"), context.plant_kind, where)
    faults = spec.get("faults", ["fp", "fv"])
    if not isinstance(faults, list) or not all(
            isinstance(f, str) and f and "/" not in f and f not in ("output", "sensor") for f in faults):
        raise ConfigError(f"{where}: key 'faults' = {faults!r}: expected a list of fault names without '/', "
                          "not 'output' or 'sensor' (the residuals')")
    observer = Selecting(HydraulicUIO(hydraulic_uio_design(variant), context.control_dt,
                                      fault_names=tuple(faults)), index, context,
                         OUTPUT_NAMES, STATE_NAMES, where)
    observer.design_variant = variant
    # Y's rows are (position, velocity): the sensor faults fp, fv of the design model
    observer.units = design_units(design_model(variant).linear, dict(zip(faults, ("fp", "fv"))),
                                  {"output": None, "sensor": None})
    return observer
