"""The bicycle-car MJCF and its two plants against seeds 001 (eqs. 1-13, Table I) and 002 (eqs. 1-15).

What is proven here:
* the MJCF compiles, every element is named, its numbers are the Python constants of
  seed 001's vehicle, and ``vehicle="seed002"`` writes seed 002's vehicle;
* the keyframe is straight driving at the option's speed and stays there;
* the magic formula's slope is B C D, and how mu scales it;
* ``linearize()`` at straight driving is the linear bicycle model (roll frozen), and
  with the roll joint the bicycle pair moves but stays stable;
* steady-state cornering at small steer equals the linear gain; mu, gust, servo lag and
  rate limit act as stated; the vision outputs obey eqs. (2)-(3);
* the design models reproduce seed 002's printed matrices and seed 001's TS model;
* the nominal plant is the linear model, its options and bad options;
* cost per physics step, printed (run with -s).
"""

import math

import mujoco
import numpy as np
import pytest

from mjfault.errors import ConfigError
from mjfault.models import model_path
from mjfault.plants import make_plant
from mjfault.design_models.car_4ws import design_model_4ws
from mjfault.design_models.lane_keeping import design_model_lane_keeping
from mjfault.design_models.vehicle import (
    DEG, OUTPUT_NAMES, TS_CYF, TS_CYR, Tire, VEHICLES, linear_bicycle, pacejka, tire_at_mu, ts_membership,
    ts_tire_force,
)
from mjfault.plants.bicycle_car import (
    BicycleCarMujoco, BicycleCarNominal, ROLL_LOCK, double_lane_change, straight_road, vision_outputs,
)

V1, V2 = VEHICLES["seed001"], VEHICLES["seed002"]


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_path(str(model_path("bicycle_car")))


def outputs_of(plant):
    y = np.zeros(len(plant.output_names))
    plant.outputs(y)
    return dict(zip(plant.output_names, y))


def state_of(plant):
    x = np.zeros(len(plant.state_names))
    plant.state(x)
    return x


# --- the MJCF itself --------------------------------------------------------------------------
def test_compiles_and_everything_is_named(model):
    # every element named: tests/test_contracts.py, over every registered plant
    assert (model.nq, model.nv, model.na, model.nu) == (4, 4, 2, 4)


def test_mjcf_numbers_are_seed001_constants(model):
    """The literal MJCF numbers are what Vehicle('seed001') derives (README 'The MJCF')."""
    car, chassis = model.body("car").id, model.body("chassis").id
    assert model.body_mass[car] + model.body_mass[chassis] == pytest.approx(V1.mass, abs=1e-9)
    assert model.body_mass[chassis] == pytest.approx(V1.sprung_mass, abs=1e-9)
    assert model.body_inertia[car][2] + model.body_inertia[chassis][2] == pytest.approx(V1.yaw_inertia, abs=1e-9)
    assert model.body_inertia[chassis][0] == pytest.approx(V1.sprung_roll_inertia, abs=1e-9)
    assert model.body_ipos[chassis][2] == V1.cg_height and model.body_pos[chassis][2] == V1.roll_axis_height
    assert model.jnt_stiffness[model.joint("roll").id] == pytest.approx(V1.roll_stiffness, abs=0.01)
    assert model.dof_damping[model.joint("roll").dofadr[0]] == pytest.approx(V1.roll_damping, abs=0.01)
    assert model.site("front_axle").pos[0] == V1.a and model.site("rear_axle").pos[0] == -V1.b
    assert model.site("wind_point").pos[0] == V1.wind_arm and model.site("look_ahead").pos[0] == V1.look_ahead
    for name, tire in (("tire_front", V1.front), ("tire_rear", V1.rear)):
        np.testing.assert_array_equal(model.numeric(name).data, [tire.B, tire.C, tire.D, tire.E])
    assert model.geom("road").friction[0] == V1.mu == 1.0
    assert model.opt.timestep == 1e-3 and model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    for servo in ("front_servo", "rear_servo"):
        assert model.actuator(servo).dynprm[0] == 0.04
        assert model.actuator(servo).user[0] == 0.8
        assert model.actuator(servo).gainprm[0] == 0.0
    assert model.key("operating_point").qvel[0] == V1.speed == 20.0


