"""The hydraulic-slider MJCF and its two plants against seed 000, eqs. (1)-(9), section 6.1.

What is proven here:
* the MJCF is well formed (compiles, everything named, keyframe at an equilibrium)
  and its numbers are the Python constants of ``mjfault.plants.hydraulic_slider``;
* its linearisation is eq. (1)-(2), (6)-(7) differentiated by hand, and its
  mechanical rows are the printed Phi, Theta to their printed digits;
* 2 s of sinusoidal pump input: no warning, no NaN, pressures in [0, relief];
* end stops hold, static friction holds, and the parameter faults (leakage,
  friction, payload) change the dynamics;
* the nominal plant is the design model (9).
"""

import math
import time

import mujoco
import numpy as np
import pytest

from mjfault.errors import ConfigError
from mjfault.models import model_path
from mjfault.plants import make_plant
from mjfault.design_models.hydraulic_slider import M_P, PAPER_PHI, PAPER_PSI, PAPER_THETA, design_model
from mjfault.plants.hydraulic_slider import (
    ACCUMULATOR_PRESSURE, BETA, B_V, CHECK_VALVE_CONDUCTANCE, COULOMB_FRICTION, D_P, FAULT_INPUT,
    HydraulicSliderMujoco, HydraulicSliderNominal, K_SP, LEAKAGE, LOAD_MASS, P1_OP, P2_OP, PHYSICS_DT,
    PISTON_MASS, RELIEF_PRESSURE, S1, S2, STRIBECK_FRICTION, STROKE, V01, V02, _nominal_rhs,
)


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(model_path("hydraulic_slider")))


def name(m, objtype, i):
    return mujoco.mj_id2name(m, objtype, i)


def run(plant, u_of_t, seconds, nsub=10, x0=None):
    """(t, state, outputs) at the control instants, u held for nsub physics steps."""
    plant.reset(x0)
    n = int(round(seconds / (plant.physics_dt * nsub)))
    xs = np.zeros((n + 1, len(plant.state_names)))
    ys = np.zeros((n + 1, len(plant.output_names)))
    u = np.zeros(len(plant.input_names))
    plant.state(xs[0])
    plant.outputs(ys[0])
    for k in range(n):
        u[0] = u_of_t(k * nsub * plant.physics_dt)
        plant.advance(u, nsub)
        plant.state(xs[k + 1])
        plant.outputs(ys[k + 1])
    return xs, ys


def reference(t):
    """Eq. (87) in metres (the paper's units are centimetres, README)."""
    return 0.01 * (1.5 * math.sin(0.975 * t) + 1.5)


def pid_run(plant, seconds=6.0, kp=2e7, ki=2e7):
    """PI position loop on the load pressure (1 ms control step); returns max |e| on [1, T]."""
    plant.reset()
    y = np.zeros(len(plant.output_names))
    u = np.zeros(len(plant.input_names))
    integ, worst, dt = 0.0, 0.0, 1e-3
    for k in range(int(round(seconds / dt))):
        plant.outputs(y)
        e = reference(k * dt) - y[0]
        if k * dt >= 1.0:
            worst = max(worst, abs(e))
        integ += e * dt
        u[0] = kp * e + ki * integ
        plant.advance(u, int(round(dt / plant.physics_dt)))
    return worst


# --- the MJCF itself ----------------------------------------------------------------------------
def test_model_names_and_keyframe(model):
    # every element named: tests/test_contracts.py, over every registered plant
    assert [name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(4)] == [
        "chamber1", "chamber2", "pump", "load_pressure"]
    assert [name(model, mujoco.mjtObj.mjOBJ_SENSOR, i) for i in range(5)] == [
        "position", "velocity", "p1", "p2", "hydraulic_force"]
    key = model.key("operating_point")
    np.testing.assert_array_equal(key.qpos, [0.0])
    np.testing.assert_array_equal(key.qvel, [0.0])
    np.testing.assert_allclose(key.act, [P1_OP, P2_OP], rtol=1e-15)
    np.testing.assert_array_equal(key.ctrl, [0.0, 0.0, 0.0, 0.0])
    scene = mujoco.MjModel.from_xml_path(str(model_path("hydraulic_slider", "scene.xml")))
    assert (scene.nq, scene.nv, scene.nu, scene.na, scene.nsensor) == (1, 1, 4, 2, 5)


