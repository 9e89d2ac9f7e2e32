r"""Fixed-wing UAV, longitudinal motion (seed 003_05df4b6d9b2c6654.txt, section 5).

Seed 003 (Zhang, Zhu, Yi, Electronics 2021, 10, 1487): the nonlinear
longitudinal model (25), Table 1, and the linear model (26) with the printed
A, B1, B2, C and the exosystem matrices W, V of Models 1 and 2. This module holds
the MuJoCo plant (rigid airframe, slide x, slide z, pitch hinge; thrust and elevator servo
actuators; aerodynamics (25) in its physics kernel) and the **nominal plant** (the design model
(26) as an ODE); Table 1 and the design model, which is all the observers and the controller
know, are :mod:`mjfault.design_models.uav_longitudinal`'s.

Eq. (25) with gravity (the extracted text prints no gravity terms; a rigid
body in MuJoCo has them) in wind axes, ``gamma = theta - alpha``:

.. math::

    \dot V &= \frac{\bar q S}{m}(C_{X1} + C_{X\alpha}\alpha + C_{X\alpha^2}\alpha^2)
              + \frac{T\cos\alpha}{m} - g\sin\gamma \\
    \dot\alpha &= \frac{1}{mV}\left[\bar q S (C_{Z1} + C_{Z\alpha}\alpha) - T\sin\alpha\right]
              + q + \frac{g\cos\gamma}{V} \\
    \dot q &= \frac{\bar q S \bar c}{I_{yy}}(C_{M1} + C_{Me}\delta_e + C_{M\alpha}\alpha
              + C_{M\tilde q}\tilde q), \quad \tilde q = \frac{\bar c q}{2V},
              \quad \bar q = \tfrac12 \rho V^2 \\
    \dot\theta &= q

Units: inside this module (and MuJoCo) radians; the **paper's units** (V m/s,
alpha deg, q deg/s, theta deg, T N, delta_e deg) are what the plants expose
(outputs, elevator command) and what the design model uses.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from mjfault.design_models.uav_longitudinal import (
    CHORD, CM1, CMA, CME, CMQ, CX1, CXA, CXA2, CZ1, CZA, DEG, DISTURBANCE_INPUT, INPUT_NAMES, OUTPUT_NAMES,
    PAPER_A, PAPER_B1, PAPER_B2, RHO, STATE_NAMES, WING_AREA, DesignModel, Trim, identified, trim)
from mjfault.errors import ConfigError
from mjfault.mismatch import Knob
from mjfault.models import model_path

from .base import MujocoPlant, register_plant
from .kernels import physics_kernel
from .mjc import advance_rows, no_forces
from .nominal import NominalPlant

# Not in the paper (our choices, README):
ELEVATOR_TIME_CONSTANT = 0.05  # first-order servo [s] (20 rad/s bandwidth)
MIN_AIRSPEED = 1.0  # floor of V in q_tilde and the alpha' denominator [m/s]
PHYSICS_DT = 1e-3  # the MJCF's <option timestep>; the nominal plant's default step
WIND_INPUTS = ("wind_x", "wind_z")  # MuJoCo plant: world-frame wind [m/s] (the physical gust)
# the MuJoCo states are SI; the outputs, the elevator (command and servo state) and d are
# in the paper's units (26)
UNITS = {"x": "m", "z": "m", "theta": "rad", "vx": "m/s", "vz": "m/s", "q": "rad/s", "elevator": "deg",
         "airspeed": "m/s", "alpha": "deg", "pitch_rate": "deg/s", "pitch": "deg", "thrust": "N",
         "wind_x": "m/s", "wind_z": "m/s", "d": "1"}

I_DX, I_DZ, I_DP, I_QP, I_AE, I_XFRC = range(6)  # the kernel's model addresses


@physics_kernel
def uav_physics(qpos, qvel, act, ctrl, qfrc, xfrc, userdata, params, index):
    """Lift, drag and pitching moment of eq. (25) at the COM (xfrc_applied, world frame), per run.

    Wind axes: X along the air-relative velocity, Z perpendicular (down for gamma = 0);
    F = q_bar S (C_X e_v - C_Z e_L), e_L = (-sin g, cos g); pitch moment M (nose up) is the
    torque -M about world y (the other components stay 0: planar).
    """
    dx, dz, dp, qp, ae, o = index[I_DX], index[I_DZ], index[I_DP], index[I_QP], index[I_AE], index[I_XFRC]
    for i in range(qpos.shape[0]):
        vx = qvel[i, dx] - userdata[i, 0]
        vz = qvel[i, dz] - userdata[i, 1]
        V = math.sqrt(vx * vx + vz * vz)
        gam = math.atan2(vz, vx)
        a = qpos[i, qp] - gam
        q = qvel[i, dp]
        Vs = V if V > MIN_AIRSPEED else MIN_AIRSPEED
        Q = 0.5 * RHO * V * V * WING_AREA
        de = act[i, ae] / DEG
        cx = CX1 + CXA * a + CXA2 * a * a
        cz = CZ1 + CZA * a
        cm = CM1 + CME * de + CMA * a + CMQ * CHORD * q / (2.0 * Vs)
        cg, sg = math.cos(gam), math.sin(gam)
        X, Z = Q * cx, Q * cz
        xfrc[i, o] = X * cg + Z * sg
        xfrc[i, o + 2] = X * sg - Z * cg
        xfrc[i, o + 4] = -Q * CHORD * cm


@physics_kernel
def uav_advance(fns, ms, ds, fields, sizes, warnings, params, index, states, spec, runs, nsteps, batch, moved,
                   forward, qacc_at, sensordata_at, qacc, sensordata):
    """A period of ``uav_physics`` then ``mj_step`` for some runs in one call (mjfault.plants.mjc)."""
    advance_rows(uav_physics, no_forces, fns, ms, ds, fields, sizes, warnings, params, index, states, spec, runs,
                 nsteps, batch, moved, forward, qacc_at, sensordata_at, qacc, sensordata)


@register_plant("uav_longitudinal")
class UavLongitudinalMujoco(MujocoPlant):
    r"""The MJCF ``models/uav_longitudinal/uav_longitudinal.xml`` as the true plant.

    MuJoCo integrates the rigid airframe (28 kg, Iyy = 10.9 kg m^2) on slide
    ``forward`` (x), slide ``altitude`` (z) and hinge ``pitch`` (axis -y: nose
    up positive), with gravity, the ``thrust`` actuator (a force along the body
    x axis at the COM) and the ``elevator`` servo (``filterexact``, tau =
    0.05 s; act = deflection [deg], no force of its own). :meth:`custom_physics`
    applies, once per physics step, lift, drag and pitching moment of eq. (25)
    at the COM through ``xfrc_applied``, from the air-relative velocity
    (ground velocity minus the wind of :meth:`set_wind`, kept in
    ``userdata[0:2]``).

    State: the joint coordinates and velocities plus the servo deflection.
    Outputs: the paper's x = (V [m/s], alpha [deg], q [deg/s], theta [deg]),
    computed from qpos/qvel (V, alpha are no scalar MuJoCo sensors). Inputs:
    ``thrust`` [N], ``elevator`` command [deg]. :meth:`linearize_paper` gives
    (A, B) in the paper's coordinates.
    """

    units = UNITS
    mismatch_knobs = {
        "mass": Knob("the airframe's mass m", "x", "scale", (("body", "airframe", "mass", None),)),
        "pitch_inertia": Knob("the airframe's inertia (I_yy with the others)", "x", "scale",
                              (("body", "airframe", "inertia", None),)),
        "elevator_lag": Knob("the elevator servo's time constant", "s", "set",
                             (("actuator", "elevator", "dynprm", 0),)),
    }

    state_spec = (
        ("x", "qpos", "forward"),
        ("z", "qpos", "altitude"),
        ("theta", "qpos", "pitch"),
        ("vx", "qvel", "forward"),
        ("vz", "qvel", "altitude"),
        ("q", "qvel", "pitch"),
        ("elevator", "act", "elevator"),
    )
    physics_kernel = staticmethod(uav_physics)
    physics_advance = staticmethod(uav_advance)
    input_names = INPUT_NAMES
    output_names = ()  # resolved by the base as MuJoCo sensors: none; set after __init__
    disturbance_inputs = WIND_INPUTS

    def __init__(self, physics_dt: float | None = None, xml_path=None):
        where = type(self).__name__
        super().__init__(model_path("uav_longitudinal") if xml_path is None else xml_path, physics_dt)
        self.output_names = OUTPUT_NAMES
        m = self.model
        self._dx = int(m.jnt_dofadr[self._id(mujoco.mjtObj.mjOBJ_JOINT, "forward", where)])
        self._dz = int(m.jnt_dofadr[self._id(mujoco.mjtObj.mjOBJ_JOINT, "altitude", where)])
        self._dp = int(m.jnt_dofadr[self._id(mujoco.mjtObj.mjOBJ_JOINT, "pitch", where)])
        self._qp = int(m.jnt_qposadr[self._id(mujoco.mjtObj.mjOBJ_JOINT, "pitch", where)])
        self._ae = int(m.actuator_actadr[self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, "elevator", where)])
        self._body = self._id(mujoco.mjtObj.mjOBJ_BODY, "airframe", where)
        if m.nuserdata < 2:
            raise ConfigError(f"{where}: {self.xml_path} needs <size nuserdata='2'/> (wind)")
        self._xfrc = self.data.xfrc_applied[self._body]
        self._userdata = self.data.userdata
        self._dist = {"wind_x": 0.0, "wind_z": 0.0}
        self.reset()

    def reset(self, x0=None) -> None:
        super().reset(x0)
        self.data.userdata[:] = 0.0
        self.data.xfrc_applied[:] = 0.0

    def set_wind(self, wind_x: float, wind_z: float) -> None:
        """Horizontal and vertical wind [m/s] (world frame) seen by the aerodynamics from the next step."""
        self._userdata[0] = float(wind_x)
        self._userdata[1] = float(wind_z)
        self._sensors_stale = True

    def initial_state(self, values, where: str) -> np.ndarray:
        """Also accepts the paper's state (airspeed [m/s], alpha, pitch_rate, pitch [deg]):
        missing entries at the trim, level position, elevator at trim, no wind."""
        if not hasattr(values, "items") or not set(values) <= set(STATE_NAMES):
            unknown = sorted(set(values) - set(STATE_NAMES) - set(self.state_names)) \
                if hasattr(values, "items") else []
            if unknown or (set(values) & set(STATE_NAMES) and set(values) & set(self.state_names)):
                raise ConfigError(
                    f"{where}: initial_state names {unknown[0] if unknown else sorted(values)!r}; give "
                    f"either the paper's state ({', '.join(STATE_NAMES)}) or the MuJoCo plant's "
                    f"({', '.join(self.state_names)}), not a mix")
            return super().initial_state(values, where)
        tr = trim()
        xp = dict(zip(STATE_NAMES, tr.x_paper))
        xp.update({k: float(v) for k, v in values.items()})
        if not xp["airspeed"] > 0:  # the paper's model divides by V; V <= 0 is not flight
            raise ConfigError(f"{where}: key 'initial_state.airspeed' = {xp['airspeed']!r}; allowed: > 0 [m/s]")
        theta, alpha = xp["pitch"] / DEG, xp["alpha"] / DEG
        gam = theta - alpha
        x = np.array([0.0, 0.0, theta, xp["airspeed"] * math.cos(gam), xp["airspeed"] * math.sin(gam),
                      xp["pitch_rate"] / DEG, tr.elevator * DEG])
        return self._state_vector(x, where)

    def set_disturbance_inputs(self, values) -> None:
        """A scenario's gust: ``values`` = (wind_x, wind_z) [m/s], see :meth:`set_wind`."""
        self.set_wind(values[0], values[1])

    def disturbances(self) -> dict[str, float]:
        self._dist["wind_x"] = self._userdata.item(0)
        self._dist["wind_z"] = self._userdata.item(1)
        return self._dist

    def _air(self):
        """(V, gamma, alpha, q) from the state and the wind, radians."""
        vx = self._qvel.item(self._dx) - self._userdata.item(0)
        vz = self._qvel.item(self._dz) - self._userdata.item(1)
        V = math.sqrt(vx * vx + vz * vz)
        gam = math.atan2(vz, vx)
        return V, gam, self._qpos.item(self._qp) - gam, self._qvel.item(self._dp)

    def kernel_index(self) -> np.ndarray:
        return np.array([self._dx, self._dz, self._dp, self._qp, self._ae, 6 * self._body], dtype=np.int64)

    @classmethod
    def rows(cls, plants, physics):
        return UavRows(plants, physics)

    def outputs(self, out: np.ndarray) -> None:
        V, _, a, q = self._air()
        out[0] = V
        out[1] = a * DEG
        out[2] = q * DEG
        out[3] = self._qpos.item(self._qp) * DEG

    def _outputs_after_forward(self, yout: np.ndarray) -> None:
        if yout.shape[0] == len(self.output_names):
            self.outputs(yout)

    def paper_derivative(self, xp, deflection_deg: float, thrust: float) -> np.ndarray:
        """(V', alpha', q', theta') in paper units from MuJoCo's qacc at paper state ``xp``.

        The elevator is set to ``deflection_deg`` directly (servo bypassed);
        no wind. Restores nothing: callers save/restore the state.
        """
        V, a, q, th = xp[0], xp[1] / DEG, xp[2] / DEG, xp[3] / DEG
        d = self.data
        gam = th - a
        d.qpos[self._qp] = th
        d.qvel[self._dx], d.qvel[self._dz], d.qvel[self._dp] = V * math.cos(gam), V * math.sin(gam), q
        d.act[self._ae] = deflection_deg
        d.ctrl[self._ctrl_idx] = (thrust, deflection_deg)
        self._userdata[:2] = 0.0
        self.custom_physics()
        mujoco.mj_forward(self.model, d)
        vx, vz = d.qvel[self._dx], d.qvel[self._dz]
        ax, az = d.qacc[self._dx], d.qacc[self._dz]
        Vd = (vx * ax + vz * az) / V
        gd = (vx * az - vz * ax) / (V * V)
        qd = d.qacc[self._dp]
        return np.array([Vd, (q - gd) * DEG, qd * DEG, q * DEG])

    def linearize_paper(self, tr: Trim | None = None, eps: float = 1e-5):
        """(A, B) of the MJCF in the paper's (V, alpha, q, theta; T, delta_e) units at ``tr``.

        Central differences of :meth:`paper_derivative` with the servo state
        held at the deflection (B's delta_e column is the surface, not the
        servo command). The simulation state is restored.
        """
        tr = trim() if tr is None else tr
        m, d = self.model, self.data
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        saved = np.zeros(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, saved, spec)
        x, u = tr.x_paper, tr.u_paper
        A, B = np.zeros((4, 4)), np.zeros((4, 2))
        try:
            for i in range(4):
                e = np.zeros(4)
                e[i] = eps * max(1.0, abs(x[i]))
                A[:, i] = (self.paper_derivative(x + e, u[1], u[0])
                           - self.paper_derivative(x - e, u[1], u[0])) / (2 * e[i])
            for j in range(2):
                e = np.zeros(2)
                e[j] = eps * max(1.0, abs(u[j]))
                up, um = u + e, u - e
                B[:, j] = (self.paper_derivative(x, up[1], up[0])
                           - self.paper_derivative(x, um[1], um[0])) / (2 * e[j])
        finally:
            mujoco.mj_setState(m, d, saved, spec)
            mujoco.mj_forward(m, d)
            self._sensors_stale = False
        return A, B

    def identified_design_model(self, kind: str, **params) -> DesignModel:
        """Seed 003's (26) with A and B1 from :meth:`linearize_paper` at the trim (kind
        "seed003", ``model`` 1 or 2); B2, C and the exosystem W, V stay the paper's (no
        physics behind them to identify)."""
        return identified(kind, params, *self.linearize_paper())