def test_seed002_vehicle_is_written_into_the_model():
    p = BicycleCarMujoco(vehicle="seed002")
    m = p.model
    car, chassis = m.body("car").id, m.body("chassis").id
    assert m.body_subtreemass[car] == pytest.approx(1274.0, abs=1e-9)
    assert m.body_inertia[car][2] + m.body_inertia[chassis][2] == pytest.approx(1523.0, abs=1e-9)
    assert m.site("front_axle").pos[0] == 1.016 and m.site("rear_axle").pos[0] == -1.562
    assert p.speed == pytest.approx(120 / 3.6) and p.mu == 0.85
    kf, kr = p.cornering_stiffness()
    assert kf == pytest.approx(84800.0, rel=1e-12) and kr == pytest.approx(144000.0, rel=1e-12)
    # peak axle force = static axle load at mu = 1 (g = 9.8 as in seed 002)
    assert V2.front.D == pytest.approx(1274 * 9.8 * 1.562 / 2.578) and V2.rear.D == pytest.approx(1274 * 9.8 * 1.016 / 2.578)


def test_seed001_tires_fit_the_identified_ts_curve():
    """Per tyre, the magic formula (D/2) stays within 2 % of the peak from the TS curve (9)-(12) up to 0.3 rad."""
    al = np.linspace(0.0, 0.3, 61)
    for tire, c in ((V1.front, TS_CYF), (V1.rear, TS_CYR)):
        ts = np.array([ts_tire_force(a, c, a) for a in al])
        mf = np.array([pacejka(a, tire.B, tire.C, tire.D / 2, tire.E) for a in al])
        assert np.abs(mf - ts).max() < 0.02 * ts.max()  # measured: 54 N front, 52 N rear (of ~2.9 kN)
        # slope at zero: h1(0) c1 + h2(0) c2 (per tyre) to 0.1 %
        h1, h2 = ts_membership(0.0)
        assert tire.cornering_stiffness / 2 == pytest.approx(h1 * c[0] + h2 * c[1], rel=1e-3)


# --- operating point --------------------------------------------------------------------------
@pytest.mark.parametrize("vehicle, speed", [("seed001", None), ("seed002", 80 / 3.6)])
def test_keyframe_is_straight_driving_and_holds(vehicle, speed):
    p = BicycleCarMujoco(vehicle=vehicle, speed=speed)
    V = p.speed
    p.outputs(np.zeros(len(OUTPUT_NAMES)))
    assert np.abs(p.data.qacc).max() < 1e-9
    x0 = state_of(p)
    assert x0[p.state_names.index("vx")] == V
    p.advance(np.zeros(2), 5000)  # 5 s
    x = state_of(p)
    assert x[0] == pytest.approx(5.0 * V, rel=1e-12)
    others = np.delete(x - x0, [0])
    assert np.abs(others).max() < 1e-10
    assert not p.data.warning.number.any()
    y = outputs_of(p)
    assert y["speed"] == pytest.approx(V, abs=1e-12) and abs(y["y_L"]) < 1e-10


# --- tyres ------------------------------------------------------------------------------------
def test_pacejka_slope_is_BCD_and_mu_scaling():
    t = V1.front
    h = 1e-7
    slope = (pacejka(h, t.B, t.C, t.D, t.E) - pacejka(-h, t.B, t.C, t.D, t.E)) / (2 * h)
    assert slope == pytest.approx(t.B * t.C * t.D, rel=1e-9)
    for mu in (0.5, 0.85):
        B, C, D, E = tire_at_mu(t, mu, "similarity")
        assert B * C * D == pytest.approx(t.cornering_stiffness, rel=1e-12) and D == mu * t.D
        B, C, D, E = tire_at_mu(t, mu, "peak")
        assert B * C * D == pytest.approx(mu * t.cornering_stiffness, rel=1e-12)
    # peak of the magic formula is D (E = 0: at B alpha = tan(pi / (2 C)))
    tr = Tire(8.0, 1.3, 5000.0, 0.0)
    a_peak = math.tan(math.pi / (2 * 1.3)) / 8.0
    assert pacejka(a_peak, 8.0, 1.3, 5000.0, 0.0) == pytest.approx(5000.0, rel=1e-12)
    assert tr.cornering_stiffness == 8.0 * 1.3 * 5000.0


