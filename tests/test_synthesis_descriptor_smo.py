"""Seed 004 synthesis: transformation (3)-(4), descriptor form (9), LMIs (16)/(20)."""

import dataclasses
import warnings

import numpy as np
import pytest

from mjfault.errors import ConfigError, InfeasibleDesign
from mjfault.design_models.flexible_link import PAPER_E_IMPLIED_BY_A4, design_model
from mjfault.synthesis import (
    descriptor_form,
    design_descriptor_smo,
    k_condition,
    transform_system,
)

warnings.filterwarnings("ignore", message="Solution may be inaccurate")

PAPER_L2 = np.array([[9.61, 6.98], [-1.78, 1.65], [5.10, 12.63], [3.44, 4.49], [3.06, 0.53],
                     [0.53, 1.84]])


@pytest.fixture(scope="module")
def designs():
    return {v: design_descriptor_smo(design_model(v)) for v in ("paper", "motor")}


def test_transform_reproduces_printed_matrices():
    # The printed A1, A3, A4 belong to E = (1.2, 0.5, 1.1, 0.2) (see flexible_link.py).
    m = dataclasses.replace(design_model("paper"), E=PAPER_E_IMPLIED_BY_A4.reshape(-1, 1))
    ts = transform_system(m)
    tol = dict(atol=6e-5, rtol=0)  # printed to 4 decimals
    assert ts.state_rows == (0,) and ts.output_rows == (0,)
    np.testing.assert_allclose(ts.A1, [[0.4167]], **tol)
    np.testing.assert_allclose(ts.A2, [[1, 0, 0]], **tol)
    np.testing.assert_allclose(ts.A3.ravel(), [-5.1623, -0.2153, 0.0918], **tol)
    np.testing.assert_allclose(ts.A4, [[-2.6599, 48.6486, 0], [-0.9167, 0, 1],
                                       [-0.1667, -1.9355, 0]], **tol)
    np.testing.assert_allclose(ts.B1, [[0, 0]], **tol)
    np.testing.assert_allclose(ts.B2, [[21.6216, 0], [0, 0], [0, -3.3227]], **tol)
    np.testing.assert_allclose(ts.E1, [[1.2]], **tol)
    np.testing.assert_allclose(ts.Gamma2.ravel(), [0, 0, 1], **tol)
    np.testing.assert_allclose(ts.C11, [[1]], **tol)
    np.testing.assert_allclose(ts.C3, [[1, 0, 0], [0, 0, 1]], **tol)
    np.testing.assert_allclose(ts.D2.ravel(), [0.1, 0.2], **tol)
    assert ts.gamma1_norm == 0.0


@pytest.mark.parametrize("variant", ["paper", "motor"])
def test_transform_structure(variant):
    m = design_model(variant)
    ts = transform_system(m)
    n, m1 = m.E.shape
    TE = ts.T @ m.E
    np.testing.assert_allclose(TE[m1:], 0, atol=1e-12)
    HCT = ts.H @ m.C @ ts.Tinv
    np.testing.assert_allclose(HCT[:m1, m1:], 0, atol=1e-12)
    np.testing.assert_allclose(HCT[m1:, :m1], 0, atol=1e-12)
    np.testing.assert_allclose(HCT[m1:, m1:], ts.C3, atol=1e-12)
    HD = ts.H @ m.D
    np.testing.assert_allclose(HD[:m1], 0, atol=1e-12)
    np.testing.assert_allclose((ts.T @ m.Gamma)[:m1], 0, atol=1e-12)
    np.testing.assert_allclose(ts.T @ m.A @ ts.Tinv,
                               np.block([[ts.A1, ts.A2], [ts.A3, ts.A4]]), atol=1e-12)
    if variant == "motor":
        # fa enters omega_m only, and omega_m is the fault-free output
        assert ts.state_rows == (1,) and ts.output_rows == (1,)
        np.testing.assert_allclose(ts.E1, [[0.08 / 0.0037]], rtol=1e-12)


def test_transform_refuses_when_every_output_is_faulty():
    m = design_model("paper")
    bad = dataclasses.replace(m, D=np.array([[0.3], [0.1], [0.2]]))
    with pytest.raises(InfeasibleDesign, match="carry the sensor fault"):
        transform_system(bad)
    with pytest.raises(ConfigError, match="state_rows"):
        transform_system(m, state_rows=(7,))