def _nominal_coefficients(p, x_op, u_op) -> tuple:
    k = float(p["elevator_gain"])
    # the last entry caches the n-step RK4 matrices of _nominal_stepper, keyed by (h, n)
    return (tuple(PAPER_A.reshape(-1)), tuple(k * PAPER_B1[:, 0]), tuple(PAPER_B2[:, 0]),
            tuple(x_op), float(u_op[1]), {})


def _nominal_rhs(x, u, c):
    """Eq. (26) about the trim: x' = A (x - x*) + B1 (delta_e - delta_e*) + B2 d (thrust held)."""
    A, b1, b2, xo, deo, _ = c
    dx0, dx1, dx2, dx3 = x[0] - xo[0], x[1] - xo[1], x[2] - xo[2], x[3] - xo[3]
    du = u[1] - deo
    d = u[2]
    return [
        A[0] * dx0 + A[1] * dx1 + A[2] * dx2 + A[3] * dx3 + b1[0] * du + b2[0] * d,
        A[4] * dx0 + A[5] * dx1 + A[6] * dx2 + A[7] * dx3 + b1[1] * du + b2[1] * d,
        A[8] * dx0 + A[9] * dx1 + A[10] * dx2 + A[11] * dx3 + b1[2] * du + b2[2] * d,
        A[12] * dx0 + A[13] * dx1 + A[14] * dx2 + A[15] * dx3 + b1[3] * du + b2[3] * d,
    ]