def test_xml_numbers_equal_python_constants(model):
    m = model
    assert m.opt.timestep == PHYSICS_DT
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    j = m.joint("piston").id
    assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_SLIDE
    np.testing.assert_array_equal(m.jnt_axis[j], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(m.jnt_range[j], [-STROKE, STROKE])
    assert m.jnt_limited[j] == 1
    assert m.jnt_stiffness[j] == K_SP and m.qpos_spring[0] == 0.0
    assert m.dof_damping[0] == B_V and m.dof_armature[0] == 0.0
    assert m.dof_frictionloss[0] == COULOMB_FRICTION + STRIBECK_FRICTION
    assert m.body("piston").mass[0] == PISTON_MASS and m.body("load").mass[0] == LOAD_MASS
    assert m.body("piston").subtreemass[0] == M_P
    g = m.actuator_gear
    assert g[m.actuator("chamber1").id, 0] == S1 and g[m.actuator("chamber2").id, 0] == -S2
    for a in ("chamber1", "chamber2"):
        i = m.actuator(a).id
        assert m.actuator_dyntype[i] == mujoco.mjtDyn.mjDYN_INTEGRATOR
        np.testing.assert_array_equal(m.actuator_actrange[i], [0.0, RELIEF_PRESSURE])
    for a in ("pump", "load_pressure"):
        assert m.actuator_gainprm[m.actuator(a).id, 0] == 0.0  # command carriers: no force
    np.testing.assert_allclose(m.actuator_ctrlrange[m.actuator("pump").id], [-100 * math.pi, 100 * math.pi])


def test_operating_point_is_an_equilibrium_of_the_mechanics():
    plant = HydraulicSliderMujoco()
    y = np.zeros(4)
    plant.outputs(y)
    np.testing.assert_allclose(y, [0.0, 0.0, P1_OP, P2_OP], rtol=1e-15)
    # S1 p1 - S2 p2 = 0 to rounding (6500 N each side)
    assert abs(plant.data.sensor("hydraulic_force").data[0]) < 1e-9
    assert abs(plant.data.qacc[0]) < 1e-10


# --- linearisation -----------------------------------------------------------------------------
def analytic_linear_model(drive):
    """Eq. (1)-(2), (6)-(7) at x = v = 0, p = (P1_OP, P2_OP), friction off, by hand.

    At the operating point p2 - p1 = 1.9 MPa > pilot + band, so the check valve of
    chamber 1 is fully (pilot-)open (conductance G) and that of chamber 2 closed.
    """
    c1, c2 = BETA / V01, BETA / V02
    ci, g = LEAKAGE, CHECK_VALVE_CONDUCTANCE
    qdot1 = -ci * (P1_OP - P2_OP)  # the leakage flow at rest (2 -> 1): ~0.38 cm^3/s
    A = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-K_SP / M_P, -B_V / M_P, S1 / M_P, -S2 / M_P],
        # d/dx of c(x) * Q: the volume change times the rest flow
        [-c1 * S1 / V01 * qdot1, -c1 * S1, -c1 * (ci + g), c1 * ci],
        # d c2/dx = +c2 S2 / V2, times the rest flow into chamber 2, ci (p1 - p2) = -qdot1
        [c2 * S2 / V02 * -qdot1, c2 * S2, c2 * ci, -c2 * ci],
    ])
    qflow = D_P / (2 * math.pi)
    B = np.array([[0.0], [0.0], [c1 * qflow], [-c2 * qflow]])
    if drive == "pressure":  # proportional path of the drive: w = Kp (u - p1 + S2/S1 p2)
        from mjfault.plants.hydraulic_slider import DRIVE_KP
        kp = DRIVE_KP
        A[2, 2] -= c1 * qflow * kp
        A[2, 3] += c1 * qflow * kp * S2 / S1
        A[3, 2] += c2 * qflow * kp
        A[3, 3] -= c2 * qflow * kp * S2 / S1
        B = B * kp
    C = np.eye(4)
    return A, B, C, np.zeros((4, 1))


