"""What every synthesis returns, and the numpy rechecks every LMI design runs.

A design is only trusted after it has been rechecked with plain numpy on the
recovered gains: the solver's own status says little about how well a
(possibly badly scaled) LMI is met. The helpers below compute those margins
so that every later LMI design reports them the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mjfault.errors import InfeasibleDesign

# Solver statuses (cvxpy names) accepted as a solution; anything else is infeasible.
ACCEPTED_STATUSES = ("optimal",)


@dataclass(frozen=True)
class Design:
    """Result of one synthesis.

    gains : gain name -> array, what the runtime object needs
    certificate : the Lyapunov certificate and its figures (P, Q, decay rate,
        gamma, ... as applicable to the design)
    solver_status : cvxpy status string of the (last) solve
    margin : min over the rechecked matrix inequalities of the smallest
        eigenvalue of -(LMI) (> 0 means met), computed with numpy
    residuals : name -> norm of each equality that should hold (rechecked)
    """

    gains: dict[str, np.ndarray]
    certificate: dict[str, np.ndarray | float]
    solver_status: str
    margin: float
    residuals: dict[str, float] = field(default_factory=dict)


def sym(X: np.ndarray) -> np.ndarray:
    """Symmetric part; an LMI only constrains it."""
    return 0.5 * (X + X.T)


def lmi_margin(X: np.ndarray) -> float:
    """Smallest eigenvalue of -sym(X): positive iff X < 0 holds, by that much."""
    return float(np.linalg.eigvalsh(-sym(X)).min())


def pd_margin(X: np.ndarray) -> float:
    """Smallest eigenvalue of sym(X): positive iff X > 0."""
    return float(np.linalg.eigvalsh(sym(X)).min())


def spectral_abscissa(A: np.ndarray) -> float:
    """max Re(eig(A)); negative iff A is Hurwitz."""
    return float(np.linalg.eigvals(A).real.max())


def residual_norm(lhs: np.ndarray, rhs: np.ndarray) -> float:
    """Spectral norm of lhs - rhs (0 for an exactly met equality)."""
    d = np.atleast_2d(np.asarray(lhs, float) - np.asarray(rhs, float))
    return float(np.linalg.norm(d, 2)) if d.size else 0.0


def require_status(status: str, what: str) -> None:
    """Raise InfeasibleDesign unless the solver reported an accepted solution."""
    if status not in ACCEPTED_STATUSES:
        raise InfeasibleDesign(f"{what}: solver status {status!r} (accepted: {ACCEPTED_STATUSES})")


def require_margin(value: float, minimum: float, what: str) -> None:
    """Raise InfeasibleDesign when a rechecked margin is below ``minimum``."""
    if not np.isfinite(value) or value < minimum:
        raise InfeasibleDesign(
            f"{what}: rechecked margin {value:.3e} < required {minimum:.3e}", residual=value
        )


def require_small(value: float, tol: float, what: str) -> None:
    """Raise InfeasibleDesign when a rechecked residual exceeds ``tol``."""
    if not np.isfinite(value) or value > tol:
        raise InfeasibleDesign(f"{what}: residual {value:.3e} > tolerance {tol:.3e}", residual=value)


def pbh_detectable(A: np.ndarray, C: np.ndarray, tol: float = 1e-9) -> tuple[bool, list[complex]]:
    """PBH test: every eigenvalue of A with Re >= -tol is observable through C.

    Returns (detectable, the undetectable eigenvalues).
    """
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        if lam.real >= -tol:
            M = np.vstack([lam * np.eye(n) - A, C])
            if np.linalg.matrix_rank(M, tol=1e-8 * max(1.0, np.abs(M).max())) < n:
                bad.append(complex(lam))
    return (not bad), bad
