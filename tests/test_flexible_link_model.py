"""The flexible-link MJCF and its two plants against seed 004, eq. (27)-(29).

What is proven here:
* the MJCF is well formed (compiles, everything named, keyframe) and its
  numbers are the Python constants of ``mjfault.plants.flexible_link``;
* MuJoCo's dynamics *are* eq. (28) plus the link friction xi through Gamma,
  at random states (qacc), in linearisation, and along trajectories;
* the nominal ODE plant is the design model exactly when its link friction
  is 0, and the MuJoCo plant when it is S_L.
"""

import math

import mujoco
import numpy as np
import pytest

from mjfault.errors import ConfigError
from mjfault.plants import make_plant
from mjfault.design_models.flexible_link import (
    GRAVITY, J_L, J_M, K_SPRING, K_TAU, LINK_COM, LINK_MASS, OUTPUT_NAMES, PAPER_E, STATE_NAMES, S_M,
    design_model,
)
from mjfault.plants.flexible_link import (
    FAULT_INPUT, FlexibleLinkMujoco, FlexibleLinkNominal, OPERATING_POINT, PAPER_X0, PHYSICS_DT, S_L,
    _nominal_rhs, perturbation,
)
from mjfault.models import model_path

MGB_JL = LINK_MASS * GRAVITY * LINK_COM / J_L


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(model_path("flexible_link")))


def name(m, objtype, i):
    return mujoco.mj_id2name(m, objtype, i)


def sine(t):
    """The test input [V]: large enough to swing the link, inside the +-30 V ctrlrange."""
    return 5.0 * math.sin(2.0 * math.pi * t) + 2.0 * math.sin(7.0 * t)


def run(plant, x0, seconds, fa=0.0, nsub=10):
    """Trajectory (control instants, every nsub physics steps) under the sine input."""
    plant.reset(x0)
    n = int(round(seconds / (plant.physics_dt * nsub)))
    xs = np.zeros((n + 1, 4))
    u = np.zeros(len(plant.input_names))
    plant.state(xs[0])
    for k in range(n):
        u[0] = sine(k * nsub * plant.physics_dt)
        if u.shape[0] > 1:
            u[1] = fa
        plant.advance(u, nsub)
        plant.state(xs[k + 1])
    return xs


# --- the MJCF itself ----------------------------------------------------------------------------
def test_model_names_and_keyframe(model):
    # every element named: tests/test_contracts.py, over every registered plant
    assert [name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(2)] == ["motor", "link"]
    assert [name(model, mujoco.mjtObj.mjOBJ_SENSOR, i) for i in range(4)] == [
        "theta_m", "omega_m", "omega_l", "theta_l"]
    key = model.key("operating_point")
    np.testing.assert_array_equal(key.qpos, [0.0, 0.0])
    np.testing.assert_array_equal(key.qvel, [0.0, 0.0])
    np.testing.assert_array_equal(key.ctrl, [0.0])
    # the scene (optional look) compiles to the same dynamics
    scene = mujoco.MjModel.from_xml_path(str(model_path("flexible_link", "scene.xml")))
    assert (scene.nq, scene.nv, scene.nu, scene.nsensor) == (2, 2, 1, 4)


