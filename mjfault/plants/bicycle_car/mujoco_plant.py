"""The MuJoCo plant: the MJCF car with tyre forces, servo and gust in its physics kernel."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from mjfault.design_models.car_4ws import identified_4ws
from mjfault.design_models.vehicle import (DISTURBANCE_INPUTS, INPUT_NAMES, OUTPUT_NAMES, TIRE_SCALINGS, UNITS, Tire,
                                           positive_or_none, tire_at_mu, vehicle_by_name)
from mjfault.errors import ConfigError
from mjfault.mismatch import Knob
from mjfault.models import model_path

from ..base import MujocoPlant, register_plant
from ..kernels import KernelParam, physics_kernel
from ..mjc import FORCES_FORWARD, advance_rows
from .common import MIN_SPEED, ROAD_TARGET
from .road import _curvature, _nearest, _vision, make_road

__all__ = ['ROLL_LOCK', 'BicycleCarMujoco']

ROLL_LOCK = 1e12  # armature [kg m^2] and stiffness [N m/rad] that freeze the roll joint (roll=False)

# the kernel's parameter row (BicycleCarMujoco's KernelParams) and model addresses
(P_A, P_B, P_LW, P_MASS, P_KV, P_VREF, P_BF, P_CF, P_DF, P_EF, P_BR, P_CR, P_DR, P_ER,
 P_LOF, P_HIF, P_STEPF, P_LOR, P_HIR, P_STEPR) = range(20)
(I_QPSI, I_DX, I_DY, I_DPSI, I_ACTF, I_ACTR, I_CMDF, I_CMDR, I_SRVF, I_SRVR, I_XFRC) = range(11)


@physics_kernel
def _tires(i, qpos, qvel, act, p, ix):
    """Axle lateral forces (F_f, F_r) [N] of run i, eqs. (5)-(7), and what the forces reuse."""
    psi = qpos[i, ix[I_QPSI]]
    c, s = math.cos(psi), math.sin(psi)
    vx, vy, r = qvel[i, ix[I_DX]], qvel[i, ix[I_DY]], qvel[i, ix[I_DPSI]]
    u, v = c * vx + s * vy, -s * vx + c * vy
    us = u if u > MIN_SPEED else MIN_SPEED
    df, dr = act[i, ix[I_ACTF]], act[i, ix[I_ACTR]]
    a, b = p[i, P_A], p[i, P_B]
    x = p[i, P_BF] * (df - math.atan((v + a * r) / us))
    Ff = p[i, P_DF] * math.sin(p[i, P_CF] * math.atan(x - p[i, P_EF] * (x - math.atan(x))))
    x = p[i, P_BR] * (dr - math.atan((v - b * r) / us))
    Fr = p[i, P_DR] * math.sin(p[i, P_CR] * math.atan(x - p[i, P_ER] * (x - math.atan(x))))
    return Ff, Fr, c, s, u, v, r, df, dr


@physics_kernel
def _forces(i, qpos, qvel, act, xfrc, userdata, p, ix):
    """Tyre forces (5)-(7), gust and speed hold of run i into its xfrc_applied (world frame, at the CG)."""
    Ff, Fr, c, s, u, v, r, df, dr = _tires(i, qpos, qvel, act, p, ix)
    a, b = p[i, P_A], p[i, P_B]
    fv = userdata[i, 0]
    cf, cr = math.cos(df), math.cos(dr)
    fy = Ff * cf + Fr * cr + fv  # body y
    mz = a * Ff * cf - b * Fr * cr + p[i, P_LW] * fv
    # speed hold: body x net force m (k_v (V - u) - v r); the tyre drag is part of it
    fx = p[i, P_MASS] * (p[i, P_KV] * (p[i, P_VREF] - u) - v * r)
    o = ix[I_XFRC]
    xfrc[i, o] = c * fx - s * fy
    xfrc[i, o + 1] = s * fx + c * fy
    xfrc[i, o + 5] = mz


@physics_kernel
def _servo(i, act, ctrl, p, ix):
    """Rate-limited servo targets of run i from its steering commands."""
    cmd = ctrl[i, ix[I_CMDF]]
    lo, hi, lim = p[i, P_LOF], p[i, P_HIF], p[i, P_STEPF]
    cmd = lo if cmd < lo else (hi if cmd > hi else cmd)
    cur = act[i, ix[I_ACTF]]
    e = cmd - cur
    ctrl[i, ix[I_SRVF]] = cur + (lim if e > lim else (-lim if e < -lim else e))
    cmd = ctrl[i, ix[I_CMDR]]
    lo, hi, lim = p[i, P_LOR], p[i, P_HIR], p[i, P_STEPR]
    cmd = lo if cmd < lo else (hi if cmd > hi else cmd)
    cur = act[i, ix[I_ACTR]]
    e = cmd - cur
    ctrl[i, ix[I_SRVR]] = cur + (lim if e > lim else (-lim if e < -lim else e))


@physics_kernel
def car_physics(qpos, qvel, act, ctrl, qfrc, xfrc, userdata, params, index):
    """Once per physics step: the servo targets, then the forces, of every run."""
    for i in range(qpos.shape[0]):
        _servo(i, act, ctrl, params, index)
        _forces(i, qpos, qvel, act, xfrc, userdata, params, index)


@physics_kernel
def car_tires(qpos, qvel, act, params, index, out):
    """The axle forces (F_f, F_r) of every run into out (N, 2) (reported, not applied)."""
    for i in range(qpos.shape[0]):
        Ff, Fr, c, s, u, v, r, df, dr = _tires(i, qpos, qvel, act, params, index)
        out[i, 0] = Ff
        out[i, 1] = Fr


@physics_kernel
def car_forces(qpos, qvel, act, ctrl, qfrc, xfrc, userdata, params, index):
    """The forces of the current state alone (before ``mj_forward`` reads the outputs)."""
    for i in range(qpos.shape[0]):
        _forces(i, qpos, qvel, act, xfrc, userdata, params, index)


# car_outputs' index: the physics kernel's first six addresses, then the roll's qpos
O_QROLL = 6


@physics_kernel
def car_outputs(qpos, qvel, qacc, act, rx, ry, rth, rk, rc, rsn, ds, n, length, ls, hint, ix, out):
    """The outputs (OUTPUT_NAMES order) of every run into out (N, 14), from qpos/qvel/qacc/act
    (qacc consistent with the forces: after the forward dynamics) and the road's table;
    ``ls`` (N,) the look-ahead distances; ``hint`` (N,): the last projection's arc length, NaN
    for none (then the nearest node), replaced by this one's."""
    for i in range(qpos.shape[0]):
        psi = qpos[i, ix[I_QPSI]]
        c, s = math.cos(psi), math.sin(psi)
        vx, vy = qvel[i, ix[I_DX]], qvel[i, ix[I_DY]]
        u, v = c * vx + s * vy, -s * vx + c * vy
        X, Y = qpos[i, 0], qpos[i, 1]
        guess = hint[i]
        if guess != guess:
            guess = _nearest(rx, ry, X, Y) * ds
        y_l, psi_l, s_cg, e = _vision(rx, ry, rth, rk, rc, rsn, ds, n, length, X, Y, psi, ls[i], guess)
        hint[i] = s_cg
        out[i, 0] = qvel[i, ix[I_DPSI]]
        out[i, 1] = math.atan2(v, u)
        out[i, 2] = -s * qacc[i, ix[I_DX]] + c * qacc[i, ix[I_DY]]
        out[i, 3] = y_l
        out[i, 4] = psi_l
        out[i, 5] = e
        out[i, 6] = act[i, ix[I_ACTF]]
        out[i, 7] = act[i, ix[I_ACTR]]
        out[i, 8] = u
        out[i, 9] = X
        out[i, 10] = Y
        out[i, 11] = psi
        out[i, 12] = qpos[i, ix[O_QROLL]]
        out[i, 13] = _curvature(rk, ds, n, length, s_cg)