def _nominal_stepper(x, u, c, h, n):
    r"""``n`` classic RK4 steps of the affine (26) in closed form.

    For :math:`\dot e = A e + b` (e = x - x*, b held) one RK4 step is exactly
    :math:`e^+ = M e + N b` with :math:`M = \sum_{k=0}^{4} (hA)^k / k!`,
    :math:`N = h \sum_{k=0}^{3} (hA)^k / (k+1)!`; n steps give
    :math:`M^n e + (\sum_{k<n} M^k) N b`, cached per (h, n). Agrees with the
    generic RK4 to rounding (tests).
    """
    A, b1, b2, xo, deo, cache = c
    key = (h, n)
    mats = cache.get(key)
    if mats is None:
        hA = h * np.array(A).reshape(4, 4)
        eye = np.eye(4)
        hA2 = hA @ hA
        hA3 = hA2 @ hA
        M = eye + hA + hA2 / 2 + hA3 / 6 + hA3 @ hA / 24
        N = h * (eye + hA / 2 + hA2 / 6 + hA3 / 24)
        Mn, S = eye.copy(), np.zeros((4, 4))
        for _ in range(n):
            S += Mn
            Mn = Mn @ M
        mats = cache[key] = (Mn, S @ N)
    Mn, G = mats
    du, d = u[1] - deo, u[2]
    e = np.array([x[0] - xo[0], x[1] - xo[1], x[2] - xo[2], x[3] - xo[3]])
    b = np.array([b1[0] * du + b2[0] * d, b1[1] * du + b2[1] * d,
                  b1[2] * du + b2[2] * d, b1[3] * du + b2[3] * d])
    e = Mn @ e + G @ b
    return [float(e[0]) + xo[0], float(e[1]) + xo[1], float(e[2]) + xo[2], float(e[3]) + xo[3]]