@pytest.mark.parametrize("variant", ["paper", "motor"])
def test_lemma1_and_why_15_cannot_hold(variant):
    ts = transform_system(design_model(variant))
    ds = descriptor_form(ts)
    q = ds.Cbar.shape[0]
    np.testing.assert_allclose(ds.Cbar @ ds.Sinv @ ds.L1, np.eye(q), atol=1e-12)
    np.testing.assert_allclose(ds.A4bar @ ds.Sinv @ ds.L1, -ds.G, atol=1e-12)
    b = ds.B2bar[:, 1:]
    # (15) for [b Gammabar] needs rank 3 = rank <= 2: impossible for any P > 0
    assert np.linalg.matrix_rank(ds.Sinv @ np.hstack([b, ds.Gammabar])) == 3
    CSG = ds.Cbar @ ds.Sinv @ ds.Gammabar
    # and the xi column and b are invisible one step ahead (relative degree > 1)
    np.testing.assert_allclose(CSG[:, 0], 0, atol=1e-12)
    np.testing.assert_allclose(ds.Cbar @ ds.Sinv @ b, 0, atol=1e-12)
    np.testing.assert_allclose(CSG[:, 1], 2 * ts.D2[:, 0], atol=1e-12)


@pytest.mark.parametrize("variant", ["paper", "motor"])
def test_design_recheck(designs, variant):
    d = designs[variant]
    ds, g, c = d.ds, d.gains, d.certificate
    assert d.solver_status == "optimal"
    AL = ds.Sinv @ (ds.A4bar - g["L2"] @ ds.Cbar)
    absc = np.linalg.eigvals(AL).real.max()
    assert absc == pytest.approx(c["spectral_abscissa"], abs=1e-12)
    assert absc < -0.45 + 1e-6  # decay-rate constraint Q >= 2 * 0.45 * P
    P = c["P"]
    assert np.linalg.eigvalsh(P).min() > 1 - 1e-6
    assert np.linalg.eigvalsh(-(P @ AL + AL.T @ P)).min() == pytest.approx(d.margin, rel=1e-9)
    assert d.margin > 0.5
    assert np.linalg.eigvalsh(-(P @ AL + AL.T @ P) - c["Q"]).min() > -1e-6  # (16)
    assert d.sliding_columns == (1,)
    Xs = (ds.Gammabar.T @ ds.Sinv.T @ P)[1] - (g["N"] @ ds.Cbar)[1]
    assert np.abs(Xs).max() < 1e-6 * np.abs(P).max()
    assert d.residuals["eq15_Gamma_sliding"] < 1e-6 * np.abs(P).max()
    np.testing.assert_allclose(g["N"][0], 0)
    np.testing.assert_allclose(g["M"][0], 0)  # the u column of phi needs no compensation
    # relaxed parts are reported, and are far from zero (see module docstring)
    assert d.residuals["eq15_B2"] > 1.0 and c["rho1"] >= d.residuals["eq15_B2"] ** 2 - 1e-6
    assert c["theorem1_holds"] == 0.0 and g["k"][0] == 0.0


def test_k_condition_reduces_to_eq17():
    ok, k = k_condition(lam_q=2.0, lip=1.0, r1=0.0)
    assert ok and k == pytest.approx(2 * 1.0 / (2 * 2.0))
    assert k_condition(lam_q=0.1, lip=1.0, r1=4.7) == (False, pytest.approx(float("nan"),
                                                                              nan_ok=True))


def test_paper_l2_is_hurwitz(designs):
    ds = designs["paper"].ds
    eig = np.linalg.eigvals(ds.Sinv @ (ds.A4bar - PAPER_L2 @ ds.Cbar))
    assert eig.real.max() == pytest.approx(-0.547, abs=2e-3)


def test_design_bad_parameters():
    m = design_model("paper")
    with pytest.raises(ConfigError, match="decay"):
        design_descriptor_smo(m, decay=-1)
    with pytest.raises(ConfigError, match="sliding_columns"):
        design_descriptor_smo(m, sliding_columns=(0,))
    with pytest.raises(InfeasibleDesign):
        design_descriptor_smo(m, decay=4.0)


def test_a_margin_below_the_solvers_accuracy_is_refused():
    """Issue 9: P >= I with no margin in the problem (the bound is active at the optimum)
    rechecks only to the sign of round-off. With a margin far below the solver's accuracy
    the recheck has no room, and the design is refused on every machine."""
    with pytest.raises(InfeasibleDesign, match="no room"):
        design_descriptor_smo.uncached(design_model("motor"), margin=1e-12)