# --- linearisation ----------------------------------------------------------------------------
@pytest.mark.parametrize("vehicle", ["seed001", "seed002"])
@pytest.mark.parametrize("scaling, mu", [("similarity", None), ("peak", 0.5)])
@pytest.mark.parametrize("roll", [False, True])
def test_linearize_is_the_linear_bicycle(vehicle, scaling, mu, roll):
    p = BicycleCarMujoco(vehicle=vehicle, roll=roll, tire_scaling=scaling, mu=mu)
    Ab, Bb = p.linearize_bicycle()
    A, B = linear_bicycle(vehicle, mu=mu, tire_scaling=scaling)
    # measured: 8e-11 (A) and 1e-10 (B) relative, central differences with eps = 1e-6; with the
    # roll joint free and condensed out quasi-statically, 6e-13 and 4e-10: the bicycle model is
    # the MJCF's low-frequency limit
    assert np.abs(Ab - A).max() < 1e-8 * np.abs(A).max()
    assert np.abs(Bb - B).max() < 1e-8 * np.abs(B).max()
    # the full linearisation: y' = vy, psi' = r, vy' depends on psi as -V * d vy'/d vy
    # (translation/rotation invariance), servo poles -1/tau, speed hold -k_v
    lin = p.linearize()
    Af, Bf, Cf, Df = lin.A, lin.B, lin.C, lin.D
    n = p.state_names.index
    assert Af[n("vy"), n("yaw")] == pytest.approx(-p.speed * Af[n("vy"), n("vy")], rel=1e-8)
    assert Af[n("vx"), n("vx")] == pytest.approx(-10.0, rel=1e-8)
    assert Af[n("steer_front_angle"), n("steer_front_angle")] == pytest.approx(-25.0, rel=1e-8)
    assert Bf[n("steer_front_angle"), 0] == pytest.approx(25.0, rel=1e-8)
    # vision outputs on the straight road: y_L = y + l_s psi, psi_L = psi
    o = p.output_names.index
    assert Cf[o("y_L"), n("y")] == pytest.approx(1.0, rel=1e-8)
    assert Cf[o("y_L"), n("yaw")] == pytest.approx(VEHICLES[vehicle].look_ahead, rel=1e-8)
    assert Cf[o("psi_L"), n("yaw")] == pytest.approx(1.0, rel=1e-8)


def test_roll_moves_the_bicycle_modes_but_stays_stable():
    """Measured (seed 001, 20 m/s): rigid pair -7.079 +- 4.336j; with roll -7.897 +- 6.147j, -7.812 +- 8.348j."""
    rigid = BicycleCarMujoco(roll=False).linearize().A
    rolling = BicycleCarMujoco(roll=True).linearize().A
    w0, w1 = np.linalg.eigvals(rigid), np.linalg.eigvals(rolling)
    assert w1.real.max() < 1e-9 and w0.real.max() < 1e-9  # the zero modes are x, y, yaw
    osc0 = np.sort_complex(w0[np.abs(w0.imag) > 1e-6])
    osc1 = np.sort_complex(w1[np.abs(w1.imag) > 1e-6])
    np.testing.assert_allclose(osc0[1], -7.079 + 4.336j, atol=2e-3)
    assert len(osc1) == 4 and np.all(osc1.real < -7.0)
    # the frozen roll joint: a 10 kN m roll moment moves it by ~1e-8 rad
    assert 1e4 / ROLL_LOCK == 1e-8