@pytest.mark.parametrize("drive", ["speed", "pressure"])
def test_linearize_matches_analytic_model(drive):
    plant = HydraulicSliderMujoco(drive=drive)
    # eps = 1e-4 (one eps for m, m/s and Pa): with 1e-6 the p columns lose 4.4e-4 to
    # cancellation (S1 p1 - S2 p2 = 6500 N - 6500 N perturbed by 1e-9 N); with 1e-3 the
    # x column's truncation (c(x) = beta / V(x)) grows to 5.5e-4. Measured at 1e-4:
    # worst relative error 5.5e-6 (A[3, 0], truncation), B 5.2e-9.
    lin = plant.linearize(eps=1e-4)
    A_, B_, C_, D_ = lin.A, lin.B, lin.C, lin.D
    A, B, C, D = analytic_linear_model(drive)
    # entries span 1e-4 .. 7e9: relative to each entry; exact zeros must stay zero
    rel = np.abs(A_ - A) / np.maximum(np.abs(A), 1e-300)
    rel[A == 0] = np.abs(A_[A == 0])
    assert rel.max() < 2e-5, (rel, A_, A)
    np.testing.assert_allclose(B_, B, rtol=1e-6, atol=0)
    # C: the pressure sensors are the states; 5e6 + 1e-4 Pa keeps ~1e-9 Pa: 1.7e-6 measured
    np.testing.assert_allclose(C_, C, rtol=0, atol=1e-5)
    np.testing.assert_array_equal(D_, D)
    # The mechanical rows are the printed Phi (to its printed digits) and Theta u
    # with u = p1 - (S2/S1) p2 (Theta = S1 / Mp = 1.857143e-4, printed 1.857e-4)
    np.testing.assert_allclose(A_[1, :2], PAPER_PHI[1], rtol=5e-6)  # 554.5714 printed 554.57
    assert A_[1, 2] == pytest.approx(PAPER_THETA[1, 0], rel=2.5e-4)
    assert A_[1, 3] == pytest.approx(-PAPER_THETA[1, 0] * S2 / S1, rel=2.5e-4)


def test_linearize_keeps_the_simulation_state_and_friction():
    plant = HydraulicSliderMujoco()
    plant.reset()
    plant.advance(np.array([3e5]), 70)
    before, after = np.zeros(4), np.zeros(4)
    plant.state(before)
    ud, t = plant.data.userdata.copy(), plant.time
    plant.linearize()
    plant.state(after)
    np.testing.assert_array_equal(before, after)
    np.testing.assert_array_equal(plant.data.userdata, ud)
    assert plant.time == t
    assert plant.model.dof_frictionloss[0] == COULOMB_FRICTION + STRIBECK_FRICTION
    assert plant.get_parameter("hydraulic", "circuit", "friction").tolist() == [
        COULOMB_FRICTION, STRIBECK_FRICTION]


# --- stepping ----------------------------------------------------------------------------------
def test_two_seconds_of_sinusoidal_pump_speed_stay_physical():
    """Open-loop pump speed 20 sin(2 pi t) rad/s: the piston strokes ~+-3 mm."""
    plant = HydraulicSliderMujoco(drive="speed")
    xs, ys = run(plant, lambda t: 20.0 * math.sin(2 * math.pi * t), 2.0)
    np.testing.assert_array_equal(plant.data.warning.number, np.zeros(mujoco.mjtWarning.mjNWARNING))
    assert np.all(np.isfinite(xs)) and plant.time == pytest.approx(2.0, abs=1e-9)
    assert np.ptp(xs[:, 0]) > 2e-3  # it moves (measured 4.36 mm peak to peak)
    p = xs[:, 2:]
    assert p.min() >= 0.0 and p.max() <= RELIEF_PRESSURE
    # the accumulator keeps both chambers near the precharge (measured 4.96 .. 7.10 MPa)
    assert p.min() > 0.9 * ACCUMULATOR_PRESSURE and p.max() < 1.5 * P2_OP
    np.testing.assert_array_equal(ys[:, 2:], xs[:, 2:])  # sensors p1, p2 = the states


def test_closed_loop_tracks_the_paper_reference_on_both_plants():
    """PI on position -> load pressure: same controller, same input name on both plants."""
    e_mj = pid_run(HydraulicSliderMujoco())
    e_nom = pid_run(HydraulicSliderNominal())
    # measured: MuJoCo 5.62 mm, nominal 4.87 mm on [1, 6] s (reference amplitude 15 mm)
    assert e_nom < 6e-3 and e_mj < 7e-3
    assert e_mj > e_nom  # friction, pressure dynamics and leakage cost something