@physics_kernel
def car_curvatures(rk, ds, n, length, s, out):
    """The road curvature at arc length s[i] of every run into out (N,)."""
    for i in range(s.shape[0]):
        out[i] = _curvature(rk, ds, n, length, s[i])


class CarRows:
    """The batched engine's car I/O over N runs (``BicycleCarMujoco.rows``): outputs, plant
    disturbances and the gust input on the batch's (N, .) state arrays, with the single run's
    kernels; qacc from the batch's forward dynamics of all runs at once."""

    def __init__(self, plants, physics):
        self.plants, self.physics = plants, physics
        self.road = plants[0].road
        N = len(plants)
        self.ls = np.array([p._ls for p in plants])
        self.mu = np.array([p.mu for p in plants])
        self.oix = plants[0].output_index()
        self.hint = np.full(N, math.nan)
        self.tires, self.curvature = np.zeros((N, 2)), np.zeros(N)

    def reset(self) -> None:
        self.hint[:] = math.nan

    # what the compiled engine's periods end with (mjfault.plants.mjc): these outputs' forces and forward
    forward_after_period = FORCES_FORWARD

    def outputs(self, alive, out: np.ndarray) -> None:
        ph = self.physics
        if not ph.outputs_current():
            # the forces of the current state, as the single run's outputs() computes them
            car_forces(ph.qpos, ph.qvel, ph.act, ph.ctrl, ph.qfrc, ph.xfrc, ph.userdata, ph.P, ph.index)
            ph.forward(alive)
        car_outputs(ph.qpos, ph.qvel, ph.qacc, ph.act, *self.road.table, self.ls, self.hint, self.oix, out)

    def disturbances(self, out: np.ndarray) -> None:
        """``disturbances()`` of every run (its order: gust, tyre forces, curvature, mu)."""
        ph = self.physics
        out[:, 0] = ph.userdata[:, 0]
        car_tires(ph.qpos, ph.qvel, ph.act, ph.P, ph.index, self.tires)
        out[:, 1:3] = self.tires
        car_curvatures(self.road.table[3], *self.road.table[6:], self.hint, self.curvature)
        out[:, 3] = self.curvature
        out[:, 4] = self.mu

    def set_disturbance_inputs(self, inputs: np.ndarray) -> None:
        """``set_disturbance_inputs`` of every run: (N, 1) gust forces [N] (checked finite at reset)."""
        self.physics.userdata[:, 0] = inputs[:, 0]