NOMINAL_PARAMETERS = {"elevator_gain": 1.0}  # scales B1 (loss of elevator effectiveness)


@register_plant("uav_longitudinal")
class UavLongitudinalNominal(NominalPlant):
    r"""The paper's linear model (26) as an ODE about the trim of eq. (25).

    .. math::

        \dot x = A (x - x^*) + B_1 (\delta_e - \delta_e^*) + B_2 d

    with the recovered A, B1, B2 (:func:`design_model`), x in the paper's
    units (V m/s, alpha deg, q deg/s, theta deg), absolute values so that a
    scenario reads the same outputs as on the MuJoCo plant. Inputs:
    ``thrust`` [N] (no column: the paper's model has one input, thrust stays
    at trim), ``elevator`` [deg]; disturbance input ``d`` (of (26), column
    B2), driven by a scenario's ``[[disturbances]]`` exosystem (4). An
    actuator fault on ``elevator`` is the paper's B1 F. Output: the full
    state (the printed C = [1 0 0 0] is ``design_model().C``).
    """

    units = UNITS
    mismatch_knobs = {
        "elevator_effectiveness": Knob("the elevator column B1 of (26)", "x", "scale",
                                       (("nominal", "elevator_gain", "value", None),)),
    }

    def identified_design_model(self, kind: str, **params) -> DesignModel:
        """As the MuJoCo plant's, from this ODE's linearization (which is (26) itself)."""
        lin = self.linearize(u0=self.u_operating_point)
        return identified(kind, params, lin.A, lin.B[:, [lin.input_names.index(n) for n in INPUT_NAMES]])

    def __init__(self, physics_dt: float | None = None):
        tr = trim()
        x_op, u_op = tr.x_paper, tr.u_paper
        super().__init__(
            rhs=_nominal_rhs,
            coefficients=lambda p: _nominal_coefficients(p, x_op, u_op),
            parameters=NOMINAL_PARAMETERS,
            state_names=STATE_NAMES,
            input_names=INPUT_NAMES,
            disturbance_inputs=(DISTURBANCE_INPUT,),
            output_names=OUTPUT_NAMES,
            C=np.eye(4),
            x_operating_point=x_op,
            physics_dt=PHYSICS_DT if physics_dt is None else physics_dt,
            stepper=_nominal_stepper,
        )
        self.u_operating_point = np.array(u_op)