def test_end_stops_hold():
    plant = HydraulicSliderMujoco(drive="speed")
    xs, _ = run(plant, lambda t: 200.0, 0.5)  # full flow out: 0.09 m/s into the rod-side stop
    assert xs[:, 0].max() < STROKE + 5e-4  # measured overshoot 0.31 mm (soft limit, 26 kN)
    assert xs[-1, 0] > STROKE - 1e-3
    # pump keeps pushing: the head chamber rises to the relief pressure and stays there
    assert xs[-1, 2] == RELIEF_PRESSURE
    np.testing.assert_array_equal(plant.data.warning.number, np.zeros(mujoco.mjtWarning.mjNWARNING))
    xs, _ = run(plant, lambda t: -200.0, 0.5)
    assert xs[:, 0].min() > -STROKE - 5e-4 and xs[-1, 0] < -STROKE + 1e-3


def test_static_friction_holds_small_load_pressures():
    """u = 15 kPa -> S1 u = 19.5 N < breakaway 25 N: the piston stays; frictionless it moves 5 mm."""
    plant = HydraulicSliderMujoco()
    xs, _ = run(plant, lambda t: 1.5e4, 1.0)
    held = np.abs(xs[:, 0]).max()
    plant.set_parameter("hydraulic", "circuit", "friction", [0.0, 0.0])
    xs, _ = run(plant, lambda t: 1.5e4, 1.0)
    free = xs[-1, 0]
    # frictionless: first order to S1 u / Ksp = 5.0 mm with tau = Bv / Ksp = 2.64 s (measured 1.51 mm)
    assert free == pytest.approx(S1 * 1.5e4 / K_SP * (1 - math.exp(-K_SP / B_V)), rel=0.05)
    # MuJoCo's frictionloss is soft: below the breakaway it acts as a damper b/R; with
    # solreffriction 0.5 ms, solimpfriction 0.999 the creep is 0.7 um/s (measured 2.1 um
    # after 1 s, vs 1.5 mm frictionless; the defaults 0.02 s / 0.95 gave 1.1 mm, README)
    assert held < 1e-5 and held < 0.01 * free


# --- parameter faults -----------------------------------------------------------------------
@pytest.mark.parametrize("element, target, field, value, moved", [
    # measured max |change| / peak-to-peak of the healthy run, per state (x, v, p1, p2):
    ("hydraulic", "circuit", "leakage", 20 * LEAKAGE, (0.5, 0.3, 0.3, 0.3)),  # 1.6, 0.6, 0.6, 0.8
    ("hydraulic", "circuit", "friction", [150.0, 100.0], (0.005, 0.07, 0.2, 0.3)),  # .013 .14 .37 .58
    ("body", "load", "mass", 3 * LOAD_MASS, (0.0, 0.004, 0.0035, 0.0045)),  # ~0 .0087 .0071 .0090
])
def test_parameter_faults_change_the_dynamics(element, target, field, value, moved):
    """Leakage growth, friction growth, payload change: 1 s of 20 sin(2 pi t) rad/s pump speed."""
    u = lambda t: 20.0 * math.sin(2 * math.pi * t)  # noqa: E731
    healthy, _ = run(HydraulicSliderMujoco(drive="speed"), u, 1.0, nsub=1)
    plant = HydraulicSliderMujoco(drive="speed")
    plant.set_parameter(element, target, field, value)
    np.testing.assert_array_equal(plant.get_parameter(element, target, field), np.atleast_1d(value))
    faulty, _ = run(plant, u, 1.0, nsub=1)
    change = np.abs(faulty - healthy).max(axis=0) / np.ptp(healthy, axis=0)
    assert np.all(change >= np.array(moved)), change
    # the payload barely matters: Bv / Mp = 1464 /s dominates the mechanics (README)


def test_leakage_shows_in_the_disturbances_and_pressures():
    plant = HydraulicSliderMujoco(drive="speed")
    assert plant.disturbances()["leakage_flow"] == pytest.approx(LEAKAGE * (P1_OP - P2_OP))
    plant.set_parameter("hydraulic", "circuit", "leakage", 100 * LEAKAGE)
    xs, _ = run(plant, lambda t: 0.0, 0.5)
    # leakage 2 -> 1 drains the rod chamber through the pilot-open valve: the piston drifts out
    assert xs[-1, 0] > 1e-3