def test_xml_numbers_equal_python_constants(model):
    m = model
    assert m.opt.timestep == PHYSICS_DT
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -GRAVITY])
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    motor_body, link_body = m.body("motor_rotor").id, m.body("link").id
    jm, jl = m.joint("motor").id, m.joint("link").id
    # parallel horizontal hinge axes through the bodies' origins, bodies unrotated
    for j in (jm, jl):
        assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_array_equal(m.jnt_axis[j], [0.0, 1.0, 0.0])
        np.testing.assert_array_equal(m.jnt_pos[j], [0.0, 0.0, 0.0])
        np.testing.assert_array_equal(m.body_quat[m.jnt_bodyid[j]], [1.0, 0.0, 0.0, 0.0])
    assert m.body_pos[motor_body][0] == 0.0 and m.body_pos[motor_body][2] == 0.0
    np.testing.assert_array_equal(m.body_pos[link_body], [0.0, 0.0, 0.0])
    # motor: COM on the axis, inertia J_M about it
    np.testing.assert_array_equal(m.body_ipos[motor_body], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(m.body_iquat[motor_body], [1.0, 0.0, 0.0, 0.0])
    assert m.body_inertia[motor_body][1] == J_M
    # link: m, COM at b below the axis, I_com + m b^2 = J_L
    assert m.body_mass[link_body] == LINK_MASS
    np.testing.assert_array_equal(m.body_ipos[link_body], [0.0, 0.0, -LINK_COM])
    np.testing.assert_array_equal(m.body_iquat[link_body], [1.0, 0.0, 0.0, 0.0])
    assert m.body_inertia[link_body][1] + LINK_MASS * LINK_COM**2 == pytest.approx(J_L, rel=1e-15)
    # friction, no armature
    assert m.dof_damping[m.jnt_dofadr[jm]] == S_M
    assert m.dof_damping[m.jnt_dofadr[jl]] == S_L
    np.testing.assert_array_equal(m.dof_armature, [0.0, 0.0])
    np.testing.assert_array_equal(m.jnt_stiffness, [0.0, 0.0])
    # joint spring: tendon length = theta_l - theta_m, stiffness k, rest length 0
    t = m.tendon("joint_spring").id
    assert m.tendon_stiffness[t] == K_SPRING
    np.testing.assert_array_equal(m.tendon_lengthspring[t], [0.0, 0.0])
    assert m.tendon_damping[t] == 0.0
    adr, num = m.tendon_adr[t], m.tendon_num[t]
    coefs = {int(m.wrap_objid[i]): float(m.wrap_prm[i]) for i in range(adr, adr + num)}
    assert coefs == {jl: 1.0, jm: -1.0}
    # amplifier: torque = K_TAU * ctrl on the motor joint
    a = m.actuator("motor").id
    assert m.actuator_trnid[a][0] == jm
    np.testing.assert_array_equal(m.actuator_gear[a], [K_TAU, 0, 0, 0, 0, 0])
    assert m.actuator_ctrllimited[a] == 1
    np.testing.assert_array_equal(m.actuator_ctrlrange[a], [-30.0, 30.0])


def test_two_seconds_from_paper_x0_without_warnings():
    plant = FlexibleLinkMujoco()
    xs = run(plant, PAPER_X0, 2.0)
    np.testing.assert_array_equal(plant.data.warning.number, np.zeros(mujoco.mjtWarning.mjNWARNING))
    assert np.all(np.isfinite(xs))
    assert plant.time == pytest.approx(2.0, abs=1e-9)
    # it really swings: the link moves more than 1 rad away from where it started
    assert np.ptp(xs[:, 2]) > 1.0


# --- MuJoCo = design model + Gamma xi ---------------------------------------------------------
def analytic_linear_model():
    """Eq. (28) linearised at the operating point, with the true plant's link friction."""
    dm = design_model()
    A = dm.A.copy()
    A[3, 2] -= MGB_JL  # -mgb/Jl sin(x3) ~ -mgb/Jl x3
    A[3, 3] = -S_L / J_L  # Gamma xi
    return A, dm.B[:, :1], dm.C, np.zeros((3, 1))


def test_linearize_matches_analytic_model():
    A, B, C, D = analytic_linear_model()
    plant = FlexibleLinkMujoco()
    lin = plant.linearize(np.zeros(4), np.zeros(1), eps=1e-6)
    A_, B_, C_, D_ = lin.A, lin.B, lin.C, lin.D
    # The only truncation error is sin's: mgb/Jl * eps^2 / 6 = 5.54e-13, measured
    # 5.54e-13 in A[3, 2]; B, C, D are exact (0.0). Tolerance 1e-11: 18x margin.
    assert np.abs(A_ - A).max() < 1e-11
    assert abs(A_[3, 2] - A[3, 2]) == pytest.approx(MGB_JL * 1e-12 / 6, rel=0.05)
    np.testing.assert_allclose(B_, B, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(C_, C)
    np.testing.assert_array_equal(D_, D)
    # the printed numbers of the transformed model (B2, A4) are these entries
    assert B_[1, 0] == pytest.approx(21.6216, abs=5e-5)
    assert A_[1, 2] == pytest.approx(48.6486, abs=5e-5)
    assert A_[3, 0] == pytest.approx(1.9355, abs=5e-5)  # k/Jl (A4 prints -k/Jl)


def test_linearize_keeps_the_simulation_state():
    plant = FlexibleLinkMujoco()
    plant.reset(PAPER_X0)
    plant.advance(np.array([1.0]), 7)
    before, after = np.zeros(4), np.zeros(4)
    plant.state(before)
    t = plant.time
    plant.linearize(np.zeros(4), np.zeros(1))
    plant.state(after)
    np.testing.assert_array_equal(before, after)
    assert plant.time == t and plant.data.ctrl[0] == 1.0


def test_mujoco_accelerations_are_design_model_plus_gamma_xi():
    plant = FlexibleLinkMujoco()
    dm = design_model()
    m, d = plant.model, plant.data
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(200):
        x = rng.uniform(-4.0, 4.0, 4)
        u = rng.uniform(-30.0, 30.0)
        plant.reset(x)
        d.ctrl[0] = u
        mujoco.mj_forward(m, d)
        expected = dm.A @ x + dm.B @ dm.phi(x, u) + dm.Gamma[:, 0] * perturbation(x[3])
        got = np.array([d.qvel[0], d.qacc[0], d.qvel[1], d.qacc[1]])
        worst = max(worst, np.abs(got - expected).max())
    # measured 1.1e-13 with |qacc| up to 860 rad/s^2 (rounding); 9x margin
    assert worst < 1e-12


# --- nominal plant ------------------------------------------------------------------------------
@pytest.mark.parametrize("variant", ["paper", "motor"])
def test_nominal_rhs_is_the_design_model(variant):
    dm = design_model(variant)
    plant = FlexibleLinkNominal(fault_distribution=variant)
    rng = np.random.default_rng(5)
    for friction in (0.0, S_L):
        plant.set_parameter("nominal", "link_friction", "value", friction)
        for _ in range(100):
            x, u, fa = rng.uniform(-4, 4, 4), rng.uniform(-30, 30), rng.uniform(-3, 3)
            got = np.array(_nominal_rhs(list(x), [u, fa], plant._coef))
            expected = dm.A @ x + dm.B @ dm.phi(x, u) + dm.E[:, 0] * fa
            if friction:
                expected += dm.Gamma[:, 0] * perturbation(x[3], friction)
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("variant", ["paper", "motor"])
def test_unrolled_stepper_is_the_generic_rk4(variant):
    plant = FlexibleLinkNominal(fault_distribution=variant)
    x0, u = list(PAPER_X0), [3.0, 0.7]
    fast = plant._stepper(x0, u, plant._coef, plant.physics_dt, 5000)
    ref = plant.rk4(x0, u, 5000)
    # same operations, partly in another association order: rounding only (measured
    # 0.0 for 'paper', 3.6e-15 for 'motor' after 5000 steps)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-13)


def test_fault_input_column_is_E():
    lin = FlexibleLinkNominal(fault_distribution="paper").linearize()
    A, B, C, D = lin.A, lin.B, lin.C, lin.D
    np.testing.assert_allclose(B[:, 1], PAPER_E, rtol=0, atol=1e-9)
    lin = FlexibleLinkNominal(fault_distribution="motor").linearize()
    A, B, C, D = lin.A, lin.B, lin.C, lin.D
    np.testing.assert_allclose(B[:, 1], B[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(B[:, 0], [0, K_TAU / J_M, 0, 0], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(C, design_model().C)
    with pytest.raises(ConfigError, match="fault_distribution = 'bogus'; allowed: 'paper'"):
        FlexibleLinkNominal(fault_distribution="bogus")


def test_nominal_and_mujoco_agree_at_the_operating_point_names():
    mj, nom = FlexibleLinkMujoco(), FlexibleLinkNominal()
    assert mj.state_names == nom.state_names == STATE_NAMES
    assert mj.output_names == nom.output_names == OUTPUT_NAMES
    assert mj.input_names == ("motor",) and nom.input_names == ("motor", FAULT_INPUT)
    a, b = np.zeros(4), np.zeros(4)
    mj.reset()
    nom.reset()
    mj.state(a)
    nom.state(b)
    np.testing.assert_array_equal(a, OPERATING_POINT)
    np.testing.assert_array_equal(b, OPERATING_POINT)
    assert nom.physics_dt == mj.physics_dt == PHYSICS_DT


def test_nominal_with_link_friction_tracks_mujoco():
    """Same equations, same RK4, same step: the 2 s gap is rounding only."""
    mj = run(FlexibleLinkMujoco(), PAPER_X0, 2.0)
    nom = run(FlexibleLinkNominal(), PAPER_X0, 2.0)
    gap = np.abs(mj - nom).max()
    # measured 1.4e-14 over 2 s of large swings (theta_m up to 8 rad, omega_m up to 48
    # rad/s); 70x margin
    assert gap < 1e-12, gap


def test_zero_link_friction_on_both_is_the_bare_design_model():
    """MuJoCo with S_L = 0 is eq. (28) without xi; with S_L it differs by xi alone."""
    mj_plant, nom_plant = FlexibleLinkMujoco(), FlexibleLinkNominal()
    mj_plant.set_parameter("dof", "link", "damping", 0.0)
    nom_plant.set_parameter("nominal", "link_friction", "value", 0.0)
    mj0 = run(mj_plant, PAPER_X0, 2.0)
    nom0 = run(nom_plant, PAPER_X0, 2.0)
    assert np.abs(mj0 - nom0).max() < 1e-12
    # The friction S_L really matters over 2 s: the MuJoCo plant with friction
    # leaves the frictionless design model (measured 0.263 rad in theta_l,
    # 0.359 rad/s in omega_l; the frictionless pair agrees to 3.6e-14).
    mj = run(FlexibleLinkMujoco(), PAPER_X0, 2.0)
    gap = np.abs(mj - nom0).max(axis=0)
    assert gap[2] > 0.2 and gap[3] > 0.3, gap


def test_motor_fault_on_nominal_equals_a_voltage_bias_on_mujoco():
    """design_model("motor"): fa [V] on fault_input is fa added to the amplifier input."""
    fa = 1.5
    nom = run(FlexibleLinkNominal(fault_distribution="motor"), PAPER_X0, 1.0, fa=fa)
    mj_plant = FlexibleLinkMujoco()
    mj_plant.reset(PAPER_X0)
    xs = np.zeros((nom.shape[0], 4))
    mj_plant.state(xs[0])
    for k in range(nom.shape[0] - 1):
        mj_plant.advance(np.array([sine(k * 10 * PHYSICS_DT) + fa]), 10)
        mj_plant.state(xs[k + 1])
    assert np.abs(xs - nom).max() < 1e-12  # measured 1.6e-14


def test_disturbance_xi_follows_the_current_link_friction():
    mj, nom = FlexibleLinkMujoco(), FlexibleLinkNominal()
    for plant in (mj, nom):
        plant.reset(PAPER_X0)
        assert plant.disturbances() == {"xi": pytest.approx(-S_L / J_L * PAPER_X0[3], rel=1e-15)}
        plant.set_parameter("dof", "link", "damping", 0.05)  # the alias works on the nominal too
        assert plant.disturbances()["xi"] == pytest.approx(-0.05 / J_L * PAPER_X0[3], rel=1e-15)
    assert nom.get_parameter("nominal", "link_friction", "value")[0] == 0.05


def test_make_plant_builds_both_kinds():
    mj = make_plant("flexible_link", "mujoco", 2e-4)
    assert isinstance(mj, FlexibleLinkMujoco) and mj.physics_dt == 2e-4 == mj.model.opt.timestep
    assert make_plant("flexible_link", "mujoco", None).physics_dt == PHYSICS_DT
    nom = make_plant("flexible_link", "nominal", 1e-3, fault_distribution="motor")
    assert isinstance(nom, FlexibleLinkNominal) and nom.physics_dt == 1e-3
    assert nom.fault_distribution == "motor"