# --- steady-state cornering ---------------------------------------------------------------------
@pytest.mark.parametrize("roll", [False, True])
def test_steady_cornering_at_small_steer_is_the_linear_gain(roll):
    delta = 0.004  # rad: a_y = 0.45 m/s^2, slip angles < 1e-3 rad
    p = BicycleCarMujoco(roll=roll)
    p.advance(np.array([delta, 0.0]), 6000)  # 6 s; slowest mode -7 rad/s
    y = outputs_of(p)
    A, B = linear_bicycle()
    xss = -np.linalg.solve(A, B[:, 0] * delta)
    # measured: yaw rate -9.3e-4, side slip +9.9e-4 relative (tyre curvature, exact slip
    # kinematics, cos delta); with roll the same to 3e-6 (the steady roll changes nothing planar)
    assert y["yaw_rate"] == pytest.approx(xss[1], rel=2e-3)
    assert y["side_slip"] == pytest.approx(xss[0], rel=2e-3)
    assert y["lateral_accel"] == pytest.approx(p.speed * xss[1], rel=3e-3)
    assert y["speed"] == pytest.approx(20.0, abs=1e-6)
    if roll:
        # steady roll = gradient * a_y / g ... (m_s g h / (k - m_s g h)) a_y / g
        assert y["roll"] == pytest.approx(V1.roll_gradient * y["lateral_accel"] / 9.81, rel=2e-2)
    else:
        assert abs(y["roll"]) < 1e-9


def test_nominal_and_mujoco_agree_at_small_steer():
    """Open-loop steer on a straight road, roll frozen: the two plants differ only by the servo lag and tyre curvature."""
    mj, nom = BicycleCarMujoco(roll=False), BicycleCarNominal()
    u = np.array([0.003, 0.0])
    for p in (mj, nom):
        p.advance(u, 3000)
    a, b = outputs_of(mj), outputs_of(nom)
    # steady values: measured 5.2e-4 (yaw rate), 5.6e-4 (side slip) relative
    for key in ("yaw_rate", "side_slip", "lateral_accel"):
        assert a[key] == pytest.approx(b[key], rel=2e-3)
    # integrated ones lag by the servo's tau = 40 ms: y_L ~ t^2 -> 2 tau / t = 2.7 % at 3 s
    # (measured 2.6 % for y_L, 1.4 % for psi_L)
    for key in ("psi_L", "y_L"):
        assert a[key] == pytest.approx(b[key], rel=3.5e-2)
        assert a[key] < b[key]


# --- mu, gust, servo ----------------------------------------------------------------------------
def test_mu_parameter_changes_forces_at_large_slip_only_with_similarity():
    p = BicycleCarMujoco(roll=False)
    np.testing.assert_array_equal(p.get_parameter("geom", "road", "friction")[:1], [1.0])
    state = state_of(p)
    n = p.state_names.index
    for slip, expect_same in ((1e-3, True), (0.15, False)):
        x = state.copy()
        x[n("steer_front_angle")] = slip
        p.set_parameter("geom", "road", "friction", [1.0, 0.005, 0.0001])
        p.reset(x)
        f1 = p.disturbances()["front_tire_force"]
        p.set_parameter("geom", "road", "friction", [0.5, 0.005, 0.0001])
        p.reset(x)
        f05 = p.disturbances()["front_tire_force"]
        t = V1.front
        assert f1 == pytest.approx(pacejka(slip, t.B, t.C, t.D, t.E), rel=1e-12)
        assert f05 == pytest.approx(pacejka(slip, t.B / 0.5, t.C, 0.5 * t.D, t.E), rel=1e-12)
        if expect_same:
            assert f05 == pytest.approx(f1, rel=2e-3)
        else:
            assert f05 < 0.6 * f1  # saturated at half the peak
    assert p.disturbances()["mu"] == 0.5
    with pytest.raises(ConfigError, match="mu = geom 'road' friction.*allowed: > 0"):
        p.set_parameter("geom", "road", "friction", [0.0, 0.005, 0.0001])
    assert p.mu == 0.5  # a rejected value leaves the model as it was
    # with 'peak' scaling the small-slip force scales with mu
    q = BicycleCarMujoco(roll=False, tire_scaling="peak", mu=0.5)
    assert q.cornering_stiffness()[0] == pytest.approx(0.5 * V1.front.cornering_stiffness)
    # the nominal plant takes the same parameter fault through its alias
    nom = BicycleCarNominal(tire_scaling="peak")
    nom.set_parameter("geom", "road", "friction", [0.5])
    assert nom.parameters["mu"] == 0.5


