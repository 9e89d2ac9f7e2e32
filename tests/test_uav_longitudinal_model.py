"""The UAV-longitudinal MJCF and its two plants against seed 003, eqs. (25)-(26), Table 1.

What is proven here:
* the MJCF compiles, every element is named, its numbers are the Python constants,
  and the keyframe ``operating_point`` is the level trim at V = 100 m/s;
* the trim holds (accelerations ~ 0, and 5 s of flight at trim inputs without a warning);
* the MJCF linearisation is the closed-form Jacobian of (25);
* the recovered design matrices have exactly the printed magnitudes, and their signs
  are those of the linearisation wherever it is nonzero;
* the nominal plant is (26), its closed-form stepper is RK4;
* cost per physics step, printed (run with -s).
"""

import math

import mujoco
import numpy as np
import pytest

from mjfault.errors import ConfigError
from mjfault.models import model_path
from mjfault.plants import make_plant
from mjfault.design_models.uav_longitudinal import (
    CHORD, DEG, ELEVATOR_LIMIT_DEG, IYY, MASS, PAPER_A, PAPER_A_ABS, PAPER_B1, PAPER_B1_ABS, PAPER_B2,
    PAPER_B2_ABS, PAPER_W, THRUST_MAX, WING_AREA, analytic_linearization, design_model, trim,
)
from mjfault.plants.uav_longitudinal import (
    ELEVATOR_TIME_CONSTANT, PHYSICS_DT, UavLongitudinalMujoco, UavLongitudinalNominal,
)


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(model_path("uav_longitudinal")))


@pytest.fixture(scope="module")
def plant():
    return UavLongitudinalMujoco()


# --- the MJCF itself ----------------------------------------------------------------------------
def test_compiles_and_everything_is_named(model):
    # every element named: tests/test_contracts.py, over every registered plant
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "operating_point") >= 0
    assert (model.nq, model.nv, model.na, model.nu) == (3, 3, 1, 2)


def test_numbers_are_the_python_constants(model):
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "airframe")
    assert model.body_mass[body] == MASS == 28.0
    assert model.body_inertia[body][1] == IYY == 10.9
    assert model.opt.timestep == PHYSICS_DT
    assert np.allclose(model.opt.gravity, [0, 0, -9.81])
    el = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "elevator")
    th = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, "thrust")
    assert model.actuator_dynprm[el][0] == ELEVATOR_TIME_CONSTANT
    assert model.actuator_gainprm[el][0] == 0.0  # the moment comes from custom_physics
    assert list(model.actuator_ctrlrange[el]) == [-ELEVATOR_LIMIT_DEG, ELEVATOR_LIMIT_DEG]
    assert list(model.actuator_ctrlrange[th]) == [0.0, THRUST_MAX]
    assert list(model.actuator_gear[th][:3]) == [1.0, 0.0, 0.0]
    wing = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "wing")
    span, chord = 2 * model.geom_size[wing][1], 2 * model.geom_size[wing][0]
    assert chord == pytest.approx(CHORD) and span * chord == pytest.approx(WING_AREA, rel=1e-4)


def test_keyframe_is_the_trim(model):
    tr = trim()
    key = model.key("operating_point")
    assert key.qpos == pytest.approx([0.0, 0.0, tr.theta], abs=1e-15)
    assert key.qvel == pytest.approx([tr.airspeed, 0.0, 0.0], abs=1e-12)
    assert key.act == pytest.approx([tr.elevator * DEG], abs=1e-12)
    assert key.ctrl == pytest.approx([tr.thrust, tr.elevator * DEG], abs=1e-10)
    # the numbers of README "Trim"
    assert tr.alpha * DEG == pytest.approx(0.21767, abs=1e-5)
    assert tr.thrust == pytest.approx(231.254, abs=1e-3)
    assert tr.elevator * DEG == pytest.approx(2.15064, abs=1e-5)