@physics_kernel
def uav_outputs(qpos, qvel, userdata, ix, out):
    """``outputs()`` of every run into out (N, 4): airspeed, alpha, q, pitch [m/s, deg] from the
    state and the wind (the float operations of ``_air``)."""
    for i in range(qpos.shape[0]):
        vx = qvel[i, ix[I_DX]] - userdata[i, 0]
        vz = qvel[i, ix[I_DZ]] - userdata[i, 1]
        V = math.sqrt(vx * vx + vz * vz)
        gam = math.atan2(vz, vx)
        out[i, 0] = V
        out[i, 1] = (qpos[i, ix[I_QP]] - gam) * DEG
        out[i, 2] = qvel[i, ix[I_DP]] * DEG
        out[i, 3] = qpos[i, ix[I_QP]] * DEG


class UavRows:
    """The UAV's batched I/O: outputs from the state rows (no forward dynamics needed), the
    wind as disturbance inputs and disturbances."""

    def __init__(self, plants, physics):
        self.physics, self.index = physics, plants[0].kernel_index()

    def reset(self) -> None:
        pass

    def outputs(self, alive, out: np.ndarray) -> None:
        ph = self.physics
        uav_outputs(ph.qpos, ph.qvel, ph.userdata, self.index, out)

    def disturbances(self, out: np.ndarray) -> None:
        out[:, :2] = self.physics.userdata[:, :2]

    def set_disturbance_inputs(self, inputs: np.ndarray) -> None:
        self.physics.userdata[:, :2] = inputs[:, :2]
