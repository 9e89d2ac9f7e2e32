"""Adaptive super-twisting observer for the actuator fault (seed 004, section 3.2).

Runs on subsystem (5) of seed 004 with x2 supplied by the descriptor SMO.
"""

from __future__ import annotations

import math

import numpy as np

from mjfault.errors import ConfigError
from mjfault.kernels import compiled, dot


class SuperTwistingObserver:
    """Eqs. (21)-(23) and (25) of seed 004_429384d5be43a514.txt, for m1 = 1.

    .. math::

        \\dot{\\hat x}_1 = A_1 \\hat x_1 + A_2 \\hat x_2 + B_1 \\phi(\\hat x_1, \\hat x_2, u)
                          + \\nu_2 \\quad (21)

        \\nu_2 = -k_1 \\lceil e_1 \\rfloor^{1/2} + v, \\quad
        \\dot v = -k_2 \\,\\mathrm{sign}(e_1), \\quad e_1 = \\hat x_1 - C_{11}^{-1} y_1
        \\quad (22)

        \\dot k_1 = \\omega_1 \\,\\mathrm{sign}(|e_1| - \\varepsilon_1) \\text{ if } k_1 > \\alpha_m,
        \\ \\omega_2 \\text{ otherwise}; \\quad k_2 = \\lambda k_1 \\quad (23)

        \\hat f_a = E_1^{-1} v \\quad (25)

    Interpretation (the paper writes ``k2 * int sign``): with a time-varying
    k2 we integrate ``k2 * sign`` (the adaptive super-twisting of its ref.
    [27]); for constant k2 both readings agree, and ours does not rescale the
    whole past of the integral when k1 adapts.

    Discrete time: explicit Euler at ``dt`` with the injection evaluated at
    the previous instant (consistent with the previous estimate). ``lam``
    (the paper's omega3, not printed) defaults to 2.0 -- see the module
    report: with k1 saturating near its initial value, k2 must exceed the
    derivative bound of E1 fa + A2 e2 (about 6 for the paper profile).
    """

    def __init__(self, A1, A2, B1, E1, C11, dt: float, *, omega1: float = 0.5,
                 omega2: float = 0.4, eps1: float = 1e-4, alpha_m: float = 0.1,
                 lam: float = 2.0, k1_0: float = 5.0, k1_max: float = math.inf):
        A1, A2, B1, E1, C11 = (np.atleast_2d(np.asarray(a, float)) for a in (A1, A2, B1, E1, C11))
        if A1.shape != (1, 1) or E1.shape != (1, 1) or C11.shape != (1, 1):
            raise ConfigError(f"SuperTwistingObserver: m1 must be 1 (A1 {A1.shape}, E1 {E1.shape})")
        for name, v in (("dt", dt), ("omega1", omega1), ("omega2", omega2), ("eps1", eps1),
                        ("alpha_m", alpha_m), ("lam", lam), ("k1_0", k1_0)):
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"SuperTwistingObserver: {name} = {v!r}; allowed: finite > 0")
        if not k1_max > k1_0:
            raise ConfigError(f"SuperTwistingObserver: k1_max = {k1_max!r}; allowed: > k1_0 = {k1_0}")
        self.dt = float(dt)
        self.a1 = float(A1[0, 0])
        self.A2 = A2[0].copy()
        self.B1 = B1[0].copy()
        self.e1inv = 1.0 / float(E1[0, 0])
        self.c11inv = 1.0 / float(C11[0, 0])
        self.omega1, self.omega2, self.eps1 = float(omega1), float(omega2), float(eps1)
        self.alpha_m, self.lam, self.k1_0, self.k1_max = float(alpha_m), float(lam), float(k1_0), float(k1_max)
        self._rows = STORows([self])
        self.reset(0.0)

    # the state lives in the rows (N = 1)
    x1 = property(lambda self: self._rows.x1.item(0))
    v = property(lambda self: self._rows.v.item(0))
    k1 = property(lambda self: self._rows.k1.item(0))
    e1 = property(lambda self: self._rows.e1.item(0))
    fa = property(lambda self: self._rows.fa.item(0))

    def reset(self, x1_0: float = 0.0) -> None:
        self._rows.reset(np.full(1, float(x1_0)))

    def step(self, y1: float, x2hat: np.ndarray, phi: np.ndarray) -> float:
        """Advance by dt using the estimates and measurement of the previous instant.

        ``y1`` is the measurement at that instant, ``x2hat`` the SMO estimate,
        ``phi`` = phi(xhat1, xhat2, u) (the caller evaluates it). Returns fhat_a.
        """
        self._rows.step(np.full(1, float(y1)), np.asarray(x2hat, float).reshape(1, -1),
                        np.asarray(phi, float).reshape(1, -1))
        return self.fa


class STORows:
    """(21)-(23), (25) over rows of runs (one compiled kernel): the single observer is its own
    row (N = 1), a batch stacks the runs'."""

    _PARAMS = ("a1", "e1inv", "c11inv", "omega1", "omega2", "eps1", "alpha_m", "lam", "k1_0", "k1_max", "dt")

    def __init__(self, observers):
        o0 = observers[0]
        if any(o.A2.shape != o0.A2.shape or o.B1.shape != o0.B1.shape for o in observers):
            raise ConfigError("SuperTwistingObserver rows: the runs' observers differ in structure")
        N = len(observers)
        self.p = np.array([[getattr(o, k) for k in self._PARAMS] for o in observers])
        self.A2, self.B1 = np.stack([o.A2 for o in observers]), np.stack([o.B1 for o in observers])
        self.x1, self.v, self.k1, self.e1, self.fa = (np.zeros(N) for _ in range(5))

    def reset(self, x1_0) -> None:
        self.x1[:] = x1_0
        self.v[:] = 0.0
        self.k1[:] = self.p[:, 8]
        self.e1[:] = 0.0
        self.fa[:] = 0.0

    def step(self, y1, x2hat, phi) -> None:
        _sto_rows(self.p, self.A2, self.B1, self.x1, self.v, self.k1, self.e1, self.fa, y1, x2hat, phi)


@compiled
def _sto_rows(p, A2, B1, x1, v, k1s, e1s, fa, y1, x2hat, phi):
    """Every row's explicit Euler step of the STO, the injection at the previous instant."""
    for r in range(x1.shape[0]):
        a1, e1inv, c11inv, omega1, omega2, eps1, alpha_m, lam, k1_max, dt = (
            p[r, 0], p[r, 1], p[r, 2], p[r, 3], p[r, 4], p[r, 5], p[r, 6], p[r, 7], p[r, 9], p[r, 10])
        e1 = x1[r] - c11inv * y1[r]
        sg = 1.0 if e1 > 0.0 else (-1.0 if e1 < 0.0 else 0.0)
        k1 = k1s[r]
        nu2 = -k1 * math.sqrt(abs(e1)) * sg + v[r]
        dx1 = a1 * x1[r] + dot(A2[r], x2hat[r]) + dot(B1[r], phi[r]) + nu2
        x1[r] += dt * dx1
        v[r] -= dt * lam * k1 * sg
        if k1 > alpha_m:
            k1 += dt * omega1 * (1.0 if abs(e1) > eps1 else -1.0)
        else:
            k1 += dt * omega2
        k1s[r] = k1 if not k1_max < k1 else k1_max
        e1s[r] = e1
        fa[r] = e1inv * v[r]