def test_gust_force_acts_at_l_w_and_is_reported():
    p = BicycleCarMujoco(roll=False)
    p.set_gust(1000.0)
    assert p.disturbances()["gust_force"] == 1000.0
    p.outputs(np.zeros(len(OUTPUT_NAMES)))
    n = p.model
    # at straight driving only the gust acts: body y force F_v, yaw moment l_w F_v
    # (rel 2.3e-10 measured: the frozen roll joint's 1e12 armature)
    assert p.data.qacc[1] == pytest.approx(1000.0 / V1.mass, rel=1e-9)
    assert p.data.qacc[2] == pytest.approx(V1.wind_arm * 1000.0 / V1.yaw_inertia, rel=1e-9)
    assert outputs_of(p)["lateral_accel"] == pytest.approx(1000.0 / V1.mass, rel=1e-9)
    p.advance(np.zeros(2), 500)
    assert outputs_of(p)["y"] > 0.05  # pushed to the left
    p.reset()
    assert p.disturbances()["gust_force"] == 0.0
    p.set_disturbance_inputs(np.array([-200.0]))
    assert p.disturbances()["gust_force"] == -200.0
    assert n.nuserdata == 1
    nom = BicycleCarNominal()
    nom.set_gust(1000.0)
    dx = nom._rhs(nom._x, [0.0, 0.0], nom._coef)
    assert dx[0] == pytest.approx(1000.0 / (V1.mass * 20.0)) and dx[1] == pytest.approx(0.4 * 1000.0 / 2208.0)
    with pytest.raises(ConfigError, match="set_gust: force = nan"):
        p.set_gust(math.nan)


def test_servo_lag_and_rate_limit():
    p = BicycleCarMujoco(roll=False)
    i = p.state_names.index("steer_front_angle")
    # small step: first-order lag, tau = 0.04 s (MuJoCo filterexact: exact per step)
    p.advance(np.array([0.01, 0.0]), 40)
    assert state_of(p)[i] == pytest.approx(0.01 * (1 - math.exp(-1.0)), rel=1e-9)
    # large step: the rate limit 0.8 rad/s, then the lag
    p.reset()
    p.advance(np.array([0.3, 0.0]), 100)
    assert state_of(p)[i] == pytest.approx(0.08, rel=1e-9)
    rates = []
    prev = state_of(p)[i]
    for _ in range(50):
        p.advance(np.array([0.3, 0.0]), 1)
        x = state_of(p)[i]
        rates.append((x - prev) / 1e-3)
        prev = x
    assert max(rates) <= 0.8 + 1e-9
    # command clamped to the ctrlrange (+-0.6 rad front, +-0.2 rad rear)
    p.reset()
    p.advance(np.array([5.0, -5.0]), 3000)
    x = state_of(p)
    assert x[i] == pytest.approx(0.6, abs=1e-9) and x[i + 1] == pytest.approx(-0.2, abs=1e-9)
    # a parameter fault on the servo bandwidth: tau = 0.1 s
    p.reset()
    p.set_parameter("actuator", "front_servo", "dynprm", [0.1] + [0.0] * 9)
    p.advance(np.array([0.01, 0.0]), 100)
    assert state_of(p)[i] == pytest.approx(0.01 * (1 - math.exp(-1.0)), rel=1e-9)
    with pytest.raises(ConfigError, match="tau = 0.0"):
        p.set_parameter("actuator", "front_servo", "dynprm", [0.0] * 10)