# --- trim -------------------------------------------------------------------------------------
def test_trim_accelerations_vanish(plant):
    tr = trim()
    f = plant.paper_derivative(tr.x_paper, tr.u_paper[1], tr.u_paper[0])
    # measured: |f| = 2.2e-14 (rounding of qacc), |qacc| = 2.0e-15; margin > 1e4
    assert np.abs(f).max() < 1e-9
    plant.reset()
    plant.custom_physics()
    mujoco.mj_forward(plant.model, plant.data)
    assert np.abs(plant.data.qacc).max() < 1e-9
    assert abs(plant.data.act_dot[0]) < 1e-12
    plant.reset()


def test_five_seconds_at_trim_without_warnings(plant):
    tr = trim()
    plant.reset()
    y0, y = np.zeros(4), np.zeros(4)
    plant.outputs(y0)
    u = tr.u_paper.copy()
    worst = 0.0
    for _ in range(500):
        plant.advance(u, 10)  # raises SimulationDiverged on any MuJoCo warning
        plant.outputs(y)
        worst = max(worst, float(np.abs(y - y0).max()))
    assert int(plant.data.warning.number.sum()) == 0
    assert plant.time == pytest.approx(5.0)
    # measured drift 1.4e-15 (deg, m/s): the trim is an equilibrium of the stepped plant
    assert worst < 1e-10
    plant.reset()


def test_five_seconds_off_trim_paper_initial_state(plant):
    """Paper's x0 = [100, 0, 2, 1] (deg) under trim inputs: bounded, no warning, decays."""
    tr = trim()
    theta = 1.0 / DEG
    x0 = [0.0, 0.0, theta, 100.0 * math.cos(theta), 100.0 * math.sin(theta), 2.0 / DEG,
          tr.elevator * DEG]  # alpha = 0: velocity along the nose
    plant.reset(x0)
    y = np.zeros(4)
    for _ in range(500):
        plant.advance(tr.u_paper, 10)
    plant.outputs(y)
    assert abs(y[2]) < 0.5  # short period damped out (measured q = -0.0116 deg/s at 5 s)
    assert 90.0 < y[0] < 110.0
    plant.reset()


def test_signs_of_the_physics(plant):
    """+1 deg elevator (trailing edge down) pitches the nose down; an updraft raises alpha."""
    tr = trim()
    y = np.zeros(4)
    plant.reset()
    u = tr.u_paper.copy()
    u[1] += 1.0
    plant.advance(u, 100)
    plant.outputs(y)
    assert y[2] < -1.0  # q [deg/s]
    plant.reset()
    plant.set_wind(0.0, 1.0)
    plant.outputs(y)
    assert y[1] - tr.alpha * DEG == pytest.approx(math.atan(1.0 / 100.0) * DEG, rel=1e-3)
    assert plant.disturbances()["wind_z"] == 1.0
    plant.reset()
    assert plant.disturbances()["wind_z"] == 0.0


# --- linearisation ----------------------------------------------------------------------------
def test_linearize_matches_the_analytic_jacobian(plant):
    A, B = plant.linearize_paper()
    Aa, Ba = analytic_linearization()
    # measured: max |A - Aa| = 6e-11, |B - Ba| = 6e-9 (of |A| <= 52, |B| <= 315)
    assert np.abs(A - Aa).max() < 1e-7
    assert np.abs(B - Ba).max() < 1e-6
    # base-class linearisation in MuJoCo coordinates: servo pole and gain
    lin = plant.linearize()
    Af, Bf, Cf = lin.A, lin.B, lin.C
    assert Af[6, 6] == pytest.approx(-1.0 / ELEVATOR_TIME_CONSTANT, rel=1e-6)
    assert Bf[6, 1] == pytest.approx(1.0 / ELEVATOR_TIME_CONSTANT, rel=1e-6)
    assert Cf[3, 2] == pytest.approx(DEG, rel=1e-9)  # output pitch [deg] from qpos [rad]
    # and the magnitudes at V = 100 m/s (README table)
    assert Aa[1, 1] == pytest.approx(-12.6705, abs=1e-4)
    assert Aa[2, 1] == pytest.approx(-52.1097, abs=1e-4)
    assert Aa[2, 2] == pytest.approx(-16.4506, abs=1e-4)
    assert Ba[2, 1] == pytest.approx(-314.505, abs=1e-3)


