"""The one solve path of every LMI design: margins, rechecks, records, cache, perturbation.

A toy design (a Lyapunov matrix for a Hurwitz A) goes through the same machinery as the
papers' designs: ``solve_lmi`` + ``Recheck`` inside an ``lmi_design`` function.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.synthesis import common
from mjfault.synthesis.common import (
    Design,
    LMIProblem,
    Recheck,
    fingerprint,
    lmi_design,
    perturbed,
    solve_lmi,
    solver_settings,
)

A_STABLE = np.array([[-1.0, 2.0], [0.0, -3.0]])
BUILDS = {"n": 0}


@lmi_design
def toy_design(A, margin=0.1):
    """min tr P s.t. P >= (1 + margin) I, A^T P + P A <= -margin I."""
    n = A.shape[0]

    def build(cp):
        BUILDS["n"] += 1
        P = cp.Variable((n, n), symmetric=True)
        cons = [P >> (1 + margin) * np.eye(n), A.T @ P + P @ A << -margin * np.eye(n)]
        return LMIProblem(cp.trace(P), cons, {"P": P})

    sol = solve_lmi("toy_design", "lyapunov", build)
    P = common.sym(sol["P"])
    rc = Recheck("toy_design")
    rc.pos("P >= I", P, margin, bound=1.0)
    m = rc.neg("Lyapunov", A.T @ P + P @ A, margin)
    return Design(gains={"P": P}, certificate={}, solver_status=sol.record.status, margin=m,
                  checks=rc.checks)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MJFAULT_CACHE_DIR", str(tmp_path))
    common.clear_memo()
    yield tmp_path
    common.clear_memo()


def test_fingerprint_is_exact_and_structural():
    a = np.array([1.0, 2.0])
    assert fingerprint(a) == fingerprint(a.copy())
    assert fingerprint(a) != fingerprint(a.astype(np.float32))
    assert fingerprint(a) != fingerprint(a.reshape(2, 1))
    assert fingerprint(0.1) != fingerprint(np.nextafter(0.1, 1.0))  # one ulp apart
    assert fingerprint({"b": 1, "a": 2}) == fingerprint({"a": 2, "b": 1})
    assert fingerprint((1,)) != fingerprint([1])
    with pytest.raises(TypeError):
        fingerprint(object())


def test_perturbation_keeps_structure_and_is_relative():
    rng = np.random.default_rng(0)
    M = np.array([[0.0, 1.0, -2.0], [0.37, 1e5, np.pi]])
    Mp = perturbed(M, 1e-9, rng)
    whole = M == np.round(M)
    np.testing.assert_array_equal(Mp[whole], M[whole])
    rel = np.abs(Mp[~whole] / M[~whole] - 1)
    assert np.all(rel > 0) and np.all(rel <= 1e-9)


def test_design_records_solver_version_status_and_checks(cache):
    d = toy_design(A_STABLE)
    (rec,) = d.solves
    assert rec.solver == "CLARABEL" and rec.status == "optimal" and rec.solver_version[0].isdigit()
    assert rec.stage == "lyapunov" and rec.fallback is None and not rec.cached
    assert set(d.checks) == {"P >= I", "Lyapunov"}
    for check in d.checks.values():  # imposed 0.1, met within the solver's accuracy
        assert check.passed and check.value >= check.required > 0
    assert len(d.design_hash) == 16
    summary = d.summary()
    json.dumps(summary)  # plain data for the run JSON and `mjfault design`
    assert summary["solves"][0]["solver"] == "CLARABEL"


def test_non_optimal_status_and_solver_error_are_infeasible_design(cache):
    unstable = np.array([[1.0, 0.0], [0.0, -1.0]])  # no P > 0 with A^T P + P A < 0
    with pytest.raises(InfeasibleDesign, match=r"toy_design \[lyapunov\]: solver CLARABEL status 'infeasible"):
        toy_design(unstable)
    missing = common.SolverSettings("absent", "NOT_A_SOLVER", (), 1e-8)
    with solver_settings(missing), pytest.raises(InfeasibleDesign, match="solver_error"):
        toy_design(A_STABLE)


def test_recheck_tolerance_is_relative_to_scale_and_accuracy():
    rc = Recheck("t", accuracy=1e-8)
    # imposed 1e-3 on a matrix of scale ~1: accepted down to 1e-3 - 10 * 1e-8
    rc.neg("ok", -1e-3 * np.eye(2), 1e-3)
    with pytest.raises(InfeasibleDesign, match="rechecked margin"):
        rc.neg("violated", -0.5e-3 * np.eye(2), 1e-3)
    # the scale is that of the entries the extreme eigenvector lives in: a 1e-6 margin
    # among entries of 1e6 has no room (refused unless clearly met) ...
    big = -(1e6 * np.ones((2, 2)) + 1e-6 * np.eye(2))
    with pytest.raises(InfeasibleDesign, match="no room"):
        Recheck("t", accuracy=1e-8).neg("tiny", big, 1e-6)
    # ... while in a block of its own, apart from a 1e6 one, it has
    Recheck("t", accuracy=1e-8).neg("apart", np.diag([-1e6, -1e-6]), 1e-6)
    Recheck("t", accuracy=1e-8).neg("inactive", np.diag([-1e6, -1.0]), 1e-6)


def test_memo_and_disk_cache_skip_the_solver_and_recheck_on_load(cache):
    BUILDS["n"] = 0
    first = toy_design(A_STABLE)
    assert toy_design(A_STABLE) is first and BUILDS["n"] == 1  # memo
    common.clear_memo()
    second = toy_design(A_STABLE)
    assert BUILDS["n"] == 1 and second.solves[0].cached  # from the cache folder
    np.testing.assert_array_equal(second.gains["P"], first.gains["P"])
    assert second.design_hash == first.design_hash
    files = list(cache.glob("*.npz"))
    assert len(files) == 1 and not list(cache.glob(".tmp-*"))
    # a tampered solution is rechecked when loaded, and refused
    with np.load(files[0]) as z:
        data = dict(z)
    data["P"] = np.eye(2)  # violates P >= 1.1 I
    with open(files[0], "wb") as fh:
        np.savez(fh, **data)
    common.clear_memo()
    with pytest.raises(InfeasibleDesign, match="P >= I"):
        toy_design(A_STABLE)
    # a damaged file is ignored and overwritten
    files[0].write_bytes(b"not a zip")
    common.clear_memo()
    toy_design(A_STABLE)
    assert BUILDS["n"] == 2


def test_settings_and_perturbation_change_the_key(cache):
    d0 = toy_design(A_STABLE)
    with solver_settings("clarabel-loose"):
        d1 = toy_design(A_STABLE)
    with solver_settings("clarabel", perturb=1e-9):
        d2 = toy_design(A_STABLE)
    assert len({d0.design_hash, d1.design_hash, d2.design_hash}) == 3
    assert d1.solves[0].variant == "clarabel-loose" and d1.solves[0].accuracy == 1e-7
    np.testing.assert_allclose(d2.gains["P"], d0.gains["P"], rtol=1e-6)
    with pytest.raises(ConfigError, match="solver variant"):
        with solver_settings("bogus"):
            pass


def test_a_cached_design_does_not_import_cvxpy(tmp_path):
    """Issue 9, point 5: the second process finds the design cached and never imports cvxpy."""
    code = ("import sys; from mjfault.observers.hydraulic_smo import hydraulic_smo_design as f; "
            "d = f('pressure', 0.05); print(int('cvxpy' in sys.modules), int(d.solves[0].cached))")
    env = {**os.environ, "MJFAULT_CACHE_DIR": str(tmp_path)}
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                           check=True).stdout.split() for _ in range(2)]
    assert runs == [["1", "0"], ["0", "1"]]


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("MJFAULT_CACHE_DIR", str(tmp_path / "x"))
    assert common.cache_dir() == tmp_path / "x"
    monkeypatch.delenv("MJFAULT_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert common.cache_dir() == Path(tmp_path) / "mjfault" / "designs"