@physics_kernel
def car_advance(fns, ms, ds, fields, sizes, warnings, params, index, states, spec, runs, nsteps, batch, moved,
                   forward, qacc_at, sensordata_at, qacc, sensordata):
    """A period of ``car_physics`` then ``mj_step`` for some runs in one call (mjfault.plants.mjc)."""
    advance_rows(car_physics, car_forces, fns, ms, ds, fields, sizes, warnings, params, index, states, spec, runs,
                 nsteps, batch, moved, forward, qacc_at, sensordata_at, qacc, sensordata)


@register_plant("bicycle_car")
class BicycleCarMujoco(MujocoPlant):
    r"""The MJCF ``models/bicycle_car/bicycle_car.xml`` as the true plant.

    MuJoCo integrates the unsprung frame ``car`` (slide ``slide_x``, slide
    ``slide_y``, hinge ``yaw``) and the sprung ``chassis`` on hinge ``roll``
    (spring, damper, CG height: not in any observer's model). Once per physics
    step the physics kernel (:func:`car_physics`)

    1. rate-limits the steering servos: servo ctrl = act + clamp(cmd - act,
       +- w), w = R h / (1 - exp(-h/tau)) (~ R tau), so the filterexact servo
       runs the lag act' = (cmd - act)/tau, exact per step, but moves at most
       R h per step (tau = actuator dynprm[0], R = actuator user[0];
       commands clamped to the ctrlrange, angles to the actrange);
    2. computes the slip angles from the body-frame velocity (u, v),
       :math:`\alpha_f = \delta_f - \arctan\frac{v + a r}{u}`,
       :math:`\alpha_r = \delta_r - \arctan\frac{v - b r}{u}` (eq. 7 without the
       small-angle approximation), the axle forces of eqs. (5)-(6) at the
       road's adhesion mu (geom ``road`` friction[0], :func:`tire_at_mu`);
    3. applies at the CG (``xfrc_applied`` of ``car``, world frame) the tyre
       forces along each wheel's lateral axis with their yaw moments, the gust
       F_v (``userdata[0]``) at l_w ahead of the CG along the body y axis, and
       the speed hold along the body x axis,
       :math:`F_x = m(k_v(V - u) - v r)` net of the tyre drag
       :math:`-F_f\sin\delta_f - F_r\sin\delta_r` (so u' = k_v (V - u)).

    Options: ``vehicle`` ("seed001" | "seed002"), ``speed`` [m/s] (default the
    vehicle's), ``mu`` (default the vehicle's), ``road`` ("straight" |
    "double_lane_change" | a :class:`Road`), ``roll`` (False freezes the roll
    joint), ``tire_scaling`` ("similarity" | "peak", :func:`tire_at_mu`).
    Inputs: ``steer_front``, ``steer_rear`` [rad] servo commands. Outputs
    (:data:`OUTPUT_NAMES`, SI/rad): yaw rate r, side slip beta = atan2(v, u),
    lateral acceleration (body y, from qacc), y_L, psi_L (eqs. 2-3 from the
    road geometry), the CG's lateral deviation e, the road-wheel angles, u,
    x, y, yaw, roll. Parameter faults: ``("geom", "road", "friction")`` is mu;
    every other model field through the base class (tau: ``("actuator",
    "front_servo", "dynprm")``, rate limit ``("actuator", "front_servo",
    "user")``).
    """

    units = UNITS
    mismatch_knobs = {
        "mass": Knob("the car's mass (frame and chassis)", "x", "scale",
                     (("body", "car", "mass", None), ("body", "chassis", "mass", None))),
        "yaw_inertia": Knob("the inertias of frame and chassis (I_z with the others)", "x", "scale",
                            (("body", "car", "inertia", None), ("body", "chassis", "inertia", None))),
        "servo_lag": Knob("both steering servos' time constant tau", "s", "set",
                          (("actuator", "front_servo", "dynprm", 0), ("actuator", "rear_servo", "dynprm", 0))),
        "adhesion": Knob("the road's friction mu (the tyres' peak force)", "x", "scale",
                         (("geom", ROAD_TARGET, "friction", 0),)),
        "tire_stiffness": Knob("both tyres' magic-formula stiffness factor B (the cornering stiffness "
                               "B C D and the curve's shape)", "x", "scale",
                               (("numeric", "tire_front", "data", 0), ("numeric", "tire_rear", "data", 0))),
    }

    state_spec = (
        ("x", "qpos", "slide_x"),
        ("y", "qpos", "slide_y"),
        ("yaw", "qpos", "yaw"),
        ("roll", "qpos", "roll"),
        ("vx", "qvel", "slide_x"),
        ("vy", "qvel", "slide_y"),
        ("yaw_rate", "qvel", "yaw"),
        ("roll_rate", "qvel", "roll"),
        ("steer_front_angle", "act", "front_servo"),
        ("steer_rear_angle", "act", "rear_servo"),
    )
    input_names = INPUT_NAMES
    output_names = ()  # computed, set after __init__
    disturbance_inputs = DISTURBANCE_INPUTS

    physics_kernel = staticmethod(car_physics)
    physics_advance = staticmethod(car_advance)
    kernel_param_count = 20
    _a, _b, _lw, _mass, _kv, _v_ref = (KernelParam(i) for i in (P_A, P_B, P_LW, P_MASS, P_KV, P_VREF))
    _Bf, _Cf, _Df, _Ef = (KernelParam(i) for i in (P_BF, P_CF, P_DF, P_EF))
    _Br, _Cr, _Dr, _Er = (KernelParam(i) for i in (P_BR, P_CR, P_DR, P_ER))
    _lof, _hif, _stepf = (KernelParam(i) for i in (P_LOF, P_HIF, P_STEPF))
    _lor, _hir, _stepr = (KernelParam(i) for i in (P_LOR, P_HIR, P_STEPR))

    def __init__(self, physics_dt: float | None = None, vehicle: str = "seed001", speed: float | None = None,
                 mu: float | None = None, road="straight", roll: bool = True,
                 tire_scaling: str = "similarity", xml_path=None):
        where = type(self).__name__
        self.vehicle = vehicle_by_name(vehicle, where)
        self.speed = self.vehicle.speed if speed is None else positive_or_none(speed, "speed", where)
        mu = self.vehicle.mu if mu is None else positive_or_none(mu, "mu", where)
        if tire_scaling not in TIRE_SCALINGS:
            raise ConfigError(f"{where}: tire_scaling = {tire_scaling!r}; allowed: "
                              f"{', '.join(map(repr, TIRE_SCALINGS))}")
        if not isinstance(roll, bool):
            raise ConfigError(f"{where}: roll = {roll!r}; allowed: true (roll joint with suspension) "
                              "or false (roll frozen)")
        self.tire_scaling, self.roll = tire_scaling, roll
        self.road = make_road(road, where)
        self._hint = np.full(1, math.nan)  # car_outputs' projection hint (``_s_hint``)
        self._oargs = None  # car_outputs' arguments, bound on first use (``_refresh`` unbinds them)
        self._yrow = np.zeros((1, len(OUTPUT_NAMES)))
        self._v_ref = self.speed  # the speed hold's target [m/s] (set_speed); constant over an advance
        super().__init__(model_path("bicycle_car") if xml_path is None else xml_path, physics_dt)
        self.output_names = OUTPUT_NAMES
        m, d, obj = self.model, self.data, mujoco.mjtObj
        jnt = {n: self._id(obj.mjOBJ_JOINT, n, where) for n in ("slide_x", "slide_y", "yaw", "roll")}
        self._dx, self._dy, self._dpsi, self._droll = (int(m.jnt_dofadr[jnt[n]]) for n in
                                                       ("slide_x", "slide_y", "yaw", "roll"))
        self._qpsi, self._qroll = int(m.jnt_qposadr[jnt["yaw"]]), int(m.jnt_qposadr[jnt["roll"]])
        self._jroll = jnt["roll"]
        self._cmd_f = self._id(obj.mjOBJ_ACTUATOR, "steer_front", where)
        self._cmd_r = self._id(obj.mjOBJ_ACTUATOR, "steer_rear", where)
        self._srv_f = self._id(obj.mjOBJ_ACTUATOR, "front_servo", where)
        self._srv_r = self._id(obj.mjOBJ_ACTUATOR, "rear_servo", where)
        self._act_f, self._act_r = int(m.actuator_actadr[self._srv_f]), int(m.actuator_actadr[self._srv_r])
        self._body = self._id(obj.mjOBJ_BODY, "car", where)
        self._chassis = self._id(obj.mjOBJ_BODY, "chassis", where)
        self._geom_road = self._id(obj.mjOBJ_GEOM, ROAD_TARGET, where)
        self._site = {n: self._id(obj.mjOBJ_SITE, n, where) for n in
                      ("cg", "front_axle", "rear_axle", "wind_point", "look_ahead")}
        self._num = {n: self._id(obj.mjOBJ_NUMERIC, n, where) for n in ("tire_front", "tire_rear", "speed_hold")}
        if m.nuserdata < 1 or m.nuser_actuator < 1:
            raise ConfigError(f"{where}: {self.xml_path} needs <size nuserdata='1' nuser_actuator='1'/>")
        self._apply_vehicle()
        m.geom_friction[self._geom_road, 0] = mu
        if not roll:
            m.dof_armature[self._droll] = ROLL_LOCK
            m.jnt_stiffness[self._jroll] = ROLL_LOCK
            m.dof_damping[self._droll] = 2.0 * ROLL_LOCK  # critical: omega_n = 1 rad/s
        mujoco.mj_setConst(m, d)
        key = self._key_id
        m.key_qvel[key, self._dx] = self.speed
        self._xfrc = d.xfrc_applied[self._body]
        self._userdata = d.userdata
        self._ay = 0.0
        self._tire_out = np.zeros((1, 2))
        self._oix = self.output_index()
        self._dist = {"gust_force": 0.0, "front_tire_force": 0.0, "rear_tire_force": 0.0,
                      "road_curvature": 0.0, "mu": 0.0}
        self._refresh()
        self.reset()

    # -- vehicle ---------------------------------------------------------------------------------
    def _apply_vehicle(self) -> None:
        """Write the parameter set into the compiled model (masses, inertias, axle sites, tyres, roll)."""
        v, m = self.vehicle, self.model
        mu_frac = v.unsprung_fraction
        ms, mu_ = v.sprung_mass, v.mass * mu_frac
        izu, izs = v.yaw_inertia * mu_frac, v.yaw_inertia * (1.0 - mu_frac)
        m.body_mass[self._body] = mu_
        m.body_inertia[self._body] = (izu * 150.0 / 287.04, izu * 150.0 / 287.04, izu)
        m.body_mass[self._chassis] = ms
        m.body_inertia[self._chassis] = (v.sprung_roll_inertia, izs, izs)
        m.body_pos[self._chassis] = (0.0, 0.0, v.roll_axis_height)
        m.body_ipos[self._chassis] = (0.0, 0.0, v.cg_height)
        m.jnt_stiffness[self._jroll] = v.roll_stiffness
        m.dof_damping[self._droll] = v.roll_damping
        m.site_pos[self._site["front_axle"]] = (v.a, 0.0, 0.0)
        m.site_pos[self._site["rear_axle"]] = (-v.b, 0.0, 0.0)
        m.site_pos[self._site["wind_point"]] = (v.wind_arm, 0.0, 0.0)
        m.site_pos[self._site["look_ahead"]] = (v.look_ahead, 0.0, 0.0)
        for name, tire in (("tire_front", v.front), ("tire_rear", v.rear)):
            adr = int(m.numeric_adr[self._num[name]])
            m.numeric_data[adr:adr + 4] = (tire.B, tire.C, tire.D, tire.E)

    def _refresh(self) -> None:
        """Cache the numbers the physics kernel reads (its parameter row); after every set_parameter."""
        m = self.model
        self._mass = float(m.body_mass[self._body] + m.body_mass[self._chassis])
        self._a = float(m.site_pos[self._site["front_axle"], 0])
        self._b = -float(m.site_pos[self._site["rear_axle"], 0])
        self._lw = float(m.site_pos[self._site["wind_point"], 0])
        self._ls = float(m.site_pos[self._site["look_ahead"], 0])
        self._oargs = None
        mu = float(m.geom_friction[self._geom_road, 0])
        if not (math.isfinite(mu) and mu > 0.0):
            raise ConfigError(f"{type(self).__name__}: road adhesion mu = geom 'road' friction[0] = {mu}; "
                              "allowed: > 0")
        self._mu = mu
        tires = []
        for name in ("tire_front", "tire_rear"):
            adr = int(m.numeric_adr[self._num[name]])
            B, C, D, E = (float(x) for x in m.numeric_data[adr:adr + 4])
            tires.append(tire_at_mu(Tire(B, C, D, E), mu, self.tire_scaling))
        (self._Bf, self._Cf, self._Df, self._Ef), (self._Br, self._Cr, self._Dr, self._Er) = tires
        self._kv = float(m.numeric_data[int(m.numeric_adr[self._num["speed_hold"]])])
        self._servo = []
        for cmd, srv in ((self._cmd_f, self._srv_f), (self._cmd_r, self._srv_r)):
            tau = float(m.actuator_dynprm[srv, 0])
            rate = float(m.actuator_user[srv, 0])
            if not (tau > 0.0 and rate > 0.0):
                raise ConfigError(f"{type(self).__name__}: servo {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, srv)!r}"
                                  f": tau = {tau}, rate limit = {rate}; allowed: both > 0")
            lo, hi = (float(x) for x in m.actuator_ctrlrange[cmd])
            # filterexact moves act by (c - act)(1 - exp(-h/tau)) per step: a target offset of
            # R h / (1 - exp(-h/tau)) moves it by exactly R h (-> R tau for h << tau)
            h = float(m.opt.timestep)
            self._servo.append((lo, hi, rate * h / -math.expm1(-h / tau)))
        (self._lof, self._hif, self._stepf), (self._lor, self._hir, self._stepr) = self._servo

    @property
    def mu(self) -> float:
        return self._mu

    def cornering_stiffness(self) -> tuple[float, float]:
        """(front, rear) axle slope B C D at the current mu [N/rad]."""
        return self._Bf * self._Cf * self._Df, self._Br * self._Cr * self._Dr

    # -- interface -------------------------------------------------------------------------------
    def reset(self, x0=None) -> None:
        super().reset(x0)
        d = self.data
        d.xfrc_applied[:] = 0.0
        d.userdata[:] = 0.0
        self._v_ref = self.speed
        self._s_hint = None
        self._sensors_stale = True

    def set_gust(self, force: float) -> None:
        """Lateral wind-gust force F_v [N] (body y, positive left) at l_w ahead of the CG, from the next step."""
        f = float(force)
        if not math.isfinite(f):
            raise ConfigError(f"{type(self).__name__}.set_gust: force = {force!r}; allowed: a finite number [N]")
        self._userdata[0] = f
        self._sensors_stale = True

    def set_disturbance_inputs(self, values) -> None:
        """``disturbance_inputs`` order: (gust_force [N],)."""
        self.set_gust(values[0])

    def set_speed(self, speed: float) -> None:
        """The speed the speed hold keeps [m/s] (from the next step)."""
        self._v_ref = positive_or_none(speed, "speed", f"{type(self).__name__}.set_speed", allow_none=False)

    def disturbances(self) -> dict[str, float]:
        """Gust F_v [N], current axle tyre forces [N], road curvature at the CG [1/m], mu."""
        Ff, Fr = self._tires()
        dist = self._dist
        dist["gust_force"] = self._userdata.item(0)
        dist["front_tire_force"] = Ff
        dist["rear_tire_force"] = Fr
        s = self._s_hint if self._s_hint is not None else self.road.project(
            self._qpos.item(0), self._qpos.item(1))[0]
        dist["road_curvature"] = self.road.curvature_at(s)
        dist["mu"] = self._mu
        return dist

    # -- physics ---------------------------------------------------------------------------------
    def _tires(self) -> tuple[float, float]:
        """Axle lateral forces (F_f, F_r) [N] at the current state (for ``disturbances()``): the
        kernel's own formulas."""
        args = self._kargs
        if args is None:
            args = self._kargs = self.kernel_args()
        car_tires(args[0], args[1], args[2], args[7], args[8], self._tire_out)
        return self._tire_out.item(0, 0), self._tire_out.item(0, 1)

    def kernel_index(self) -> np.ndarray:
        return np.array([self._qpsi, self._dx, self._dy, self._dpsi, self._act_f, self._act_r, self._cmd_f,
                         self._cmd_r, self._srv_f, self._srv_r, 6 * self._body], dtype=np.int64)

    @classmethod
    def rows(cls, plants, physics):
        road = plants[0].road
        if any(p.road is not road for p in plants):
            return "the runs drive on different roads"
        return CarRows(plants, physics)

    def output_index(self) -> np.ndarray:
        """``car_outputs``' model addresses (the same for every run of one model)."""
        return np.array([self._qpsi, self._dx, self._dy, self._dpsi, self._act_f, self._act_r, self._qroll],
                        dtype=np.int64)

    @property
    def _s_hint(self) -> float | None:
        """The last road projection's arc length (None: none yet); the outputs kernel's row."""
        h = self._hint.item(0)
        return None if h != h else h

    @_s_hint.setter
    def _s_hint(self, value) -> None:
        self._hint[0] = math.nan if value is None else value

    def _compute_outputs(self, out: np.ndarray) -> None:
        """Outputs from qpos/qvel/qacc (qacc consistent with the forces: call after mj_forward)."""
        args = self._oargs
        if args is None:
            args = self._oargs = (self._qpos[None], self._qvel[None], self._qacc[None], self._act[None],
                                  *self.road.table, np.full(1, self._ls), self._hint, self._oix, self._yrow)
        car_outputs(*args)
        out[:] = self._yrow[0]

    def outputs(self, out: np.ndarray) -> None:
        if self._sensors_stale:
            # forces of the current state (the physics kernel rewrites them before a step), then
            # the forward dynamics: in one compiled call where there is one (no step)
            aargs = self._aargs
            if aargs is None:
                aargs = self._aargs = self.advance_args()
            if aargs:
                car_advance(*aargs, 0, False, self._moved, FORCES_FORWARD, *self._aargs_tail)
            else:
                args = self._kargs
                if args is None:
                    args = self._kargs = self.kernel_args()
                car_forces(*args)
                mujoco.mj_forward(self.model, self.data)
            self._sensors_stale = False
        self._compute_outputs(out)

    def _outputs_after_forward(self, yout: np.ndarray) -> None:
        if yout.shape[0] == len(self.output_names):
            self._compute_outputs(yout)

    def linearize(self, x0=None, u0=None, eps: float = 1e-6):
        """Base-class central differences; the road projection hint is kept out of it."""
        hint = self._s_hint
        try:
            self._s_hint = None
            return super().linearize(x0, u0, eps)
        finally:
            self._s_hint = hint

    def linearize_bicycle(self, eps: float = 1e-6):
        r"""(A, B) in the linear bicycle's x = (beta, r), u = (delta_f, delta_r) at the keyframe.

        From :meth:`linearize` (straight driving along x, psi = 0): with
        beta = v_y / V - psi, the rows and columns map as
        :math:`A_{\beta\beta} = A_{v_y v_y}`, :math:`A_{\beta r} = A_{v_y r}/V - 1`,
        :math:`A_{r\beta} = V A_{r v_y}`, :math:`A_{rr}`; the steering columns
        are the servo-angle columns (servo bypassed). The roll mode (roll, roll_rate: a
        well-damped ~2 Hz pair) is condensed out quasi-statically, A11 - A12 A22^-1 A21: the
        low-frequency model the two-state bicycle is (dropping the roll rows instead misses the
        load transfer's effect on the side-slip row by half).
        """
        A = self.linearize(eps=eps).A
        n = {name: i for i, name in enumerate(self.state_names)}
        keep = [n[k] for k in self.state_names if k not in ("roll", "roll_rate")]
        fast = [n["roll"], n["roll_rate"]]
        reduced = A[np.ix_(keep, keep)] - A[np.ix_(keep, fast)] @ np.linalg.solve(
            A[np.ix_(fast, fast)], A[np.ix_(fast, keep)])
        A = np.zeros_like(A)
        A[np.ix_(keep, keep)] = reduced
        vy, r, f, rr = n["vy"], n["yaw_rate"], n["steer_front_angle"], n["steer_rear_angle"]
        V = self.speed
        Ab = np.array([[A[vy, vy], A[vy, r] / V - 1.0], [V * A[r, vy], A[r, r]]])
        Bb = np.array([[A[vy, f] / V, A[vy, rr] / V], [A[r, f], A[r, rr]]])
        return Ab, Bb

    def identified_design_model(self, kind: str, **params):
        """Seed 002's model with A, B from :meth:`linearize_bicycle` at the keyframe."""
        return identified_4ws(kind, params, *self.linearize_bicycle())

    # -- parameters ------------------------------------------------------------------------------
    def set_parameter(self, element: str, target: str | None, field: str, value) -> None:
        """Base class, then the cached numbers are refreshed; a rejected value leaves the model as it was."""
        before = super().get_parameter(element, target, field)
        super().set_parameter(element, target, field, value)
        try:
            self._refresh()
        except ConfigError:
            super().set_parameter(element, target, field, before)
            self._refresh()
            raise