def test_hydraulic_parameters_reject_bad_input():
    plant = HydraulicSliderMujoco()
    with pytest.raises(ConfigError, match="target must be 'circuit'"):
        plant.get_parameter("hydraulic", "pump", "leakage")
    with pytest.raises(ConfigError, match="unknown field; allowed: leakage, friction"):
        plant.get_parameter("hydraulic", "circuit", "viscosity")
    with pytest.raises(ConfigError, match="allowed: 2 finite number"):
        plant.set_parameter("hydraulic", "circuit", "friction", 3.0)
    with pytest.raises(ConfigError, match=r"allowed: >= 0.0"):
        plant.set_parameter("hydraulic", "circuit", "leakage", -1.0)
    with pytest.raises(ConfigError, match="drive = 'torque'"):
        HydraulicSliderMujoco(drive="torque")


def test_custom_physics_state_lives_in_mjdata_so_replay_is_exact():
    """The base class replays an interval from mj_getState on divergence: it must be bit-exact."""
    plant = HydraulicSliderMujoco()  # pressure drive: its PI integral is in userdata
    m, d = plant.model, plant.data
    plant.advance(np.array([2e5]), 123)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    saved = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, saved, spec)
    plant.advance(np.array([-1e5]), 500)
    first = np.concatenate([d.qpos, d.qvel, d.act, d.userdata])
    mujoco.mj_setState(m, d, saved, spec)
    plant.advance(np.array([-1e5]), 500)
    np.testing.assert_array_equal(np.concatenate([d.qpos, d.qvel, d.act, d.userdata]), first)


# --- nominal plant ----------------------------------------------------------------------------
@pytest.mark.parametrize("variant", ["paper", "pressure"])
def test_nominal_rhs_is_the_design_model(variant):
    dm = design_model(variant)
    plant = HydraulicSliderNominal(fault_distribution=variant)
    rng = np.random.default_rng(0)
    for _ in range(100):
        x, u, fa = rng.uniform(-0.05, 0.05, 2), rng.uniform(-1e6, 1e6), rng.uniform(-1e3, 1e3)
        got = np.array(_nominal_rhs(list(x), [u, fa], plant._coef))
        expected = dm.Phi @ x + dm.Theta[:, 0] * u + dm.F[:, 0] * fa
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-12)
    lin = plant.linearize()
    A, B, C, D = lin.A, lin.B, lin.C, lin.D
    np.testing.assert_allclose(A, dm.Phi, rtol=1e-6)
    np.testing.assert_allclose(B, np.hstack([dm.Theta, dm.F]), rtol=1e-6, atol=1e-12)
    np.testing.assert_array_equal(C, dm.Y)


def test_design_model_is_the_printed_matrices():
    dm = design_model()
    np.testing.assert_array_equal(dm.Phi, PAPER_PHI)
    np.testing.assert_array_equal(dm.Theta, PAPER_THETA)
    np.testing.assert_array_equal(dm.F, PAPER_PSI)
    np.testing.assert_array_equal(dm.Psi, PAPER_PSI)
    np.testing.assert_array_equal(dm.Y, np.eye(2))
    np.testing.assert_array_equal(dm.Y_paper, [[1.0, 0.0]])
    # the numbers the MJCF uses round to the printed ones
    assert -K_SP / M_P == pytest.approx(PAPER_PHI[1, 0], rel=5e-6)  # 554.5714 printed 554.57
    assert -B_V / M_P == pytest.approx(PAPER_PHI[1, 1], rel=1e-8)
    assert S1 / M_P == pytest.approx(PAPER_THETA[1, 0], rel=2.5e-4)
    with pytest.raises(ConfigError, match="variant = 'x'"):
        design_model("x")


def test_unrolled_stepper_is_the_generic_rk4():
    plant = HydraulicSliderNominal()
    x0, u = [0.01, -0.002], [2e5, 30.0]
    fast = plant._stepper(x0, u, plant._coef, plant.physics_dt, 5000)
    ref = plant.rk4(x0, u, 5000)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-15)


def test_nominal_payload_alias_and_friction():
    plant = HydraulicSliderNominal()
    plant.set_parameter("body", "load", "mass", 13.0)  # the MuJoCo spelling works here too
    lin = plant.linearize()
    A, B = lin.A, lin.B
    assert A[1, 0] == pytest.approx(PAPER_PHI[1, 0] * 7.0 / 15.0, rel=1e-6)
    assert B[1, 0] == pytest.approx(PAPER_THETA[1, 0] * 7.0 / 15.0, rel=1e-6)
    plant = HydraulicSliderNominal()
    plant.set_parameter("nominal", "coulomb_friction", "value", 15.0)
    xs, _ = run(plant, lambda t: 1e4, 0.5)  # 13 N < 15 N: friction holds (regularised)
    assert abs(xs[-1, 0]) < 0.05 * (S1 * 1e4 / K_SP)  # frictionless: 3.35 mm


