"""What every synthesis returns, the one way an LMI design is solved, and its numpy rechecks.

Every LMI design in :mod:`mjfault.synthesis` follows the same three rules; they are what
make a design give the same answer on another machine, whose solver takes another
floating-point path (``tests/test_design_portability.py`` perturbs the solver to check it):

1. **Margins in the problem.** Every constraint that a recheck holds to a sign is
   imposed with a margin well above the solver's accuracy: ``P >> (1 + eps) I``
   rather than ``P >> I``, ``LMI << -eps * s * I`` rather than ``LMI << 0`` (s a scale
   of the LMI's data). A constraint that is active at the optimum then sits
   ``eps * s`` inside the region the recheck accepts, not on its boundary.
2. **One solve path.** :func:`solve_lmi` builds and solves the cvxpy problem with
   the current :class:`SolverSettings`, maps every non-optimal status and every
   ``SolverError`` to :class:`~mjfault.errors.InfeasibleDesign` and records what it
   did (:class:`SolveRecord`: solver, version, options, status, stage and, where a
   design deliberately falls back, why). Nothing is swallowed.
3. **Rechecks relative to scale and accuracy.** :class:`Recheck` holds each
   inequality with numpy on the recovered matrices. A constraint imposed with
   margin ``m_imp`` is accepted when its rechecked margin is at least
   ``m_imp - tol``, ``tol = TOL_FACTOR * accuracy * scale``: the solver's stated
   relative accuracy times the scale at which its error moves that eigenvalue (the
   entries the extreme eigenvector lives in, :func:`eigen_scale`, or the size of the
   solver's variables if larger). Where ``m_imp <= tol`` the recheck has no room:
   only a margin above ``tol`` (an inactive constraint) is accepted, never one that
   holds on the sign of round-off. The checks are kept in the Design
   (``Design.checks``).
4. **An objective that fixes every gain.** An LMI problem whose objective leaves a
   flat optimal face has no single answer: each solver, tolerance and machine stops
   elsewhere on it. Each design adds the (documented) terms that make its solution
   unique, and ``tests/test_design_portability.py`` re-solves every shipped design
   with other tolerances, SCS and perturbed data to show that it is.

Designs are pure functions of their inputs, wrapped by :func:`lmi_design`: the
wrapper hashes the inputs (and the code of the design's module), keeps a per-process
memo, lets :func:`solve_lmi` reuse a cached solution from the user cache folder (the
design function still runs its whole numpy part, so a cached solution is rechecked
every time it is loaded), and can perturb the design data for the fragility test.
cvxpy is imported only when a solve is not cached.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
import hashlib
import importlib.metadata
import inspect
import json
import math
import os
import tempfile
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.hashing import fingerprint

# Solver statuses (cvxpy names) accepted as a solution; anything else is infeasible.
ACCEPTED_STATUSES = ("optimal",)

# A recheck accepts a rechecked margin down to (imposed - TOL_FACTOR * accuracy * scale).
TOL_FACTOR = 10.0

# Bump when the cached solution format or the key changes.
CACHE_FORMAT = 1


# --- solver settings ------------------------------------------------------------------------

@dataclass(frozen=True)
class SolverSettings:
    """How :func:`solve_lmi` solves: the solver, its options and its stated accuracy.

    ``accuracy`` is the relative accuracy the options ask of the solver (Clarabel's
    ``tol_feas``/``tol_gap_rel``, SCS's ``eps_rel``); the rechecks scale their
    tolerance by it. ``perturb`` (relative, >= 0) multiplies every float array of a
    design's inputs by ``1 + perturb * u``, ``u`` uniform in [-1, 1] from ``seed``:
    the fragility test's "data perturbed by 1e-9". ``cache``: use the user cache
    folder (:func:`cache_dir`) for solutions.
    """

    name: str
    solver: str
    options: tuple[tuple[str, Any], ...] = ()
    accuracy: float = 1e-8
    perturb: float = 0.0
    seed: int = 0
    cache: bool = True

    def key(self) -> tuple:
        """What a solution depends on besides the problem (the cache key part)."""
        return (self.solver, self.options, self.accuracy, self.perturb, self.seed,
                _package_version(self.solver.lower()), _package_version("cvxpy"),
                _package_version("numpy"))


# The variants the fragility test solves every shipped design with. Clarabel's own
# defaults are tol_feas = tol_gap_abs = tol_gap_rel = 1e-8.
SOLVER_VARIANTS: dict[str, SolverSettings] = {
    "clarabel": SolverSettings("clarabel", "CLARABEL", (), 1e-8),
    "clarabel-tight": SolverSettings(
        "clarabel-tight", "CLARABEL",
        (("tol_feas", 1e-9), ("tol_gap_abs", 1e-9), ("tol_gap_rel", 1e-9),
         ("max_iter", 400)), 1e-9),
    "clarabel-loose": SolverSettings(
        "clarabel-loose", "CLARABEL",
        (("tol_feas", 1e-7), ("tol_gap_abs", 1e-7), ("tol_gap_rel", 1e-7)), 1e-7),
    # SCS's default scale (0.1) left seed 004's (16)+(20) inaccurate after 2e5 iterations;
    # 0.01 converges in ~9e4 (measured)
    "scs": SolverSettings(
        "scs", "SCS", (("eps_abs", 1e-6), ("eps_rel", 1e-6), ("max_iters", 100_000),
                       ("scale", 0.01)), 1e-6),
}

_SETTINGS: contextvars.ContextVar[SolverSettings] = contextvars.ContextVar(
    "mjfault_solver_settings", default=SOLVER_VARIANTS["clarabel"])


def current_settings() -> SolverSettings:
    """The settings :func:`solve_lmi` uses now (Clarabel at its defaults unless changed)."""
    settings = _SETTINGS.get()
    if os.environ.get("MJFAULT_DESIGN_CACHE", "1") == "0" and settings.cache:
        settings = dataclasses.replace(settings, cache=False)
    return settings


@contextlib.contextmanager
def solver_settings(variant: str | SolverSettings = "clarabel", *, perturb: float = 0.0,
                    seed: int = 0, cache: bool | None = None):
    """Solve the designs made inside the ``with`` block with another solver variant
    (a name of :data:`SOLVER_VARIANTS` or a :class:`SolverSettings`), perturbed data
    or without the disk cache."""
    if isinstance(variant, str):
        if variant not in SOLVER_VARIANTS:
            raise ConfigError(f"solver variant {variant!r}; allowed: {', '.join(SOLVER_VARIANTS)}")
        variant = SOLVER_VARIANTS[variant]
    if not (isinstance(perturb, (int, float)) and math.isfinite(perturb) and perturb >= 0):
        raise ConfigError(f"solver_settings: perturb = {perturb!r}; allowed: finite >= 0")
    settings = dataclasses.replace(variant, perturb=float(perturb), seed=int(seed),
                                   cache=variant.cache if cache is None else bool(cache))
    token = _SETTINGS.set(settings)
    try:
        yield settings
    finally:
        _SETTINGS.reset(token)


@functools.lru_cache(maxsize=None)
def _package_version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


# --- what a design records ------------------------------------------------------------------

@dataclass(frozen=True)
class SolveRecord:
    """One solve of a design: which stage, how it was solved and what came out.

    ``fallback`` is None for a solve whose result the design uses as intended; a
    design that deliberately uses another stage's result instead says why there.
    ``cached``: the solution came from the cache folder (and was rechecked).
    """

    stage: str
    solver: str
    solver_version: str
    cvxpy_version: str
    variant: str
    options: dict
    accuracy: float
    status: str
    objective: float | None
    iterations: int | None
    cached: bool = False
    fallback: str | None = None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Check:
    """One rechecked inequality: ``value >= required`` is what the design needs.

    ``value`` is the rechecked margin (smallest eigenvalue of the side that must be
    positive, or minus a residual for an equality); ``imposed`` the margin put in
    the problem (0 for a fact the problem implies rather than imposes); ``scale`` the
    magnitude of the rechecked matrix; ``required = imposed - tol`` (or the stated
    requirement of a derived fact).
    """

    value: float
    required: float
    imposed: float
    scale: float

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.value) and self.value >= self.required)

    def as_dict(self) -> dict:
        return {"value": self.value, "required": self.required, "imposed": self.imposed,
                "scale": self.scale}


@dataclass(frozen=True)
class Design:
    """Result of one synthesis.

    gains : gain name -> array, what the runtime object needs
    certificate : the Lyapunov certificate and its figures (P, Q, decay rate,
        gamma, ... as applicable to the design)
    solver_status : cvxpy status of the solve that produced the gains
    margin : the design's headline rechecked margin (its docstring says which)
    residuals : name -> norm of each equality that should hold (rechecked)
    checks : name -> :class:`Check`, every rechecked inequality and bound
    solves : the :class:`SolveRecord` of every solve, in order
    design_hash : hash of the design's inputs, its code and the solver settings
    """

    gains: dict[str, np.ndarray]
    certificate: dict[str, np.ndarray | float]
    solver_status: str
    margin: float
    residuals: dict[str, float] = field(default_factory=dict)
    checks: dict[str, Check] = field(default_factory=dict)
    solves: tuple[SolveRecord, ...] = ()
    design_hash: str = ""

    def summary(self) -> dict:
        """Solver, versions, stages, fallbacks and margins: what ``mjfault design``
        and the run JSON say about how the design was obtained."""
        return {
            "design_hash": self.design_hash,
            "solver_status": self.solver_status,
            "solves": [r.as_dict() for r in self.solves],
            "fallback": next((r.fallback for r in self.solves if r.fallback), None),
            "checks": {k: c.as_dict() for k, c in self.checks.items()},
            "min_check_room": min(((c.value - c.required) / max(c.scale, 1e-300)
                                   for c in self.checks.values()), default=None),
        }


# --- numpy helpers --------------------------------------------------------------------------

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


def scale_of(*arrays) -> float:
    """Largest absolute entry over ``arrays`` (at least the smallest normal float)."""
    return max([float(np.abs(np.asarray(a, float)).max(initial=0.0)) for a in arrays]
               + [np.finfo(float).tiny])


def eigen_scale(X: np.ndarray, lowest: bool = True) -> float:
    """The scale at which a solver's error moves the extreme eigenvalue of symmetric X.

    Solvers equilibrate their data, so the error of an entry is relative to its row
    and column: ``|dX_ij| <~ acc sqrt(|X_ii X_jj|)``. To first order the eigenvalue
    moves by ``v^T dX v`` (v its unit eigenvector), at most ``acc (sum_i |v_i|
    sqrt|X_ii|)^2``; this returns that bracket squared (at least 1). For a matrix of
    blocks 1e5 apart it is the size of the blocks the extreme eigenvector lives in,
    not the largest entry.
    """
    w, V = np.linalg.eigh(X)
    v = V[:, 0 if lowest else -1]
    d = np.sqrt(np.abs(np.diag(X)))
    return max(float(np.abs(v) @ d) ** 2, 1.0)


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


class Recheck:
    """The numpy rechecks of one design, with tolerances from the solver's accuracy.

    Each method records a :class:`Check` under ``name`` and raises InfeasibleDesign
    (naming ``where`` and ``name``) when it fails. ``accuracy`` defaults to the
    current settings' (the solver that produced the values). ``solutions``: the
    design's :class:`Solution` s; a solver's residuals are relative to the size of its
    variables too (Clarabel: ``max(1, |b|, |x|, |s|)``), so the tolerance scale is at
    least the largest of them.
    """

    def __init__(self, where: str, *solutions: "Solution", accuracy: float | None = None):
        self.where = where
        self.accuracy = current_settings().accuracy if accuracy is None else float(accuracy)
        self.variable_scale = max([s.scale for s in solutions] + [1.0])
        self.checks: dict[str, Check] = {}

    def include(self, *solutions: "Solution") -> None:
        """Take the variables of more solves into the tolerance scale."""
        self.variable_scale = max([s.scale for s in solutions] + [self.variable_scale])

    def _tol(self, scale: float) -> float:
        return TOL_FACTOR * self.accuracy * max(scale, self.variable_scale)


    def _record(self, name: str, check: Check) -> float:
        self.checks[name] = check
        if not check.passed:
            raise InfeasibleDesign(
                f"{self.where}: {name}: rechecked margin {check.value:.3e} < required "
                f"{check.required:.3e} (imposed {check.imposed:.3e}, scale {check.scale:.3e})",
                residual=check.value)
        return check.value

    def _imposed(self, name: str, value: float, imposed: float, scale: float) -> float:
        tol = self._tol(scale)
        if imposed > tol:
            return self._record(name, Check(float(value), float(imposed - tol), float(imposed),
                                            float(scale)))
        # The problem's margin is within the solver's error: only a value clearly
        # above that error proves the sign (an inactive constraint does).
        check = Check(float(value), float(tol), float(imposed), float(scale))
        if not check.passed:
            self.checks[name] = check
            raise InfeasibleDesign(
                f"{self.where}: {name}: the margin imposed in the problem ({imposed:.3e}) is not "
                f"above the solver's accuracy at this scale ({tol:.3e}) and the rechecked margin "
                f"{value:.3e} is not either: no room for the recheck", residual=value)
        return self._record(name, check)

    def neg(self, name: str, M: np.ndarray, imposed: float) -> float:
        """``M << -imposed I`` was imposed; M is the numeric matrix rebuilt from the
        solution. Returns the rechecked margin lambda_min(-M)."""
        return self._imposed(name, lmi_margin(M), imposed, eigen_scale(-sym(M), lowest=True))

    def pos(self, name: str, X: np.ndarray, imposed: float, bound: float = 0.0) -> float:
        """``X >> (bound + imposed) I`` was imposed. Returns lambda_min(X) - bound."""
        X = sym(np.asarray(X, float))
        return self._imposed(name, pd_margin(X) - bound, imposed, eigen_scale(X, lowest=True))

    def below(self, name: str, X: np.ndarray, bound: float, imposed: float) -> float:
        """``X << (bound - imposed) I`` was imposed. Returns bound - lambda_max(X)."""
        X = sym(np.asarray(X, float))
        return self._imposed(name, bound - float(np.linalg.eigvalsh(X).max()), imposed,
                             eigen_scale(X, lowest=False))

    def scalar(self, name: str, value: float, imposed: float, scale: float = 1.0) -> float:
        """A scalar ``value >= imposed`` was imposed (e.g. t - t_min)."""
        return self._imposed(name, float(value), imposed, max(abs(scale), abs(value)))

    def equal(self, name: str, residual: float, scale: float) -> float:
        """An equality imposed exactly: |residual| within the solver's accuracy."""
        tol = self._tol(scale)
        return self._record(name, Check(-float(residual), -tol, 0.0, float(scale)))

    def fact(self, name: str, value: float, required: float, scale: float = 1.0) -> float:
        """A property the problem implies (Hurwitz with a decay, a derived inequality):
        ``value >= required``, both stated by the design."""
        return self._record(name, Check(float(value), float(required), 0.0, float(scale)))


# --- the design wrapper --------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def _source_hash(module_name: str) -> str:
    """Hash of a module's source file: a design's cache entries die with a code change."""
    import sys

    module = sys.modules[module_name]
    path = inspect.getsourcefile(module)
    data = Path(path).read_bytes() if path else module_name.encode()
    return hashlib.sha256(data).hexdigest()


def perturbed(obj, rel: float, rng: np.random.Generator):
    """``obj`` with every float array inside (dataclass fields, containers) multiplied
    entrywise by 1 + rel * u, u ~ U[-1, 1]. Entries that are whole numbers (the 0 and
    1 of identity, selection and structure matrices) stay: no machine computes those
    differently, while every computed number can come out a few ulps apart."""
    if isinstance(obj, np.ndarray) and np.issubdtype(obj.dtype, np.floating):
        u = rng.uniform(-1.0, 1.0, obj.shape)
        return np.where(obj == np.round(obj), obj, obj * (1.0 + rel * u))
    if isinstance(obj, tuple):
        return tuple(perturbed(v, rel, rng) for v in obj)
    if isinstance(obj, list):
        return [perturbed(v, rel, rng) for v in obj]
    if isinstance(obj, dict):
        return {k: perturbed(v, rel, rng) for k, v in obj.items()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        changes = {f.name: perturbed(getattr(obj, f.name), rel, rng)
                   for f in dataclasses.fields(obj) if f.init}
        return dataclasses.replace(obj, **changes)
    return obj


@dataclass
class _DesignCall:
    key: str
    records: list = field(default_factory=list)


_CALL: contextvars.ContextVar[_DesignCall | None] = contextvars.ContextVar("mjfault_design_call",
                                                                         default=None)
_MEMO: OrderedDict[str, Design] = OrderedDict()
_MEMO_SIZE = 64


def lmi_design(fn: Callable[..., Design]) -> Callable[..., Design]:
    """Make a design function hashed, memoised, cacheable and perturbable.

    The wrapped function must be pure: a function of its arguments only. Its result
    gets ``design_hash`` (inputs + the code of its module and of this one + solver
    settings) and ``solves`` (every :func:`solve_lmi` it ran, with the stage names).
    """
    module = fn.__module__

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        settings = current_settings()
        try:
            base = fingerprint(fn.__qualname__, args, kwargs)
        except TypeError as exc:
            raise ConfigError(f"{fn.__qualname__}: an argument is not plain data ({exc})") from None
        if settings.perturb > 0:
            rng = np.random.default_rng([settings.seed, int(base[:15], 16)])
            args = perturbed(args, settings.perturb, rng)
            kwargs = perturbed(kwargs, settings.perturb, rng)
        key = fingerprint(CACHE_FORMAT, base, _source_hash(module), _source_hash(__name__),
                          settings.key())
        memo = _MEMO.get(key)
        if memo is not None:
            _MEMO.move_to_end(key)
            return memo
        call = _DesignCall(key)
        token = _CALL.set(call)
        try:
            design = fn(*args, **kwargs)
        finally:
            _CALL.reset(token)
        design = dataclasses.replace(design, design_hash=key[:16], solves=tuple(call.records))
        _MEMO[key] = design
        while len(_MEMO) > _MEMO_SIZE:
            _MEMO.popitem(last=False)
        return design

    wrapper.uncached = fn
    return wrapper


def clear_memo() -> None:
    """Forget the per-process designs (tests that count solves)."""
    _MEMO.clear()


# --- the cache folder -----------------------------------------------------------------------

def cache_dir() -> Path:
    """Where solutions are cached: ``$MJFAULT_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/mjfault/designs``, else ``~/.cache/mjfault/designs``."""
    explicit = os.environ.get("MJFAULT_CACHE_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mjfault" / "designs"


def _cache_path(key: str, stage: str) -> Path:
    return cache_dir() / f"{fingerprint(key, stage)[:40]}.npz"


def _load_cached(path: Path, key: str, stage: str):
    """(values, record) from a cache file, or None if absent, unreadable or not ours."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
            if meta.get("key") != key or meta.get("stage") != stage:
                return None
            values = {name: np.array(z[name]) for name in meta["variables"]}
    except Exception:  # any damage means: solve again (the file is overwritten)
        return None
    return values, meta["record"]


def _store(path: Path, key: str, stage: str, values: dict, record: dict) -> None:
    """Write atomically (temp file + rename); a cache that cannot be written is skipped."""
    meta = {"key": key, "stage": stage, "variables": sorted(values), "record": record}
    arrays = {name: np.asarray(v, float) for name, v in values.items()}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, __meta__=np.array(json.dumps(meta)), **arrays)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError:
        pass


# --- the one solve path ---------------------------------------------------------------------

@dataclass
class LMIProblem:
    """What a design's ``build(cp)`` returns to :func:`solve_lmi`.

    objective : cvxpy expression to minimise (negate a maximisation). It must
        determine every variable the design reads back: an objective that leaves a
        flat optimal face lets each solver, tolerance and machine return another
        point of it (the fragility test re-solves with several solvers to show it).
    constraints : list of cvxpy constraints, margins included
    variables : name -> cvxpy Variable, the values the design reads back
    """

    objective: Any
    constraints: list
    variables: dict


@dataclass(frozen=True)
class Solution:
    """Variable values of one solve (numpy arrays / floats) and its records."""

    values: dict[str, Any]
    records: tuple[SolveRecord, ...]

    def __getitem__(self, name: str):
        return self.values[name]

    @property
    def scale(self) -> float:
        """Largest |value| over the variables (at least 1)."""
        return max([float(np.abs(np.asarray(v, float)).max(initial=0.0))
                    for v in self.values.values()] + [1.0])

    @property
    def record(self) -> SolveRecord:
        return self.records[-1]


def _run_solver(cp, problem, settings: SolverSettings) -> tuple[str, str | None]:
    try:
        problem.solve(solver=settings.solver, **dict(settings.options))
        return str(problem.status), None
    except cp.error.SolverError as exc:
        text = str(exc).strip().splitlines()
        return "solver_error", text[0] if text else "SolverError"


def _record(stage: str, settings: SolverSettings, status: str, problem) -> SolveRecord:
    stats = getattr(problem, "solver_stats", None)
    value = problem.value if status in ACCEPTED_STATUSES else None
    return SolveRecord(
        stage=stage, solver=settings.solver,
        solver_version=_package_version(settings.solver.lower()),
        cvxpy_version=_package_version("cvxpy"), variant=settings.name,
        options=dict(settings.options), accuracy=settings.accuracy, status=status,
        objective=float(value) if value is not None and np.isfinite(value) else None,
        iterations=int(stats.num_iters) if stats is not None and stats.num_iters is not None else None,
    )


def solve_lmi(where: str, stage: str, build: Callable, *, optional: bool = False
              ) -> Solution | None:
    """Solve one LMI problem of a design; the only place a design calls a solver.

    ``build(cp)`` receives the cvxpy module and returns an :class:`LMIProblem`.
    Inside an :func:`lmi_design` function the solution is looked up in, and written
    to, the cache folder (cvxpy is not even imported on a hit; the design rechecks
    the values either way).

    Every status but "optimal", every ``SolverError`` and a missing value raise
    InfeasibleDesign naming ``where`` and the stage; with ``optional=True`` they
    return None instead (the record says what failed).
    """
    settings = current_settings()
    call = _CALL.get()
    path = None
    if call is not None and settings.cache:
        path = _cache_path(call.key, stage)
        hit = _load_cached(path, call.key, stage)
        if hit is not None:
            values, rec = hit
            record = SolveRecord(**{**rec, "cached": True})
            call.records.append(record)
            if record.status in ACCEPTED_STATUSES:
                return Solution({k: (float(v) if np.ndim(v) == 0 else v)
                                 for k, v in values.items()}, (record,))
            if optional:
                return None
            raise InfeasibleDesign(f"{where} [{stage}]: solver status {record.status!r} (cached)")

    import cvxpy as cp  # design time only: never on a cache hit

    lp = build(cp)
    problem = cp.Problem(cp.Minimize(lp.objective), lp.constraints)
    status, error = _run_solver(cp, problem, settings)
    record = _record(stage, settings, status, problem)
    values = {}
    if status in ACCEPTED_STATUSES:
        for name, var in lp.variables.items():
            if var.value is None or not np.all(np.isfinite(var.value)):
                status, error = "no_value", f"variable {name!r} has no finite value"
                record = dataclasses.replace(record, status=status)
                break
            values[name] = np.array(var.value, dtype=float)
    if call is not None:
        call.records.append(record)
        if path is not None and status != "solver_error":
            _store(path, call.key, stage, values if status in ACCEPTED_STATUSES else {},
                   record.as_dict())
    if status not in ACCEPTED_STATUSES:
        if optional:
            return None
        detail = f" ({error})" if error else ""
        raise InfeasibleDesign(f"{where} [{stage}]: solver {settings.solver} status {status!r}"
                               f"{detail}; accepted: {', '.join(ACCEPTED_STATUSES)}")
    return Solution({k: (float(v) if v.ndim == 0 else v) for k, v in values.items()}, (record,))


