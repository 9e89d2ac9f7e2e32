"""Adaptive descriptor sliding-mode observer design (seed 004_429384d5be43a514.txt).

Three steps, each a pure function:

1. :func:`transform_system` -- coordinate changes (3)-(4) into the
   subsystems (5)-(6), generic in E, C, D (after a permutation of states and
   outputs chosen so that E1 and C11 are invertible and y1 is fault free),
   with the checks of Assumptions 1-2 and Lemma 2.
2. :func:`descriptor_form` -- the descriptor system (9) with L1 and S of
   Lemma 1.
3. :func:`design_descriptor_smo` -- the LMIs (16) with the equalities (15)
   relaxed as in Remark 4 / eq. (20), solved with cvxpy + Clarabel, the gain
   k of (17), and a numpy recheck of everything.

Why (15) is relaxed for B2 and not for Gamma: in the error dynamics (18) only
the columns of B2 that multiply a state-dependent entry of phi matter
(phi = [u, sin x3]: u is known, so phi(xhat) - phi(x) = [0, sin xhat3 -
sin x3]). For the flexible link, the sin column of B2bar and the two columns
of Gammabar span a 3-dimensional image of P S^-1 [b Gammabar], while
C^T [m^T N^T] has rank <= p - m1 = 2: the three equalities cannot hold at
once for any P > 0. Gammabar alone can be matched exactly (the classical
sliding-mode matching condition), so the design imposes
Gammabar^T S^-T P = N Cbar exactly and minimises rho1 of (20) for the
nonlinear column; the leftover R = b^T S^-T P - m Cbar is then dominated in
the Lyapunov derivative by the choice of k (see :func:`k_condition`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.synthesis.common import (
    Design,
    LMIProblem,
    Recheck,
    lmi_design,
    lmi_margin,
    pbh_detectable,
    require_small,
    residual_norm,
    scale_of,
    solve_lmi,
    spectral_abscissa,
    sym,
)

_RANK_TOL = 1e-9


def _rank(M: np.ndarray) -> int:
    M = np.atleast_2d(M)
    if M.size == 0:
        return 0
    return int(np.linalg.matrix_rank(M, tol=_RANK_TOL * max(1.0, np.abs(M).max()) * max(M.shape)))


def _perm(first: tuple[int, ...], n: int) -> np.ndarray:
    """Permutation matrix Pm with (Pm v)[:len(first)] = v[first], the rest in order."""
    order = list(first) + [i for i in range(n) if i not in first]
    Pm = np.zeros((n, n))
    Pm[np.arange(n), order] = 1.0
    return Pm


@dataclass(frozen=True)
class TransformedSystem:
    """The subsystems (5)-(6) of seed 004 and the maps into them.

    ``[x1; x2] = T x`` and ``[y1; y2] = H y`` (T and H include the
    permutations). ``state_rows`` / ``output_rows`` are the original indices
    that became x1 / y1. ``lipschitz`` bounds phi's Lipschitz constant in x2
    for known x1 (eq. 7).
    """

    T: np.ndarray
    Tinv: np.ndarray
    H: np.ndarray
    A1: np.ndarray
    A2: np.ndarray
    A3: np.ndarray
    A4: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    E1: np.ndarray
    Gamma2: np.ndarray
    C11: np.ndarray
    C3: np.ndarray
    D2: np.ndarray
    state_rows: tuple[int, ...]
    output_rows: tuple[int, ...]
    lipschitz: float
    gamma1_norm: float

    @property
    def m1(self) -> int:
        return self.E1.shape[0]


def _transform_with(model, rows, outs) -> tuple[TransformedSystem | None, str]:
    """Transformation (3)-(4) for one choice of x1 rows / y1 outputs, or (None, why not)."""
    A, B, E, G, C, D = model.A, model.B, model.E, model.Gamma, model.C, model.D
    n, m1 = E.shape
    p = C.shape[0]
    Ps, Po = _perm(rows, n), _perm(outs, p)
    Ap, Bp, Ep, Gp = Ps @ A @ Ps.T, Ps @ B, Ps @ E, Ps @ G
    Cp, Dp = Po @ C @ Ps.T, Po @ D
    E1, E2 = Ep[:m1], Ep[m1:]
    if _rank(E1) < m1:
        return None, f"E1 = E[{rows}] is singular"
    if np.abs(Dp[:m1]).max(initial=0.0) > 0.0:
        return None, f"outputs {outs} carry the sensor fault (D rows nonzero)"
    E1i = np.linalg.inv(E1)
    T1 = np.block([[np.eye(m1), np.zeros((m1, n - m1))], [-E2 @ E1i, np.eye(n - m1)]])
    T1i = np.block([[np.eye(m1), np.zeros((m1, n - m1))], [E2 @ E1i, np.eye(n - m1)]])
    CT = Cp @ T1i
    C11, C12, C21, C22 = CT[:m1, :m1], CT[m1:, :m1], CT[:m1, m1:], CT[m1:, m1:]
    if _rank(C11) < m1:
        return None, f"C11 (outputs {outs} on x1) is singular"
    C11i = np.linalg.inv(C11)
    T2 = np.block([[np.eye(m1), C11i @ C21], [np.zeros((n - m1, m1)), np.eye(n - m1)]])
    H = np.block([[np.eye(m1), np.zeros((m1, p - m1))], [-C12 @ C11i, np.eye(p - m1)]]) @ Po
    T = T2 @ T1 @ Ps
    Ti = np.linalg.inv(T)
    At, Bt, Et, Gt = T @ A @ Ti, T @ B, T @ E, T @ G
    Ct, Dt = H @ C @ Ti, H @ D
    gamma1 = float(np.abs(Gt[:m1]).max(initial=0.0))
    scale = max(1.0, float(np.abs(Gt).max()))
    if gamma1 > 1e-9 * scale:
        return None, f"Gamma1 = {Gt[:m1].ravel()} != 0 (Assumption 2 fails for x1 = rows {rows})"
    # Structural zeros that (5)-(6) rely on; they hold by construction, a
    # violation would be a numerical problem worth refusing.
    for name, blk in (("TE lower", Et[m1:]), ("HCT^-1 off-diagonal", np.r_[Ct[:m1, m1:].ravel(),
                                                                        Ct[m1:, :m1].ravel()]),
                      ("HD upper", Dt[:m1])):
        if np.abs(blk).max(initial=0.0) > 1e-9 * max(1.0, np.abs(A).max()):
            return None, f"{name} not zero ({np.abs(blk).max():.2e})"
    # phi depends on x through Tinv; with x1 known, |dphi| <= L_Phi ||Tinv[:, m1:]|| |dx2|.
    lip = float(model.lipschitz * np.linalg.norm(Ti[:, m1:], 2))
    ts = TransformedSystem(
        T=T, Tinv=Ti, H=H,
        A1=At[:m1, :m1], A2=At[:m1, m1:], A3=At[m1:, :m1], A4=At[m1:, m1:],
        B1=Bt[:m1], B2=Bt[m1:], E1=Et[:m1], Gamma2=Gt[m1:],
        C11=Ct[:m1, :m1], C3=Ct[m1:, m1:], D2=Dt[m1:],
        state_rows=tuple(int(i) for i in rows), output_rows=tuple(int(j) for j in outs),
        lipschitz=lip, gamma1_norm=gamma1,
    )
    return ts, ""


def check_assumptions(model, ts: TransformedSystem, delta: float) -> None:
    """Assumption 1 (a), (b), (d), the detectability behind 1(c) and Lemma 2.

    1(c) is checked in the transformed coordinates, where
    rank [[sI - A, E], [C, 0]] = 2 m1 + rank [[sI - A4], [C3]], i.e. it is the
    detectability of (A4, C3); its second part is the rank condition of
    Lemma 2, rank [[delta I + A4, Gamma2], [C3, 0]] = n - m1 + r.
    """
    E, D, G, C = model.E, model.D, model.Gamma, model.C
    n, m1 = E.shape
    p, m2 = D.shape
    r = G.shape[1]
    for name, M in (("D", D), ("E", E), ("Gamma", G)):
        if _rank(M) < M.shape[1]:
            raise InfeasibleDesign(f"Assumption 1(a): {name} is not full column rank")
    if m1 + m2 + r > p:
        raise InfeasibleDesign(f"Assumption 1(b): m1 + m2 + r = {m1 + m2 + r} > p = {p}")
    if _rank(C @ E) != _rank(E):
        raise InfeasibleDesign("Assumption 1(d): rank(CE) != rank(E)")
    if _rank(ts.D2) < m2:
        raise InfeasibleDesign("D2 is not full column rank")
    ok, bad = pbh_detectable(ts.A4, ts.C3)
    if not ok:
        raise InfeasibleDesign(f"Assumption 1(c): (A4, C3) not detectable, modes {bad}")
    nm = n - m1
    M = np.block([[delta * np.eye(nm) + ts.A4, ts.Gamma2], [ts.C3, np.zeros((p - m1, r))]])
    if _rank(M) < nm + r:
        raise InfeasibleDesign(
            f"Lemma 2: rank [[delta I + A4, Gamma2], [C3, 0]] = {_rank(M)} < n - m1 + r = {nm + r}"
            f" at delta = {delta}"
        )


def transform_system(model, delta: float = 0.5, state_rows=None, output_rows=None
                     ) -> TransformedSystem:
    """Transformations (3)-(4) of seed 004 for ``model`` (a ``DesignModel``).

    Without ``state_rows`` / ``output_rows`` every admissible choice is tried,
    the best conditioned E1 first (then the lowest index), then the largest
    |det C11|; the first one that meets Assumption 2 (Gamma1 = 0) and the rank
    conditions is returned. Raises InfeasibleDesign listing why each choice
    failed.
    """
    E, C = np.asarray(model.E, float), np.asarray(model.C, float)
    if E.ndim != 2 or model.D.ndim != 2 or model.Gamma.ndim != 2:
        raise ConfigError("transform_system: E, D, Gamma must be 2-D column matrices")
    n, m1 = E.shape
    p = C.shape[0]
    if state_rows is not None:
        row_sets = [tuple(state_rows)]
    else:
        row_sets = sorted(itertools.combinations(range(n), m1),
                      key=lambda rs: (-abs(np.linalg.det(E[list(rs)])), rs))
    why = []
    for rows in row_sets:
        if len(rows) != m1 or any(not 0 <= i < n for i in rows):
            raise ConfigError(f"transform_system: state_rows {rows} must be {m1} indices in [0, {n})")
        if output_rows is not None:
            out_sets = [tuple(output_rows)]
        else:
            CE = C @ E
            out_sets = sorted(itertools.combinations(range(p), m1),
                              key=lambda js: (-abs(np.linalg.det(CE[list(js)])), js))
        for outs in out_sets:
            ts, reason = _transform_with(model, rows, outs)
            if ts is None:
                why.append(f"x1={rows}, y1={outs}: {reason}")
                continue
            try:
                check_assumptions(model, ts, delta)
            except InfeasibleDesign as exc:
                why.append(f"x1={rows}, y1={outs}: {exc}")
                continue
            return ts
    raise InfeasibleDesign("transform_system: no admissible (x1, y1) choice:\n  " + "\n  ".join(why))


@dataclass(frozen=True)
class DescriptorSystem:
    """Descriptor form (9) and the Lemma 1 quantities of seed 004."""

    Tbar: np.ndarray
    A4bar: np.ndarray
    B1bar: np.ndarray
    B2bar: np.ndarray
    Cbar: np.ndarray
    Gammabar: np.ndarray
    L1: np.ndarray
    S: np.ndarray
    Sinv: np.ndarray
    G: np.ndarray
    delta: float
    lemma1_residual: float


def descriptor_form(ts: TransformedSystem, delta: float = 0.5, L1_scale: float = 0.5
                    ) -> DescriptorSystem:
    """Eq. (9) with xbar = [x2; xi; D2 fs] and L1 = [0; 0; L1_scale I] (section 4).

    Lemma 1 is verified numerically: Cbar S^-1 L1 = I and A4bar S^-1 L1 = -G.
    """
    if not delta > 0:
        raise ConfigError(f"descriptor_form: delta = {delta!r}; allowed: > 0")
    if not L1_scale != 0 or not np.isfinite(L1_scale):
        raise ConfigError(f"descriptor_form: L1_scale = {L1_scale!r}; allowed: finite, nonzero")
    nm = ts.A4.shape[0]
    r = ts.Gamma2.shape[1]
    q = ts.C3.shape[0]  # p - m1
    m2 = ts.D2.shape[1]
    N = nm + r + q
    Z = np.zeros
    Tbar = np.block([[np.eye(nm), ts.Gamma2 / delta, Z((nm, q))],
                     [Z((r, nm)), np.eye(r), Z((r, q))],
                     [Z((q, N))]])
    A4bar = np.block([[ts.A4, Z((nm, r)), Z((nm, q))],
                      [Z((r, nm)), -delta * np.eye(r), Z((r, q))],
                      [Z((q, nm + r)), -np.eye(q)]])
    C11i = np.linalg.inv(ts.C11)
    B1bar = np.vstack([ts.A3 @ C11i, Z((r + q, C11i.shape[1]))])
    B2bar = np.vstack([ts.B2, Z((r + q, ts.B2.shape[1]))])
    Cbar = np.hstack([ts.C3, Z((q, r)), np.eye(q)])
    Gammabar = np.block([[ts.Gamma2 / delta, Z((nm, m2))],
                         [np.eye(r), Z((r, m2))],
                         [Z((q, r)), ts.D2]])
    L1 = np.vstack([Z((nm + r, q)), L1_scale * np.eye(q)])
    S = Tbar + L1 @ Cbar
    if _rank(S) < N:
        raise InfeasibleDesign("Lemma 1: S = Tbar + L1 Cbar is singular")
    Sinv = np.linalg.inv(S)
    G = np.vstack([Z((nm + r, q)), np.eye(q)])
    res = max(residual_norm(Cbar @ Sinv @ L1, np.eye(q)), residual_norm(A4bar @ Sinv @ L1, -G))
    require_small(res, 1e-10, "Lemma 1 (Cbar S^-1 L1 = I, A4bar S^-1 L1 = -G)")
    return DescriptorSystem(Tbar, A4bar, B1bar, B2bar, Cbar, Gammabar, L1, S, Sinv, G,
                            float(delta), res)


@dataclass(frozen=True, kw_only=True)
class DescriptorSMODesign(Design):
    """Gains and certificate of the descriptor SMO (10)-(14) and the STO (21)-(25).

    gains: ``L1, L2, M, N`` (M is s x (p-m1) over all columns of phi, zero rows
    for the columns of phi that do not depend on x) and ``k`` (1x1 array).
    certificate: ``P, Q, rho1, rho2, lambda_min_Q, k_min_17`` (the bound of
    eq. 17), ``R1, R2`` (norms of the residuals of (15)), ``theorem1_holds``
    (1.0/0.0: whether the Lyapunov derivative of Theorem 1 is negative definite
    once the residual R1 is accounted for, see :func:`k_condition`),
    ``spectral_abscissa`` of S^-1 (A4bar - L2 Cbar), ``lipschitz``.
    ``margin`` is lambda_min(-(P AL + AL^T P)) with AL = S^-1 (A4bar - L2 Cbar).
    """

    ts: TransformedSystem
    ds: DescriptorSystem
    nonlinear_columns: tuple[int, ...]
    sliding_columns: tuple[int, ...]


def k_condition(lam_q: float, lip: float, r1: float) -> tuple[bool, float]:
    """Is there a k making the quadratic form of Theorem 1's proof negative?

    With R1 = b^T S^-T P - m Cbar != 0 (eq. 15 relaxed), the proof of
    Theorem 1 gains two terms and needs the 2x2 matrix
    [[lam_q - 2 L R1, -(L + k R1)], [-(L + k R1), 2 k]] > 0; for R1 = 0 this is
    eq. (17). Returns (exists, best k) where best k maximises the determinant.
    """
    a = lam_q - 2.0 * lip * r1
    if a <= 0:
        return False, float("nan")
    if r1 == 0.0:
        k = lip**2 / (2.0 * a) * 2.0
        return True, k
    k = (a - lip * r1) / r1**2
    if k <= 0:
        return False, float("nan")
    det = a * 2.0 * k - (lip + k * r1) ** 2
    return det > 0, float(k)


def Mfull_of(Mv: np.ndarray, nphi: int, cols) -> np.ndarray:
    """M over all entries of phi: zero rows where phi does not depend on x."""
    Mfull = np.zeros((nphi, Mv.shape[1]))
    Mfull[list(cols)] = Mv
    return Mfull


def lipschitz_certificate(P, AL, PSib, lip, n_grid: int = 200) -> tuple[bool, float]:
    """Is V = e^T P e a Lyapunov function of e' = AL e + S^-1 b dphi for |dphi| <= lip |e|?

    Without the k-term, the S-procedure needs an eps > 0 with
    P AL + AL^T P + eps lip^2 I + eps^-1 (P S^-1 b)(P S^-1 b)^T < 0; eps is
    scanned on a log grid (numpy only). Returns (certified, best eps).
    """
    He = P @ AL + AL.T @ P
    G = PSib @ PSib.T
    n = P.shape[0]
    best, best_eps = -np.inf, float("nan")
    for eps in np.logspace(-6, 6, n_grid):
        m = lmi_margin(He + eps * lip**2 * np.eye(n) + G / eps)
        if m > best:
            best, best_eps = m, float(eps)
    return best > 0, best_eps


@lmi_design
def design_descriptor_smo(
    model,
    delta: float = 0.5,
    L1_scale: float = 0.5,
    decay: float = 0.45,
    p_weight: float = 0.1,
    w_weight: float = 0.01,
    margin: float = 0.05,
    k_factor: float = 1.5,
    k: float | None = None,
    nonlinear_columns: tuple[int, ...] = (1,),
    sliding_columns: tuple[int, ...] | None = None,
    state_rows=None,
    output_rows=None,
) -> DescriptorSMODesign:
    """Gains of the adaptive descriptor SMO of seed 004 (Theorem 1, Remark 4).

    Solves, with cvxpy + Clarabel, over P, W = P S^-1 L2, M, N, rho1, rho2
    (``margin`` = eps below):

    .. math::

        \\min\\ \\rho_1 + \\rho_2 + w_P\\,\\mathrm{tr}\\,P + w_W \\|W\\|_F
        \\quad \\text{s.t.}\\quad P \\succeq (1 + \\epsilon) I,

        P S^{-1}\\bar A_4 + \\bar A_4^T S^{-T} P - W \\bar C - \\bar C^T W^T
        + 2\\,\\mathrm{decay}\\,P \\preceq -2\\,\\mathrm{decay}\\,\\epsilon P
        \\quad (16)\\ \\text{with}\\ Q \\succeq 2\\,\\mathrm{decay}\\,P,

        \\begin{bmatrix}-\\rho_1 I & (b^T S^{-T}P - M\\bar C)^T \\\\ \\cdot & -I\\end{bmatrix}
        \\preceq -\\epsilon I,\\quad
        \\begin{bmatrix}-\\rho_2 I & (\\bar\\Gamma^T S^{-T}P - N\\bar C)^T \\\\ \\cdot & -I
        \\end{bmatrix} \\preceq -\\epsilon I \\quad (20),

    with b the columns of B2bar listed in ``nonlinear_columns`` (only they
    carry phi(xhat) - phi(x) != 0), the rows ``sliding_columns`` of (15b) imposed
    exactly and Q of (16) the largest the solution certifies,
    Q = -(P AL + AL^T P), AL = S^-1 (A4bar - L2 Cbar).

    The weights w_P (``p_weight``) and w_W (``w_weight``) are ours. (20) alone is
    not a well-posed problem: rho1 keeps decreasing as cond(P) grows, and W does not
    enter the objective at all, so the minimiser is a point of a flat, unbounded
    optimal face that each solver (and each machine's floating-point path) leaves
    at another place: with hard bounds P <= 1000 I, ||W|| <= 1e4 instead, SCS and
    Clarabel returned gains 27 % apart and a 1e-9 perturbation of the data moved
    them by 4 % (measured). The trace and norm terms make the optimum unique and
    interior. Every inequality carries the margin eps, so that the numpy recheck,
    which accepts down to that margin minus the solver's accuracy at the matrix's
    scale, has room (:mod:`mjfault.synthesis.common`). ``L2 = S P^-1 W``; k follows
    eq. (17) times ``k_factor``. Rechecked with numpy: every inequality above, the
    exact (15b) on the sliding columns, the decay rate.
    """
    for name, v in (("decay", decay), ("p_weight", p_weight), ("w_weight", w_weight),
                    ("k_factor", k_factor), ("margin", margin)):
        if not (np.isfinite(v) and v > 0):
            raise ConfigError(f"design_descriptor_smo: {name} = {v!r}; allowed: finite > 0")
    if margin >= 0.1:
        raise ConfigError(f"design_descriptor_smo: margin = {margin!r}; allowed: < 0.1")
    where = "design_descriptor_smo"
    ts = transform_system(model, delta, state_rows, output_rows)
    ds = descriptor_form(ts, delta, L1_scale)
    nphi = ds.B2bar.shape[1]
    cols = tuple(int(c) for c in nonlinear_columns)
    if not cols or any(not 0 <= c < nphi for c in cols):
        raise ConfigError(
            f"design_descriptor_smo: nonlinear_columns = {nonlinear_columns!r}; allowed: "
            f"non-empty indices into phi's {nphi} entries"
        )
    Nn = ds.S.shape[0]
    q = ds.Cbar.shape[0]
    ng = ds.Gammabar.shape[1]
    Si, C, A4b = ds.Sinv, ds.Cbar, ds.A4bar
    b = ds.B2bar[:, list(cols)]
    nb = b.shape[1]
    In = np.eye(Nn)
    # Columns of Gammabar that the sliding term can match: (15b) for a column
    # set J needs rank(Cbar S^-1 Gammabar_J) = |J| (relative degree one). For
    # the flexible link the xi column has Cbar S^-1 Gammabar_xi = 0, so only
    # the fs column slides; its equality is imposed exactly, the others are
    # relaxed as in (20) and get no switching injection (N row = 0).
    CSG = C @ Si @ ds.Gammabar
    if sliding_columns is None:
        sl = [j for j in range(ng) if np.linalg.norm(CSG[:, j]) > 1e-9 * max(1.0, np.abs(CSG).max())]
        while sl and _rank(CSG[:, sl]) < len(sl):
            sl.pop(0)
    else:
        sl = [int(j) for j in sliding_columns]
        if any(not 0 <= j < ng for j in sl) or _rank(CSG[:, sl]) < len(sl):
            raise ConfigError(
                f"design_descriptor_smo: sliding_columns = {sliding_columns!r}; allowed: columns"
                f" of Gammabar (0..{ng - 1}) with rank(Cbar S^-1 Gammabar_J) = |J|"
                f" (here Cbar S^-1 Gammabar = {np.round(CSG, 6).tolist()})"
            )
    if not sl:
        raise InfeasibleDesign("design_descriptor_smo: no column of Gammabar can be matched (15b)")
    rl = [j for j in range(ng) if j not in sl]

    def build(cp):
        P = cp.Variable((Nn, Nn), symmetric=True)
        W = cp.Variable((Nn, q))
        M = cp.Variable((nb, q))
        Nv = cp.Variable((ng, q))
        rho1 = cp.Variable(nonneg=True)
        rho2 = cp.Variable(nonneg=True)
        X = P @ Si @ A4b - W @ C
        lmi16 = X + X.T + 2.0 * decay * P  # symmetric by construction (P symmetric)
        X1 = b.T @ Si.T @ P - M @ C
        X2 = ds.Gammabar.T @ Si.T @ P - Nv @ C
        cons = [
            P >> (1.0 + margin) * In,
            lmi16 << -2.0 * decay * margin * P,
            cp.bmat([[-rho1 * In, X1.T], [X1, -np.eye(nb)]]) << -margin * np.eye(Nn + nb),
            X2[sl, :] == 0,
        ]
        if rl:
            X2r = X2[rl, :]
            cons.append(cp.bmat([[-rho2 * In, X2r.T], [X2r, -np.eye(len(rl))]])
                        << -margin * np.eye(Nn + len(rl)))
            cons.append(Nv[rl, :] == 0)
        else:
            cons.append(rho2 == 0)
        objective = rho1 + rho2 + p_weight * cp.trace(P) + w_weight * cp.norm(W, "fro")
        return LMIProblem(objective, cons,
                          {"P": P, "W": W, "M": M, "N": Nv, "rho1": rho1, "rho2": rho2})

    sol = solve_lmi(where, "(16)+(20)", build)
    Pv = sym(sol["P"])
    Wv, Mv, Nval = sol["W"], sol["M"], sol["N"].copy()
    rho1v, rho2v = float(sol["rho1"]), float(sol["rho2"])
    L2 = ds.S @ np.linalg.solve(Pv, Wv)
    # --- numpy recheck on the recovered values ---
    rc = Recheck(where, sol)
    AL = Si @ (A4b - L2 @ C)
    He = Pv @ AL + AL.T @ Pv
    # Q of (16): the largest the solution certifies, P AL + AL^T P + Q = 0
    Qv = -sym(He)
    rc.pos("P >= I", Pv, margin, bound=1.0)
    # (16) with Q >= 2 decay P: imposed with the margin 2 decay eps P >= 2 decay eps (1 + eps) I
    rc.neg("LMI (16), Q >= 2 decay P", He + 2.0 * decay * Pv, 2.0 * decay * margin * (1.0 + margin))
    X1v = b.T @ Si.T @ Pv - Mv @ C
    rc.neg("(20) rho1", np.block([[-rho1v * In, X1v.T], [X1v, -np.eye(nb)]]), margin)
    X2v = ds.Gammabar.T @ Si.T @ Pv - Nval @ C
    if rl:
        X2r = X2v[rl, :]
        rc.neg("(20) rho2", np.block([[-rho2v * In, X2r.T], [X2r, -np.eye(len(rl))]]), margin)
    r2_sl = residual_norm(X2v[sl], np.zeros_like(X2v[sl]))
    rc.equal("(15b) on the sliding columns", r2_sl, scale_of(ds.Gammabar.T @ Si.T @ Pv))
    absc = spectral_abscissa(AL)
    # (16) with Q >= 2 decay P gives V' <= -2 decay V: every eigenvalue left of -decay
    rc.fact("S^-1 (A4bar - L2 Cbar) decay rate", -absc, decay, decay)
    lam_q = float(np.linalg.eigvalsh(Qv).min())
    r1 = residual_norm(b.T @ Si.T @ Pv, Mv @ C)
    Nval[rl, :] = 0.0
    r2 = residual_norm((ds.Gammabar.T @ Si.T @ Pv)[rl], (Nval @ C)[rl]) if rl else 0.0
    lip = ts.lipschitz
    k_min = lip**2 / (2.0 * lam_q)
    holds, _ = k_condition(lam_q, lip, r1)
    if k is None:
        # (17) only helps when (15a) holds: with R1 != 0 the term -k B2 M Cbar
        # is not negative in V' and, measured on the flexible link, makes
        # S^-1 (A4bar - L2 Cbar - k B2bar M Cbar) unstable already at k = 1.
        k = k_factor * k_min if holds else 0.0
    elif not (np.isfinite(k) and k >= 0):
        raise ConfigError(f"design_descriptor_smo: k = {k!r}; allowed: finite >= 0 or None")
    k = float(k)
    Ak = Si @ (A4b - L2 @ C - k * ds.B2bar @ Mfull_of(Mv, nphi, cols) @ C)
    absc_k = spectral_abscissa(Ak)
    rc.fact(f"S^-1 (A4bar - L2 Cbar - k B2bar M Cbar) Hurwitz at k = {k}", -absc_k, 1e-6)
    lip_ok, lip_eps = lipschitz_certificate(Pv, AL, Pv @ Si @ b, lip)
    Mfull = Mfull_of(Mv, nphi, cols)
    return DescriptorSMODesign(
        gains={"L1": ds.L1, "L2": L2, "M": Mfull, "N": Nval, "k": np.array([k])},
        certificate={
            "P": Pv, "Q": Qv, "rho1": rho1v, "rho2": rho2v,
            "lambda_min_Q": lam_q, "k_min_17": k_min, "R1": r1, "R2": r2,
            "theorem1_holds": float(holds), "spectral_abscissa": absc, "lipschitz": lip,
            "spectral_abscissa_with_k": absc_k, "lipschitz_certified": float(lip_ok),
            "lipschitz_eps": lip_eps,
        },
        solver_status=sol.record.status,
        checks=rc.checks,
        # (16) itself is met with equality up to Q (Q is a free variable); the
        # meaningful margin is that of the Lyapunov inequality P AL + AL^T P < 0.
        margin=lmi_margin(Pv @ AL + AL.T @ Pv),
        residuals={"eq15_B2": r1, "eq15_Gamma": r2, "eq15_Gamma_sliding": r2_sl,
                   "lemma1": ds.lemma1_residual,
                   "gamma1": ts.gamma1_norm},
        ts=ts, ds=ds, nonlinear_columns=cols, sliding_columns=tuple(sl),
    )