def test_make_plant_builds_both_kinds_with_the_same_input_names():
    mj = make_plant("hydraulic_slider", "mujoco", None)
    nom = make_plant("hydraulic_slider", "nominal", None, fault_distribution="pressure")
    assert mj.input_names == ("load_pressure",) and nom.input_names == ("load_pressure", FAULT_INPUT)
    assert mj.output_names[:2] == nom.output_names == ("position", "velocity")
    assert mj.physics_dt == nom.physics_dt == PHYSICS_DT
    assert make_plant("hydraulic_slider", "mujoco", 2e-4, drive="speed").input_names == ("pump",)


def test_cost_per_physics_step_is_reported(capsys):
    """Not a speed assertion (benchmarks/ owns that): prints the per-step costs."""
    plant = HydraulicSliderMujoco()
    m, d = plant.model, plant.data
    n = 20000
    plant.reset()
    t0 = time.perf_counter()
    for _ in range(n):
        plant.custom_physics()
    t_cp = (time.perf_counter() - t0) / n
    plant.reset()
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(m, d)
    t_mj = (time.perf_counter() - t0) / n
    plant.reset()
    u = np.array([1e5])
    t0 = time.perf_counter()
    for _ in range(n // 10):
        plant.advance(u, 10)
    t_adv = (time.perf_counter() - t0) / n
    with capsys.disabled():
        print(f"\nhydraulic_slider per physics step: custom_physics {t_cp * 1e6:.2f} us, "
              f"mj_step {t_mj * 1e6:.2f} us, advance {t_adv * 1e6:.2f} us "
              f"(15 s at 1e-4 s: {t_adv * 150000:.2f} s)")
    assert t_adv > 0


def test_a_rejected_parameter_value_changes_nothing():
    from mjfault.errors import ConfigError
    from mjfault.plants.hydraulic_slider import HydraulicSliderMujoco, HydraulicSliderNominal

    nominal = HydraulicSliderNominal()
    for name, bad in (("load_mass", -7.0), ("stribeck_velocity", 0.0), ("damping", -1.0)):
        before = nominal.parameters
        with pytest.raises(ConfigError, match=name if name != "load_mass" else "mass"):
            nominal.set_parameter("nominal", name, "value", bad)
        assert nominal.parameters == before
    nominal.set_parameter("nominal", "load_mass", "value", 6.0)  # still settable afterwards
    mujoco = HydraulicSliderMujoco()
    before = mujoco.get_parameter("dof", "piston", "frictionloss").copy()
    with pytest.raises(ConfigError):
        mujoco.set_parameter("dof", "piston", "frictionloss", 5.0)
    assert np.array_equal(mujoco.get_parameter("dof", "piston", "frictionloss"), before)


def test_leakage_growth_as_a_scenario_parameter_fault_acts_on_the_plant():
    """Issue 3: leakage growth is a parameter fault; x20 leakage from t = 0.5 s changes
    the run (the piston drifts against the controller) and is restored at the end."""
    from mjfault.config import load_scenario
    from mjfault.sim import Session

    healthy = load_scenario("hydraulic-slider-healthy", duration=2.0)
    leaky = load_scenario("hydraulic-slider-healthy", duration=2.0)
    leaky["faults"].append({"name": "leakage", "port": "parameter", "kind": "scale",
                            "element": "hydraulic", "target": "circuit", "field": "leakage",
                            "start": 0.5, "end": 1.5, "factor": 20.0})
    a = Session(healthy, "mujoco").run()
    session = Session(leaky, "mujoco")
    b = session.run()
    before = a.t < 0.5
    assert np.array_equal(a.state[before], b.state[before])
    assert np.abs(a.state[:, 2] - b.state[:, 2]).max() > 1e3  # p1 [Pa] moves
    assert b.faults_active["leakage"][(b.t >= 0.5) & (b.t < 1.5)].all()
    leak = session.plant.get_parameter("hydraulic", "circuit", "leakage")
    assert leak[0] == pytest.approx(2e-13)  # restored at end = 1.5 s