# --- road and vision ---------------------------------------------------------------------------
def test_double_lane_change_geometry():
    road = double_lane_change()
    # ISO 3888-1 sections after the 50 m run-in: offset 3.5 m between x = 95 and 120
    s, e = road.project(107.5, 3.5)
    assert abs(e) < 1e-9
    x, y, th, k = road.at(s)
    assert (x, y) == pytest.approx((107.5, 3.5), abs=1e-9)
    assert th == 0.0 and k == 0.0
    # max curvature of a cycloid: 2 pi h / L^2 at xi = 1/4 where y' = h / L
    xi = np.linspace(0.0, 1.0, 100001)
    for x0, L in ((65.0, 30.0), (120.0, 25.0)):
        sel = (road.x > x0) & (road.x < x0 + L)
        d1 = 3.5 / L * (1 - np.cos(2 * np.pi * xi))
        d2 = 3.5 / L ** 2 * 2 * np.pi * np.sin(2 * np.pi * xi)
        expect = np.abs(d2 / (1 + d1 ** 2) ** 1.5).max()  # ~ 2 pi h / L^2
        assert np.abs(road.curvature[sel]).max() == pytest.approx(expect, rel=1e-4)
    # heading is the derivative of position along s, curvature the derivative of heading
    for s0 in (60.0, 70.0, 80.0, 125.0):
        xa, ya, tha, ka = road.at(s0 - 1e-4)
        xb, yb, thb, kb = road.at(s0 + 1e-4)
        assert math.atan2(yb - ya, xb - xa) == pytest.approx(road.at(s0)[2], abs=1e-6)
        assert (thb - tha) / 2e-4 == pytest.approx(road.at(s0)[3], abs=1e-5)
    # offset point: projection returns its offset along the normal
    s0 = 80.0
    x0, y0, th0, _ = road.at(s0)
    s1, e1 = road.project(x0 - 0.7 * math.sin(th0), y0 + 0.7 * math.cos(th0), 75.0)
    assert s1 == pytest.approx(s0, abs=1e-7) and e1 == pytest.approx(0.7, abs=1e-7)
    # straight continuation beyond the ends
    assert road.at(road.length + 10.0)[1] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(ConfigError, match="change = -1"):
        double_lane_change(change=-1)


def test_vision_outputs_follow_eqs_2_3():
    """y_L, psi_L along a MuJoCo run on the lane change, differentiated numerically, against (2)-(3).

    Exactly, the look-ahead point sees the mean curvature over [s, s + l_s]:
    y_L' = V beta + l_s r + V psi_L - l_s V mean(rho); eq. (3) has rho(s) there.
    """
    road = double_lane_change(change=60.0, back=60.0)
    p = BicycleCarMujoco(road=road, roll=False)
    ls, V = V1.look_ahead, p.speed
    ys = []
    u = np.zeros(2)
    for k in range(800):
        y = outputs_of(p)
        ys.append(y)
        u[0] = -0.1 * y["y_L"] - 0.5 * y["psi_L"]
        p.advance(u, 10)
    errs2, errs3, errs3x = [], [], []
    for k in range(1, 799):
        h = 0.02
        dpsi = (ys[k + 1]["psi_L"] - ys[k - 1]["psi_L"]) / h
        dyl = (ys[k + 1]["y_L"] - ys[k - 1]["y_L"]) / h
        y = ys[k]
        s_cg = road.project(y["x"], y["y"])[0]
        rho = road.curvature_at(s_cg)
        rho_mean = np.mean([road.curvature_at(s_cg + q) for q in np.linspace(0.0, ls, 51)])
        errs2.append(dpsi - (y["yaw_rate"] - V * rho))
        common = V * y["side_slip"] + ls * y["yaw_rate"] + V * y["psi_L"]
        errs3.append(dyl - (common - ls * V * rho))
        errs3x.append(dyl - (common - ls * V * rho_mean))
    e2, e3, e3x = np.abs(errs2).max(), np.abs(errs3).max(), np.abs(errs3x).max()
    print(f"\nvision: eq. (2) {e2:.2e} rad/s, eq. (3) {e3:.3f} m/s, with the mean curvature {e3x:.2e} m/s")
    # measured: 6.3e-4 rad/s; 0.156 m/s (the cycloid's curvature changes within l_s = 5 m); 1.8e-3 m/s
    assert e2 < 1.5e-3
    assert 0.1 < e3 < 0.2
    assert e3x < 5e-3
    # exact geometry on a straight road: y_L = e + l_s sin(psi)
    yl, psil, s, e = vision_outputs(straight_road(), 10.0, 0.3, 0.1, 5.0)
    assert (yl, psil, s, e) == pytest.approx((0.3 + 5 * math.sin(0.1), 0.1, 10.0, 0.3), abs=1e-9)


