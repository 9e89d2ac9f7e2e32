"""Plant layer behaviour (mjfault.plants.base / nominal / make_plant), on the flexible link."""

import math

import mujoco
import numpy as np
import pytest

from mjfault.errors import ConfigError, SimulationDiverged
from mjfault.plants import PLANT_KINDS, make_plant, plant_names
from mjfault.design_models.flexible_link import J_L
from mjfault.plants.flexible_link import FlexibleLinkMujoco, FlexibleLinkNominal, PAPER_X0, S_L


@pytest.fixture
def mj():
    return FlexibleLinkMujoco()


@pytest.fixture
def nom():
    return FlexibleLinkNominal()


def state_of(plant):
    x = np.zeros(len(plant.state_names))
    plant.state(x)
    return x


def outputs_of(plant):
    y = np.zeros(len(plant.output_names))
    plant.outputs(y)
    return y


# --- reset ----------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["mujoco", "nominal"])
def test_reset_goes_to_keyframe_or_x0(kind):
    plant = make_plant("flexible_link", kind, 1e-4)
    u = np.zeros(len(plant.input_names))
    u[0] = 3.0
    plant.reset(PAPER_X0)
    np.testing.assert_array_equal(state_of(plant), PAPER_X0)
    plant.advance(u, 25)
    assert plant.time == pytest.approx(25e-4, abs=1e-15)
    assert np.abs(state_of(plant) - PAPER_X0).max() > 1e-4
    plant.reset()
    np.testing.assert_array_equal(state_of(plant), np.zeros(4))
    assert plant.time == 0.0
    np.testing.assert_array_equal(outputs_of(plant), np.zeros(3))


@pytest.mark.parametrize("kind", ["mujoco", "nominal"])
def test_reset_rejects_bad_x0(kind):
    plant = make_plant("flexible_link", kind, 1e-4)
    with pytest.raises(ConfigError, match=r"x0 has 3 values; the plant has 4 states \(theta_m, omega_m, theta_l, omega_l\)"):
        plant.reset([1.0, 2.0, 3.0])
    with pytest.raises(ConfigError, match="not finite in theta_l"):
        plant.reset([0.0, 0.0, math.nan, 0.0])


def test_mujoco_reset_restores_ctrl_and_clears_warnings(mj):
    mj.advance(np.array([4.0]), 3)
    assert mj.data.ctrl[0] == 4.0
    mj.data.warning.number[2] = 1  # as if a warning had been counted
    mj.reset()
    assert mj.data.ctrl[0] == 0.0
    assert not mj.data.warning.number.any()


# --- outputs ----------------------------------------------------------------------------------
def test_mujoco_outputs_are_consistent_with_state_after_advance(mj):
    mj.reset(PAPER_X0)
    mj.advance(np.array([2.0]), 10)
    x = state_of(mj)
    # MuJoCo's own sensordata still describes the state one step back ...
    raw = mj.data.sensordata[:3].copy()
    assert np.abs(raw - x[[0, 1, 3]]).max() > 1e-4
    # ... outputs() evaluates the sensors at the current state
    np.testing.assert_array_equal(outputs_of(mj), x[[0, 1, 3]])
    np.testing.assert_array_equal(mj.data.sensordata[3], x[2])  # theta_l, logged only


def test_outputs_calls_do_not_change_the_trajectory():
    a, b = FlexibleLinkMujoco(), FlexibleLinkMujoco()
    y = np.zeros(3)
    for plant, read in ((a, True), (b, False)):
        plant.reset(PAPER_X0)
        for k in range(200):
            plant.advance(np.array([math.sin(0.01 * k)]), 10)
            if read:
                plant.outputs(y)
    np.testing.assert_array_equal(state_of(a), state_of(b))


def test_nominal_outputs_are_C_x(nom):
    nom.reset(PAPER_X0)
    nom.advance(np.array([1.0, 0.5]), 10)
    x = state_of(nom)
    np.testing.assert_array_equal(outputs_of(nom), x[[0, 1, 3]])


# --- parameters -------------------------------------------------------------------------------
def test_set_dof_damping_changes_the_acceleration_exactly(mj):
    mj.reset([0.0, 0.0, 0.0, 1.0])  # only omega_l = 1 rad/s: the link torque is friction alone
    np.testing.assert_array_equal(mj.get_parameter("dof", "link", "damping"), [S_L])
    qacc0 = mj.data.qacc[1]
    assert qacc0 == pytest.approx(-S_L / J_L, rel=1e-12)
    mj.set_parameter("dof", "link", "damping", [0.5])
    mujoco.mj_forward(mj.model, mj.data)
    assert mj.data.qacc[1] - qacc0 == pytest.approx(-(0.5 - S_L) / J_L, rel=1e-12)
    np.testing.assert_array_equal(mj.get_parameter("dof", "link", "damping"), [0.5])
    # and it survives reset (a parameter fault restores it, not reset)
    mj.reset()
    assert mj.model.dof_damping[1] == 0.5