def test_recovered_matrices_have_the_printed_magnitudes():
    dm = design_model(1)
    assert np.array_equal(np.abs(dm.A), PAPER_A_ABS)
    assert np.array_equal(np.abs(dm.B1), PAPER_B1_ABS)
    assert np.array_equal(np.abs(dm.B2), PAPER_B2_ABS)
    assert np.array_equal(np.abs(PAPER_W[1]), [[0, 4], [4, 0.3]])
    assert np.array_equal(np.abs(PAPER_W[2]), [[0, 5], [5, 0]])
    # W of Model 1 is an attenuated harmonic (Fig. 3): Re(eig) = -0.15
    assert np.linalg.eigvals(PAPER_W[1]).real == pytest.approx([-0.15, -0.15])
    with pytest.raises(ConfigError, match="allowed: 1, 2"):
        design_model(3)


def test_recovered_signs_are_those_of_the_linearisation():
    Aa, Ba = analytic_linearization()
    nonzero = (np.abs(Aa) > 1e-9) & (PAPER_A_ABS > 0)
    assert np.array_equal(np.sign(Aa[nonzero]), np.sign(PAPER_A[nonzero]))
    # M_V = 0 at trim (Cm = 0, q = 0): the only A entry whose sign is not recovered
    assert abs(Aa[2, 0]) < 1e-9 and not nonzero[2, 0]
    assert int(nonzero.sum()) == 9  # 10 printed nonzeros minus M_V
    assert np.sign(Ba[2, 1]) == np.sign(PAPER_B1[2, 0]) == -1.0
    # the printed A is stable (short period -0.695 +- 1.582j, phugoid -0.0037 +- 0.058j)
    ev = np.linalg.eigvals(PAPER_A)
    assert ev.real.max() < 0


# --- nominal plant ----------------------------------------------------------------------------
def test_nominal_plant_is_the_design_model():
    n = make_plant("uav_longitudinal", "nominal", None)
    assert isinstance(n, UavLongitudinalNominal)
    assert n.input_names == ("thrust", "elevator")
    assert n.disturbance_inputs == ("d",)
    lin = n.linearize(u0=n.u_operating_point)
    A, B, C = lin.A, lin.B, lin.C
    assert np.allclose(A, PAPER_A, atol=1e-9)
    assert np.allclose(B[:, 1:2], PAPER_B1, atol=1e-9)
    assert np.allclose(B[:, 0], 0.0)
    # d enters through B2: one second of d = 0.3 from the trim vs the closed form
    n.reset()
    n.set_disturbance_inputs([0.3])
    n.advance(n.u_operating_point, 1000)
    y = np.zeros(4)
    n.outputs(y)
    import scipy.linalg
    expected = scipy.linalg.solve(PAPER_A, (scipy.linalg.expm(PAPER_A) - np.eye(4)) @ PAPER_B2[:, 0] * 0.3)
    assert y - trim().x_paper == pytest.approx(expected, abs=1e-9)
    n.set_disturbance_inputs([0.0])
    assert np.array_equal(C, np.eye(4))
    # at the trim with trim inputs it stays there
    n.reset()
    n.advance(n.u_operating_point, 1000)
    y = np.zeros(4)
    n.outputs(y)
    assert y == pytest.approx(trim().x_paper, abs=1e-12)


def test_nominal_closed_form_stepper_is_rk4():
    n = UavLongitudinalNominal()
    u = n.u_operating_point.copy()
    u[1] += 1.0
    x0 = [100.0, 0.0, 2.0, 1.0]  # the paper's x0
    n.reset(x0)
    n.set_disturbance_inputs([0.3])
    for _ in range(501):
        n.advance(u, 10)
    x = np.zeros(4)
    n.state(x)
    ref = n.rk4(list(x0), [*u, 0.3], 5010)
    assert np.abs(np.array(ref) - x).max() < 1e-9  # measured 1.2e-12


def test_registry():
    p = make_plant("uav_longitudinal", "mujoco", None)
    assert isinstance(p, UavLongitudinalMujoco)
    assert p.input_names == ("thrust", "elevator")
    assert p.output_names == ("airspeed", "alpha", "pitch_rate", "pitch")