# --- design models ------------------------------------------------------------------------------
def test_design_model_4ws_reproduces_the_printed_matrices():
    d = design_model_4ws()
    printed = np.array([[-8.6449, 91.1170, 56.5705, -147.6875], [-0.9020, -5.3878, 1.9969, 3.3909]])
    np.testing.assert_allclose(d.A_bar[:2], printed, atol=6e-5)
    np.testing.assert_allclose(d.B_bar[:2], printed[:, 2:], atol=6e-5)
    d2 = design_model_4ws(80 / 3.6)
    printed2 = np.array([[-12.9674, 91.1170, 56.5705, -147.6875], [-0.7794, -8.0816, 2.9953, 5.0863]])
    np.testing.assert_allclose(d2.A_bar[:2], printed2, atol=6e-5)
    assert d.C_bar.shape == (2, 4) and np.array_equal(d.C_bar_paper, np.eye(4))
    np.testing.assert_allclose(d.D2, 0.25 * d.B)
    np.testing.assert_allclose(d.D1[0], 0.25 * d.A[0])
    np.testing.assert_allclose(d.D1[1], [0.25 * (d.A[1, 0] + 1), 0.25 * d.A[1, 1]])
    # the same model as linear_bicycle in the other state order (beta, r) and seed 002's sign of k
    A, B = linear_bicycle("seed002", speed=120 / 3.6)
    P = np.array([[0, 1], [1, 0]])
    np.testing.assert_allclose(P @ A @ P, d.A, rtol=1e-12)
    np.testing.assert_allclose(P @ B, d.B, rtol=1e-12)
    np.testing.assert_allclose(d.phi(np.array([0.0, 0.1])), [0.1 * math.sin(0.1), 0.8 * math.sin(0.1)])
    with pytest.raises(dataclasses_frozen_error()):
        d.N = 1.0


def dataclasses_frozen_error():
    import dataclasses

    return dataclasses.FrozenInstanceError


def test_design_model_lane_keeping_is_eq_13():
    d = design_model_lane_keeping()
    m, J, lf, lr, V = 1500.0, 2208.0, 1.0065, 1.4625, 20.0
    cf, cr = TS_CYF[0], TS_CYR[0]
    assert d.A_rules[0][0, 0] == pytest.approx(-2 * (cf + cr) / (m * V))
    assert d.A_rules[0][1, 1] == pytest.approx(-2 * (lf ** 2 * cf + lr ** 2 * cr) / (J * V))
    assert d.B_rules[1][1, 0] == pytest.approx(2 * lf * TS_CYF[1] / J)
    np.testing.assert_array_equal(d.A_rules[0][3], [V, 5.0, V, 0.0])
    np.testing.assert_array_equal(d.Bd[:, 1], [0, 0, -V, -5.0 * V])
    h1, h2 = d.membership(0.0)
    assert (h1, h2) == pytest.approx((0.83917, 0.16083), abs=1e-5)
    # the TS blend at zero slip and the linear bicycle of the fitted magic formula agree to 0.1 %
    A, B = linear_bicycle("seed001")
    np.testing.assert_allclose(d.A[:2, :2], A, rtol=1e-3)
    np.testing.assert_allclose(d.B[:2, 0], B[:, 0], rtol=1.5e-3)