def test_get_parameter_returns_a_copy(mj):
    gear = mj.get_parameter("actuator", "motor", "gear")
    assert gear.shape == (6,)
    gear[0] = 99.0
    assert mj.model.actuator_gear[0, 0] == 0.08


def test_other_elements_are_reachable(mj):
    assert mj.get_parameter("body", "link", "mass")[0] == 0.21
    assert mj.get_parameter("tendon", "joint_spring", "stiffness")[0] == 0.18
    np.testing.assert_array_equal(mj.get_parameter("option", None, "gravity"), [0, 0, -9.81])
    assert mj.get_parameter("joint", "link", "qposadr")[0] == 1
    assert mj.get_parameter("geom", "link_bar", "size").shape == (3,)
    mj.set_parameter("option", None, "gravity", [0.0, 0.0, -1.62])  # the Moon
    mj.set_parameter("actuator", "motor", "gear", [0.04, 0, 0, 0, 0, 0])
    mj.reset([0.0, 0.0, 0.5, 0.0])
    mj.data.ctrl[0] = 1.0
    mujoco.mj_forward(mj.model, mj.data)
    assert mj.data.qacc[1] == pytest.approx((-0.18 * 0.5 - 0.21 * 1.62 * 0.15 * math.sin(0.5)) / J_L, rel=1e-12)
    assert mj.data.qacc[0] == pytest.approx((0.18 * 0.5 + 0.04) / 0.0037, rel=1e-12)


@pytest.mark.parametrize(
    "args, message",
    [
        (("link", "link", "damping"), "unknown element; allowed: joint, dof, body, geom, actuator, tendon, numeric, option"),
        (("dof", "elbow", "damping"), "no joint named 'elbow' in .*allowed: 'motor', 'link'"),
        (("dof", "link", "dampness"), "unknown field; allowed: .*damping.*frictionloss"),
        (("joint", "link", "damping"), "'damping' is a dof field: use element 'dof'"),
        (("tendon", "spring", "stiffness"), "no tendon named 'spring'.*allowed: 'joint_spring'"),
        (("actuator", "motor", "torque"), "unknown field; allowed: .*gear"),
        (("option", "global", "gravity"), "element 'option' takes no target"),
        (("option", None, "timestep"), "set the step with physics_dt"),
        (("body", None, "mass"), "target must be the name of a body"),
    ],
)
def test_unknown_parameters_raise_config_error_naming_what_is_allowed(mj, args, message):
    with pytest.raises(ConfigError, match=message):
        mj.get_parameter(*args)
    with pytest.raises(ConfigError, match=message):
        mj.set_parameter(*args, 1.0)


def test_set_parameter_checks_the_value(mj):
    with pytest.raises(ConfigError, match=r"has 1 entries; the field has 6 \(now \[0.08, 0.0"):
        mj.set_parameter("actuator", "motor", "gear", 0.04)
    with pytest.raises(ConfigError, match="not finite"):
        mj.set_parameter("dof", "link", "damping", math.nan)
    with pytest.raises(ConfigError, match="not settable"):
        mj.set_parameter("joint", "link", "qposadr", 0)
    with pytest.raises(ConfigError, match="not numeric"):
        mj.set_parameter("dof", "link", "damping", "a lot")


def test_nominal_parameters(nom):
    assert nom.get_parameter("nominal", "link_friction", "value")[0] == S_L
    assert nom.get_parameter("tendon", "joint_spring", "stiffness")[0] == 0.18  # MuJoCo spelling
    nom.set_parameter("nominal", "stiffness", "value", [0.36])
    nom.reset([1.0, 0.0, 0.0, 0.0])
    A = nom.linearize([1.0, 0.0, 0.0, 0.0]).A
    assert A[1, 0] == pytest.approx(-0.36 / 0.0037, rel=1e-8)
    with pytest.raises(ConfigError, match=r"element='dof' target='link' field='armature' does not exist "
                                          r"on the nominal plant; allowed: \('nominal', 'motor_inertia', 'value'\)"):
        nom.get_parameter("dof", "link", "armature")
    with pytest.raises(ConfigError, match="allowed: one finite number"):
        nom.set_parameter("nominal", "link_friction", "value", [1.0, 2.0])


# --- divergence -------------------------------------------------------------------------------
def first_warning_time_bare(xml_path, dt, stiffness, x0):
    """Reference: the same set-up stepped one step at a time with plain MuJoCo."""
    m = mujoco.MjModel.from_xml_path(xml_path)
    m.opt.timestep = dt
    m.tendon_stiffness[0] = stiffness
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[:] = [x0[0], x0[2]]
    d.qvel[:] = [x0[1], x0[3]]
    for _ in range(10_000):
        t = d.time
        mujoco.mj_step(m, d)
        if d.warning.number.any():
            return t, mujoco.mjtWarning(int(np.flatnonzero(d.warning.number)[0])).name
    raise AssertionError("the reference set-up did not diverge")


def test_unstable_step_raises_simulation_diverged_with_time_and_channel():
    # k = 1e5 N m/rad on Jm: omega = 5200 rad/s, omega*dt = 52 >> RK4's limit 2.8
    plant = FlexibleLinkMujoco(physics_dt=1e-2)
    plant.set_parameter("tendon", "joint_spring", "stiffness", 1e5)
    plant.reset(PAPER_X0)
    t_ref, channel_ref = first_warning_time_bare(plant.xml_path, 1e-2, 1e5, PAPER_X0)
    with pytest.raises(SimulationDiverged) as info:
        for _ in range(100):
            plant.advance(np.zeros(1), 20)
    exc = info.value
    assert exc.channel == channel_ref == "mjWARN_BADQACC"
    assert exc.time == t_ref == pytest.approx(0.01)
    assert "t = 0.01 s" in str(exc) and "joint 'motor'" in str(exc) and "step 2 of 20" in str(exc)


def test_huge_velocity_is_caught_by_mujocos_check_and_named(mj):
    mj.reset([0.0, 0.0, 0.0, 2e10])  # finite, but above MuJoCo's 1e10 sanity bound
    with pytest.raises(SimulationDiverged, match=r"t = 0 s .*mjWARN_BADQVEL at dof 1 \(joint 'link'\)") as info:
        mj.advance(np.zeros(1), 10)
    assert info.value.channel == "mjWARN_BADQVEL" and info.value.time == 0.0


def test_nan_input_raises_bad_ctrl_at_the_current_time(mj):
    mj.reset(PAPER_X0)
    mj.advance(np.zeros(1), 5)
    with pytest.raises(SimulationDiverged, match="channel mjWARN_BADCTRL.*actuator 'motor'") as info:
        mj.advance(np.array([math.nan]), 10)
    assert info.value.channel == "mjWARN_BADCTRL"
    assert info.value.time == pytest.approx(5e-4, abs=1e-15)


def test_nominal_divergence_names_time_and_state(nom):
    nom.set_parameter("nominal", "link_friction", "value", -1e6)  # omega_l grows 1e7 /s
    nom.reset(PAPER_X0)
    with pytest.raises(SimulationDiverged) as info:
        for _ in range(100):
            nom.advance(np.zeros(2), 10)
    assert info.value.channel == "omega_l"
    # lambda h = -1e6/J_L * 1e-4 = 1075: RK4 multiplies omega_l by ~(lambda h)^4/24
    # = 5.6e10 per step, so 1.5 * 5.6e10^n passes 1.8e308 at n = 29; sin(inf) then fails
    assert info.value.time == pytest.approx(29e-4, abs=1e-12)
    with pytest.raises(SimulationDiverged, match="non-finite input fault_input") as info:
        FlexibleLinkNominal().advance(np.array([0.0, math.inf]), 1)
    assert info.value.channel == "fault_input" and info.value.time == 0.0


@pytest.mark.parametrize("kind", ["mujoco", "nominal"])
def test_advance_rejects_nonpositive_nsteps(kind):
    plant = make_plant("flexible_link", kind, 1e-4)
    with pytest.raises(ConfigError, match="nsteps = 0; allowed: >= 1"):
        plant.advance(np.zeros(len(plant.input_names)), 0)


# --- registry ---------------------------------------------------------------------------------
def test_make_plant_registry_errors():
    assert "flexible_link" in plant_names() and PLANT_KINDS == ("mujoco", "nominal")
    with pytest.raises(ConfigError, match="plant = 'crane'; allowed: bicycle_car, flexible_link"):
        make_plant("crane", "mujoco", 1e-4)
    with pytest.raises(ConfigError, match="kind = 'real'; allowed: mujoco, nominal"):
        make_plant("flexible_link", "real", 1e-4)
    with pytest.raises(ConfigError, match="unknown option.*colour; allowed: xml_path"):
        make_plant("flexible_link", "mujoco", 1e-4, colour="red")
    with pytest.raises(ConfigError, match="physics_dt = -0.001; allowed: a finite number > 0"):
        make_plant("flexible_link", "mujoco", -1e-3)
    with pytest.raises(ConfigError, match="physics_dt = 'fast' is not a number"):
        make_plant("flexible_link", "nominal", "fast")


def test_missing_names_in_the_model_are_config_errors(tmp_path):
    xml = tmp_path / "no_key.xml"
    text = open(FlexibleLinkMujoco().xml_path).read()
    xml.write_text(text.replace('<key name="operating_point"', '<key name="home"'))
    with pytest.raises(ConfigError, match="has no keyframe 'operating_point'"):
        FlexibleLinkMujoco(xml_path=xml)
    xml.write_text(text.replace('<jointvel name="omega_l"', '<jointvel name="w_l"'))
    with pytest.raises(ConfigError, match="output: no sensor named 'omega_l'.*'w_l'"):
        FlexibleLinkMujoco(xml_path=xml)