# --- nominal plant ---------------------------------------------------------------------------------
def test_nominal_linearization_is_the_lane_model():
    nom = make_plant("bicycle_car", "nominal", None)
    lin = nom.linearize()
    A, B, C, D = lin.A, lin.B, lin.C, lin.D
    Al, Bl = linear_bicycle()
    np.testing.assert_allclose(A[:2, :2], Al, rtol=1e-8)
    np.testing.assert_allclose(B[:2], Bl, rtol=1e-8)
    np.testing.assert_allclose(A[2], [0, 1, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(A[3], [20, 5, 20, 0, 0], atol=1e-8)
    o = nom.output_names.index
    assert C[o("lateral_deviation"), 3] == pytest.approx(1.0) and C[o("lateral_deviation"), 2] == pytest.approx(-5.0)
    assert D[o("steer_front_angle"), 0] == pytest.approx(1.0)
    assert nom.output_names == BicycleCarMujoco().output_names == OUTPUT_NAMES


def test_nominal_tire_options():
    x = [0.0, 0.0, 0.0, 0.0, 0.0]
    big = [0.12, 0.0]
    forces = {}
    for tire in ("linear", "pacejka", "ts"):
        nom = BicycleCarNominal(tire=tire)
        forces[tire] = nom._forces(x, big)[0]
    assert forces["linear"] == pytest.approx(0.12 * V1.front.cornering_stiffness)
    assert forces["pacejka"] == pytest.approx(pacejka(0.12, V1.front.B, V1.front.C, V1.front.D, V1.front.E))
    assert forces["ts"] == pytest.approx(2 * ts_tire_force(0.12, TS_CYF, 0.12))
    assert forces["pacejka"] == pytest.approx(forces["ts"], rel=0.03)


@pytest.mark.parametrize("kind", ["mujoco", "nominal"])
@pytest.mark.parametrize("options, message", [
    ({"vehicle": "seed003"}, r"vehicle = 'seed003'; allowed: 'seed001', 'seed002'"),
    ({"speed": -3.0}, r"speed = -3.0; allowed: a finite number > 0"),
    ({"mu": "wet"}, r"mu = 'wet'; allowed: a finite number > 0"),
    ({"road": "autobahn"}, r"road = 'autobahn'; allowed: 'straight', 'double_lane_change' or a Road"),
    ({"tire_scaling": "linear"}, r"tire_scaling = 'linear'; allowed: 'similarity', 'peak'"),
    ({"colour": "red"}, r"unknown option\(s\) colour; allowed: .*vehicle"),
])
def test_bad_options_are_config_errors(kind, options, message):
    with pytest.raises(ConfigError, match=message):
        make_plant("bicycle_car", kind, None, **options)


def test_plant_specific_bad_options():
    with pytest.raises(ConfigError, match=r"roll = 'yes'; allowed: true"):
        BicycleCarMujoco(roll="yes")
    with pytest.raises(ConfigError, match=r"tire = 'ts' is seed 001's identified tyre"):
        BicycleCarNominal(vehicle="seed002", tire="ts")
    with pytest.raises(ConfigError, match=r"tire = 'magic'; allowed: 'linear', 'pacejka', 'ts'"):
        BicycleCarNominal(tire="magic")
    with pytest.raises(ConfigError, match=r"speed = 0"):
        design_model_4ws(speed=0)


def test_outputs_calls_do_not_change_the_trajectory():
    road = double_lane_change(change=60.0, back=60.0)
    a, b = BicycleCarMujoco(road=road), BicycleCarMujoco(road=road)
    y = np.zeros(len(OUTPUT_NAMES))
    for plant, read in ((a, True), (b, False)):
        for k in range(300):
            plant.advance(np.array([0.01 * math.sin(0.02 * k), 0.0]), 10)
            if read:
                plant.outputs(y)
    np.testing.assert_array_equal(state_of(a), state_of(b))
