r"""Pump-controlled hydraulic cylinder, the "mini motion package" EHA (seed 000_8930b98878fd397e.txt).

Seed 000 (Van Nguyen, Tran, Nguyen, Electronics 2021, 10, 2774), section 2,
eqs. (1)-(9) and Table 1: the physical parameters, derived in
``models/hydraulic_slider/README.md``, the MuJoCo plant (mechanics + chamber pressures
(6)-(7) + valves) and the **nominal plant** (the design model (9) of
:mod:`mjfault.design_models.hydraulic_slider`, what the observers know, as an ODE).

Units are SI everywhere: position [m], velocity [m/s], pressure [Pa], pump speed
[rad/s]. The paper's reference (87) ``y_r = 1.5 sin(0.975 t) + 1.5`` and its
fault profiles (88)-(89) are in centimetres: multiply by ``PAPER_LENGTH_UNIT``.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from mjfault.design_models.hydraulic_slider import (LOAD_PRESSURE, M_P, OUTPUT_NAMES, PAPER_PHI, PAPER_THETA,
                                                    STATE_NAMES, design_model)
from mjfault.errors import ConfigError
from mjfault.mismatch import Knob
from mjfault.models import model_path

from .base import MujocoPlant, MujocoRows, register_plant
from .kernels import KernelParam, physics_kernel
from .mjc import advance_rows, no_forces
from .nominal import NominalPlant

# --- physical parameters (see models/hydraulic_slider/README.md) ---------------------------
S1 = 0.0013  # head-side piston area A_h [m^2] (Table 1)
S2 = 9.4e-4  # rod-side annulus area A_r [m^2] (Table 1)
V01 = 2.09e-4  # head-chamber volume at x = 0, V_ch [m^3] (Table 1)
V02 = 4.0065e-5  # rod-chamber volume at x = 0, V_cr [m^3] (Table 1)
BETA = 2.9e8  # effective bulk modulus [Pa] (Table 1)
D_P = 3.5e-6  # pump displacement [m^3/rev] (Table 1, "m^3"); flow = D_P / (2 pi) * w
# From the printed matrices, not Table 1 (README "Which numbers"):
PISTON_MASS = 2.0  # [kg], our split of the design model's Mp = 7 kg
LOAD_MASS = M_P - PISTON_MASS  # [kg]
K_SP = 3882.0  # spring [N/m]: 554.57 * 7 = 3881.99 (Table 1 prints 2383 "Nm")
B_V = 10250.0  # viscous damping [N s/m]: 1464.2857 * 7 = 10250.0 (not in Table 1)
# Not in the paper (our choices, README):
COULOMB_FRICTION = 15.0  # N_c of eq. (3) [N]
STRIBECK_FRICTION = 10.0  # N_s of eq. (3) [N]; breakaway N_c + N_s = 25 N = MJCF frictionloss
STRIBECK_VELOCITY = 0.005  # v_s of eq. (3) [m/s]
LEAKAGE = 2e-13  # internal leakage Q_i = C_i (p1 - p2) [m^3/(s Pa)]
ACCUMULATOR_PRESSURE = 5e6  # precharge [Pa]
RELIEF_PRESSURE = 2e7  # relief valves (ideal: actrange of the chambers) [Pa]
CHECK_VALVE_CONDUCTANCE = 1e-10  # pilot-operated check valves, fully open [m^3/(s Pa)]
PILOT_PRESSURE = 1e6  # a POCV is piloted open when the other chamber exceeds it by this [Pa]
VALVE_BAND = 2e5  # opening band of the check valves [Pa]
PUMP_SPEED_MAX = math.pi * 100.0  # 3000 rpm [rad/s]
STROKE = 0.035  # end stops at +-35 mm [m]
MIN_VOLUME = 1e-6  # floor of a chamber volume in the pressure update [m^3]
# Servo drive in pressure mode: PI on the load pressure, crossover ~300 rad/s with the
# rod chamber working (README "Servo drive").
DRIVE_KP = 1.0e-4  # [rad/s per Pa]
DRIVE_KI = 2.0e-3  # [rad/s^2 per Pa] (zero at 20 rad/s)

PHYSICS_DT = 1e-4  # the MJCF's <option timestep>; the nominal plant's default step
PAPER_LENGTH_UNIT = 0.01  # metres per unit of the paper's y_r (87) and f_p, f_v (89): cm
P1_OP = ACCUMULATOR_PRESSURE
P2_OP = ACCUMULATOR_PRESSURE * S1 / S2  # S1 p1 - S2 p2 = 0 at the operating point

UNITS = {"position": "m", "velocity": "m/s", "p1": "Pa", "p2": "Pa", "load_pressure": "Pa", "pump": "rad/s",
         "friction_force": "N", "leakage_flow": "m^3/s"}  # (the last two: disturbances())
FAULT_INPUT = "fault_input"


def friction_force(v: float, coulomb: float, stribeck: float, v_s: float) -> float:
    r"""Eq. (3) without its viscous term (Bv covers it), symmetric in the direction.

    .. math::

        N_{frc} = \operatorname{sign}(\dot\chi) \left[ N_c + N_s e^{-|\dot\chi| / v_s} \right]

    The extracted eq. (3) prints ``exp(-(v / v_s))``, which grows without bound
    for v < 0; the magnitude |v| is meant. ``sign(0) = 0`` here; at rest the
    MuJoCo plant's frictionloss holds any force up to N_c + N_s.
    """
    if v == 0.0:
        return 0.0
    return math.copysign(coulomb + stribeck * math.exp(-abs(v) / v_s), v)


# --- plants ----------------------------------------------------------------------------------
# the kernel's parameter row (HydraulicSliderMujoco's KernelParams) and model addresses
(P_S1, P_S2, P_WMIN, P_WMAX, P_LO1, P_HI1, P_LO2, P_HI2, P_H, P_QFLOW, P_PRESSURE_DRIVE, P_CONTINUOUS,
 P_PA, P_CI, P_BETA, P_NS, P_VS) = range(17)
I_DOF, I_A1, I_A2, I_C1, I_C2, I_PUMP, I_CMD = range(7)


@physics_kernel
def hydraulic_physics(qpos, qvel, act, ctrl, qfrc, xfrc, userdata, params, index):
    """Pump, drive, valves, leakage and pressures (6)-(7); Stribeck force of eq. (3), per run."""
    dof, a1, a2 = index[I_DOF], index[I_A1], index[I_A2]
    c1i, c2i, pump, cmdi = index[I_C1], index[I_C2], index[I_PUMP], index[I_CMD]
    for i in range(qpos.shape[0]):
        p = params[i]
        x, v = qpos[i, dof], qvel[i, dof]
        p1, p2 = act[i, a1], act[i, a2]
        s1, s2, wmin, wmax, h = p[P_S1], p[P_S2], p[P_WMIN], p[P_WMAX], p[P_H]
        continuous = p[P_CONTINUOUS] != 0.0
        if p[P_PRESSURE_DRIVE] != 0.0:
            e = ctrl[i, cmdi] - (p1 - s2 / s1 * p2)
            integ = userdata[i, 0]
            if not continuous:
                integ += h * DRIVE_KI * e
                integ = wmax if integ > wmax else (wmin if integ < wmin else integ)
                userdata[i, 0] = integ
            w = DRIVE_KP * e + integ
            w = wmax if w > wmax else (wmin if w < wmin else w)
            ctrl[i, pump] = w
        else:
            w = ctrl[i, pump]
            w = wmax if w > wmax else (wmin if w < wmin else w)
        qp = p[P_QFLOW] * w
        pa, ci = p[P_PA], p[P_CI]
        # pilot-operated check valves: opening in [0, 1], check or pilot, whichever is larger
        o1 = pa - p1
        if p2 - p1 - PILOT_PRESSURE > o1:
            o1 = p2 - p1 - PILOT_PRESSURE
        o1 = o1 * (1.0 / VALVE_BAND)
        o2 = pa - p2
        if p1 - p2 - PILOT_PRESSURE > o2:
            o2 = p1 - p2 - PILOT_PRESSURE
        o2 = o2 * (1.0 / VALVE_BAND)
        g1 = 0.0 if o1 <= 0.0 else (CHECK_VALVE_CONDUCTANCE if o1 >= 1.0 else CHECK_VALVE_CONDUCTANCE * o1)
        g2 = 0.0 if o2 <= 0.0 else (CHECK_VALVE_CONDUCTANCE if o2 >= 1.0 else CHECK_VALVE_CONDUCTANCE * o2)
        v1, v2 = V01 + s1 * x, V02 - s2 * x
        c1 = p[P_BETA] / (v1 if v1 > MIN_VOLUME else MIN_VOLUME)
        c2 = p[P_BETA] / (v2 if v2 > MIN_VOLUME else MIN_VOLUME)
        if continuous:  # eq. (6)-(7) as rates for linearize(): act' = ctrl
            ctrl[i, c1i] = c1 * (qp - s1 * v - ci * (p1 - p2) + g1 * (pa - p1))
            ctrl[i, c2i] = c2 * (-qp + s2 * v + ci * (p1 - p2) + g2 * (pa - p2))
        else:  # one step, each chamber implicit in its own pressure, then the relief/cavitation clamp
            hc1, hc2 = h * c1, h * c2
            n1 = (p1 + hc1 * (qp - s1 * v + ci * p2 + g1 * pa)) / (1.0 + hc1 * (ci + g1))
            n2 = (p2 + hc2 * (-qp + s2 * v + ci * p1 + g2 * pa)) / (1.0 + hc2 * (ci + g2))
            lo, hi = p[P_LO1], p[P_HI1]
            act[i, a1] = lo if n1 < lo else (hi if n1 > hi else n1)
            lo, hi = p[P_LO2], p[P_HI2]
            act[i, a2] = lo if n2 < lo else (hi if n2 > hi else n2)
        # Stribeck part of eq. (3): frictionloss is the breakaway N_c + N_s; at speed the
        # friction drops to N_c + N_s exp(-|v|/v_s), i.e. add N_s (1 - exp(-|v|/v_s)) along v.
        ns = p[P_NS]
        if v == 0.0 or ns == 0.0:
            qfrc[i, dof] = 0.0
        elif v > 0.0:
            qfrc[i, dof] = ns * (1.0 - math.exp(-v / p[P_VS]))
        else:
            qfrc[i, dof] = -ns * (1.0 - math.exp(v / p[P_VS]))

HYDRAULIC_TARGET = "circuit"
# element "hydraulic", target "circuit": field -> (attribute names, unit, lower bound)
HYDRAULIC_FIELDS = {
    "leakage": (("_ci",), "m^3/(s Pa)", 0.0),
    "friction": (("_nc", "_ns"), "N (Coulomb N_c, Stribeck N_s)", 0.0),
    "stribeck_velocity": (("_vs",), "m/s", None),
    "bulk_modulus": (("_beta",), "Pa", None),
    "displacement": (("_dp",), "m^3/rev", 0.0),
    "accumulator_pressure": (("_pa",), "Pa", 0.0),
}
DRIVES = ("pressure", "speed")


@physics_kernel
def hydraulic_advance(fns, ms, ds, fields, sizes, warnings, params, index, states, spec, runs, nsteps, batch, moved,
                         forward, qacc_at, sensordata_at, qacc, sensordata):
    """A period of ``hydraulic_physics`` then ``mj_step`` for some runs in one call (mjfault.plants.mjc)."""
    advance_rows(hydraulic_physics, no_forces, fns, ms, ds, fields, sizes, warnings, params, index, states, spec, runs,
                 nsteps, batch, moved, forward, qacc_at, sensordata_at, qacc, sensordata)


@register_plant("hydraulic_slider")
class HydraulicSliderMujoco(MujocoPlant):
    r"""The MJCF ``models/hydraulic_slider/hydraulic_slider.xml`` as the true plant.

    Mechanics in MuJoCo (eq. 1-2 and the static part of eq. 3 as
    ``frictionloss``); chamber pressures (6)-(7) in the physics kernel,
    once per physics step, *before* MuJoCo computes the piston force from
    them (symplectic order):

    .. math::

        p_1^+ &= \frac{p_1 + h c_1 (q_p - S_1 \dot\chi + C_i p_2 + G s_1 p_a)}
                      {1 + h c_1 (C_i + G s_1)}, \quad c_1 = \frac{\beta}{V_{01} + S_1 \chi} \\
        p_2^+ &= \frac{p_2 + h c_2 (-q_p + S_2 \dot\chi + C_i p_1 + G s_2 p_a)}
                      {1 + h c_2 (C_i + G s_2)}, \quad c_2 = \frac{\beta}{V_{02} - S_2 \chi}

    i.e. eq. (6)-(7) with ``Q_13i = Q_1v - Q_3v - Q_i`` and ``Q_24i = Q_2v -
    Q_4v + Q_i``: pump flow ``q_p = D_p w / (2 pi)``, leakage ``Q_i = C_i (p_1 -
    p_2)``, pilot-operated check valves ``Q_kv = G s_k (p_a - p_k)`` to the
    accumulator (``s_k`` opens when ``p_k < p_a`` or when the other chamber
    exceeds ``p_k`` by the pilot pressure), each chamber implicit in its own
    pressure (stiff-stable for the valve and leakage terms), then clamped to
    ``[0, p_relief]`` (ideal relief valves Q_3v, Q_4v and cavitation floor).

    ``drive="pressure"`` (default): the input is ``load_pressure``, the
    paper's u [Pa]; the servo drive turns it into the pump speed with a PI
    loop on the measured load pressure (its integral in ``userdata[0]``).
    ``drive="speed"``: the input is ``pump``, the pump speed w [rad/s].
    Outputs: ``position``, ``velocity`` (measured), ``p1``, ``p2`` [Pa] (logging).
    """

    units = UNITS
    mismatch_knobs = {
        "load_mass": Knob("the load's mass M_L", "x", "scale", (("body", "load", "mass", None),)),
        "coulomb_friction": Knob("the Coulomb friction N_c (the Stribeck part N_s kept)", "N", "set",
                                 (("hydraulic", HYDRAULIC_TARGET, "friction", 0),), inclusive=True),
        "stribeck_friction": Knob("the Stribeck part N_s of the friction (N_c kept)", "N", "set",
                                  (("hydraulic", HYDRAULIC_TARGET, "friction", 1),), inclusive=True),
        "viscous_damping": Knob("the viscous damping B_v", "x", "scale", (("dof", "piston", "damping", None),),
                                inclusive=True),
        "leakage": Knob("the internal leakage C_i", "x", "scale",
                        (("hydraulic", HYDRAULIC_TARGET, "leakage", None),), inclusive=True),
        "bulk_modulus": Knob("the oil's bulk modulus beta_e", "x", "scale",
                             (("hydraulic", HYDRAULIC_TARGET, "bulk_modulus", None),)),
    }
    physics_kernel = staticmethod(hydraulic_physics)
    physics_advance = staticmethod(hydraulic_advance)
    kernel_param_count = 17
    _s1, _s2, _wmin, _wmax, _lo1, _hi1, _lo2, _hi2, _h, _qflow = (KernelParam(i) for i in (
        P_S1, P_S2, P_WMIN, P_WMAX, P_LO1, P_HI1, P_LO2, P_HI2, P_H, P_QFLOW))
    _pressure_drive, _continuous = KernelParam(P_PRESSURE_DRIVE), KernelParam(P_CONTINUOUS)
    _pa, _ci, _beta, _ns, _vs = (KernelParam(i) for i in (P_PA, P_CI, P_BETA, P_NS, P_VS))
    parameter_elements = (*MujocoPlant.parameter_elements, "hydraulic")
    linearization_excludes = ("friction (frictionloss and the Stribeck term, non-smooth at rest: the "
                              "constraint solver holds a perturbed piston), and the chamber pressures "
                              "enter as the continuous rates (6)-(7), not the semi-implicit step")

    state_spec = (
        ("position", "qpos", "piston"),
        ("velocity", "qvel", "piston"),
        ("p1", "act", "chamber1"),
        ("p2", "act", "chamber2"),
    )
    output_names = ("position", "velocity", "p1", "p2")

    def __init__(self, physics_dt: float | None = None, drive: str = "pressure", xml_path=None):
        where = type(self).__name__
        if drive not in DRIVES:
            raise ConfigError(f"{where}: drive = {drive!r}; allowed: 'pressure' (input load_pressure, "
                              "the paper's u in Pa), 'speed' (input pump, rad/s)")
        self.drive = drive
        self.input_names = (LOAD_PRESSURE,) if drive == "pressure" else ("pump",)
        # custom-physics constants (Python floats; the hot path reads attributes only)
        self._ci, self._nc, self._ns, self._vs = LEAKAGE, COULOMB_FRICTION, STRIBECK_FRICTION, STRIBECK_VELOCITY
        self._beta, self._dp, self._pa = BETA, D_P, ACCUMULATOR_PRESSURE
        self._continuous = False  # True inside linearize(): write rates, do not step
        super().__init__(model_path("hydraulic_slider") if xml_path is None else xml_path, physics_dt)
        m = self.model
        jid = self._id(mujoco.mjtObj.mjOBJ_JOINT, "piston", where)
        self._dof = int(m.jnt_dofadr[jid])
        self._a1 = int(m.actuator_actadr[self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, "chamber1", where)])
        self._a2 = int(m.actuator_actadr[self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, "chamber2", where)])
        self._c1 = self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, "chamber1", where)
        self._c2 = self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, "chamber2", where)
        self._pump = self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, "pump", where)
        self._cmd = self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, LOAD_PRESSURE, where)
        self._frictionloss = m.dof_frictionloss
        self._qfrc_applied = self.data.qfrc_applied
        self._userdata = self.data.userdata
        self._dist = {"friction_force": 0.0, "leakage_flow": 0.0}
        self._check_friction_split(where)
        self._refresh()

    def _check_friction_split(self, where: str) -> None:
        fl = float(self._frictionloss[self._dof])
        if fl < self._ns:
            raise ConfigError(f"{where}: joint 'piston' frictionloss {fl} < Stribeck friction {self._ns}; "
                              "frictionloss is the breakaway force N_c + N_s")
        self._nc = fl - self._ns

    def reset(self, x0=None) -> None:
        super().reset(x0)
        self.data.userdata[:] = 0.0
        self.data.qfrc_applied[:] = 0.0

    # -- physics -------------------------------------------------------------------------------
    def _refresh(self) -> None:
        """Cache the model numbers the physics kernel reads (its parameter row).

        Called at construction and after every ``set_parameter``; a change made
        directly to ``self.model`` needs ``_refresh()`` too.
        """
        m = self.model
        self._s1, self._s2 = float(m.actuator_gear[self._c1, 0]), -float(m.actuator_gear[self._c2, 0])
        self._wmin, self._wmax = (float(v) for v in m.actuator_ctrlrange[self._pump])
        self._lo1, self._hi1 = (float(v) for v in m.actuator_actrange[self._c1])
        self._lo2, self._hi2 = (float(v) for v in m.actuator_actrange[self._c2])
        self._h = float(m.opt.timestep)
        self._qflow = self._dp / (2.0 * math.pi)  # pump flow per rad/s [m^3/rad]
        self._pressure_drive = self.drive == "pressure"

    def kernel_index(self) -> np.ndarray:
        return np.array([self._dof, self._a1, self._a2, self._c1, self._c2, self._pump, self._cmd],
                        dtype=np.int64)

    @classmethod
    def rows(cls, plants, physics):
        return HydraulicRows(plants, physics)

    def disturbances(self) -> dict[str, float]:
        """True friction force N_frc of eq. (3) [N] and leakage flow Q_i [m^3/s] now."""
        v = float(self._qvel[self._dof])
        self._dist["friction_force"] = friction_force(v, self._nc, self._ns, self._vs)
        self._dist["leakage_flow"] = self._ci * float(self._act[self._a1] - self._act[self._a2])
        return self._dist

    def linearize(self, x0=None, u0=None, eps: float = 1e-6):
        """Continuous (A, B, C, D) of eq. (1), (2), (6), (7) at (x0, u0), by central differences.

        Friction (frictionloss and the Stribeck term) is switched off while
        differentiating: it is non-smooth at rest and the constraint solver
        would hold the perturbed piston. The pressure rows are the continuous
        rates (6)-(7) (``act' = ctrl`` of the chamber actuators), not the
        semi-implicit step. With ``drive="pressure"`` the drive's integral
        (``userdata[0]``) is held, not a state: B is then the proportional path only.
        """
        m = self.model
        saved = (m.dof_frictionloss.copy(), self._ns, self._data_ctrl_chambers())
        m.dof_frictionloss[:] = 0.0
        self._ns, self._continuous = 0.0, True
        try:
            return super().linearize(x0, u0, eps)
        finally:
            m.dof_frictionloss[:] = saved[0]
            self._ns, self._continuous = saved[1], False
            self.data.ctrl[self._c1], self.data.ctrl[self._c2] = saved[2]

    def _data_ctrl_chambers(self):
        return float(self.data.ctrl[self._c1]), float(self.data.ctrl[self._c2])

    # -- parameters ----------------------------------------------------------------------------
    def get_parameter(self, element: str, target: str | None, field: str) -> np.ndarray:
        """Model fields (base class), or element ``"hydraulic"``, target ``"circuit"``.

        Hydraulic fields: leakage C_i, friction (N_c, N_s), stribeck_velocity,
        bulk_modulus, displacement D_p, accumulator_pressure.
        """
        if element != "hydraulic":
            return super().get_parameter(element, target, field)
        attrs = self._hydraulic_slot(target, field)[0]
        return np.array([getattr(self, a) for a in attrs], dtype=float)

    def check_parameter(self, element: str, target: str | None, field: str, value) -> None:
        if element != "hydraulic":
            return super().check_parameter(element, target, field, value)
        self._checked_hydraulic(target, field, value)

    def set_parameter(self, element: str, target: str | None, field: str, value) -> None:
        if element != "hydraulic":
            before = super().get_parameter(element, target, field)
            super().set_parameter(element, target, field, value)
            if element == "dof" and field == "frictionloss":
                try:
                    self._check_friction_split(type(self).__name__)
                except ConfigError:
                    super().set_parameter(element, target, field, before)  # leave the model as it was
                    raise
            self._refresh()
            return
        attrs, new = self._checked_hydraulic(target, field, value)
        for a, val in zip(attrs, new.tolist()):
            setattr(self, a, val)
        if field == "friction":  # frictionloss is the breakaway N_c + N_s
            self.model.dof_frictionloss[self._dof] = self._nc + self._ns
        self._refresh()
        self._sensors_stale = True

    def _checked_hydraulic(self, target, field, value):
        """(attribute names, new values) of a hydraulic parameter, or ConfigError."""
        attrs, unit, lower = self._hydraulic_slot(target, field)
        here = f"{type(self).__name__}: parameter element='hydraulic' target={target!r} field={field!r}"
        try:
            new = np.array(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ConfigError(f"{here}: value {value!r} is not numeric") from None
        if new.size != len(attrs) or not np.all(np.isfinite(new)):
            raise ConfigError(f"{here}: value {new.tolist()}; allowed: {len(attrs)} finite number(s) [{unit}]")
        if (lower is not None and np.any(new < lower)) or (lower is None and np.any(new <= 0)):
            bound = f">= {lower}" if lower is not None else "> 0"
            raise ConfigError(f"{here}: value {new.tolist()}; allowed: {bound} [{unit}]")
        return attrs, new

    def _hydraulic_slot(self, target, field):
        here = f"{type(self).__name__}: parameter element='hydraulic' target={target!r} field={field!r}"
        if target != HYDRAULIC_TARGET:
            raise ConfigError(f"{here}: target must be {HYDRAULIC_TARGET!r} (the hydraulic circuit)")
        if field not in HYDRAULIC_FIELDS:
            raise ConfigError(f"{here}: unknown field; allowed: {', '.join(HYDRAULIC_FIELDS)}")
        return HYDRAULIC_FIELDS[field]


# --- nominal plant -----------------------------------------------------------------------------
NOMINAL_PARAMETERS = {
    "piston_mass": PISTON_MASS,
    "load_mass": LOAD_MASS,
    "stiffness": K_SP,
    "damping": B_V,
    "coulomb_friction": 0.0,
    "stribeck_friction": 0.0,
    "stribeck_velocity": STRIBECK_VELOCITY,
}
NOMINAL_ALIASES = {
    ("body", "piston", "mass"): "piston_mass",
    ("body", "load", "mass"): "load_mass",
    ("joint", "piston", "stiffness"): "stiffness",
    ("dof", "piston", "damping"): "damping",
}
FRICTION_REGULARIZATION = 1e-4  # [m/s]: sign(v) ~ tanh(v / 1e-4) in the nominal ODE


def _nominal_coefficients(p, F) -> tuple:
    """The printed Phi, Theta scaled by the parameters' ratios to their MJCF values.

    At the default parameters this is exactly the printed Phi and Theta.
    """
    mass = p["piston_mass"] + p["load_mass"]
    if mass <= 0:
        raise ConfigError(f"HydraulicSliderNominal: mass {mass} kg; allowed: > 0")
    for name in ("stiffness", "damping", "coulomb_friction", "stribeck_friction"):
        if p[name] < 0:
            raise ConfigError(f"HydraulicSliderNominal: {name} = {p[name]}; allowed: >= 0")
    if p["stribeck_velocity"] <= 0:
        raise ConfigError(f"HydraulicSliderNominal: stribeck_velocity = {p['stribeck_velocity']}; allowed: > 0")
    r = M_P / mass
    return (
        PAPER_PHI[1, 0] * p["stiffness"] / K_SP * r,
        PAPER_PHI[1, 1] * p["damping"] / B_V * r,
        PAPER_THETA[1, 0] * r,
        p["coulomb_friction"] / mass,
        p["stribeck_friction"] / mass,
        p["stribeck_velocity"],
        float(F[0, 0]),
        float(F[1, 0]),
    )


def _nominal_rhs(x, u, c):
    """Eq. (9): chi' = Phi chi + Theta u + f(chi) + F fa, scalar floats."""
    a21, a22, th, nc, ns, vs, f1, f2 = c
    x1, x2 = x
    pl, fa = u
    fr = 0.0
    if nc or ns:
        fr = (nc + ns * math.exp(-abs(x2) / vs)) * math.tanh(x2 / FRICTION_REGULARIZATION)
    return (x2 + f1 * fa, a21 * x1 + a22 * x2 + th * pl - fr + f2 * fa)


def _nominal_stepper(x, u, c, h, n):
    """``n`` classic RK4 steps of the frictionless (9), unrolled; generic RK4 with friction."""
    a21, a22, th, nc, ns, vs, f1, f2 = c
    if nc or ns:
        return None
    x1, x2 = x
    pl, fa = u
    c1, c2 = f1 * fa, th * pl + f2 * fa
    h2, h6 = 0.5 * h, h / 6.0
    for _ in range(n):
        p1 = x2 + c1
        q1 = a21 * x1 + a22 * x2 + c2
        y1, y2 = x1 + h2 * p1, x2 + h2 * q1
        p2 = y2 + c1
        q2 = a21 * y1 + a22 * y2 + c2
        y1, y2 = x1 + h2 * p2, x2 + h2 * q2
        p3 = y2 + c1
        q3 = a21 * y1 + a22 * y2 + c2
        y1, y2 = x1 + h * p3, x2 + h * q3
        p4 = y2 + c1
        q4 = a21 * y1 + a22 * y2 + c2
        x1 += h6 * (p1 + 2.0 * (p2 + p3) + p4)
        x2 += h6 * (q1 + 2.0 * (q2 + q3) + q4)
    return [x1, x2]


@register_plant("hydraulic_slider")
class HydraulicSliderNominal(NominalPlant):
    r"""The paper's linear model (9) as an ODE, as the paper simulated it.

    .. math::

        \dot\chi = \Phi \chi + \Theta u + f(\chi) + F f_a

    with the printed Phi and Theta (section 6.1). Inputs: ``load_pressure``
    (u [Pa], the same name as the MuJoCo plant's default input) and
    ``fault_input``, a pseudo actuator whose column is F of
    ``design_model(fault_distribution)`` (the controller commands 0 on it; a
    bias fault on it is the paper's F f_a). Friction f(chi) of eq. (8) is off
    by default (``coulomb_friction = stribeck_friction = 0``: exactly (9));
    with it, sign(v) is regularised as tanh(v / 1e-4 m/s). RK4, no stroke or
    pressure limits (the paper has none).
    """

    units = UNITS
    mismatch_knobs = {
        "load_mass": Knob("M_L", "x", "scale", (("nominal", "load_mass", "value", None),)),
        "coulomb_friction": Knob("the Coulomb friction N_c of eq. (3) (0 in the paper's model)", "N", "set",
                                 (("nominal", "coulomb_friction", "value", None),), inclusive=True),
        "stribeck_friction": Knob("the Stribeck part N_s of eq. (3) (0 in the paper's model)", "N", "set",
                                  (("nominal", "stribeck_friction", "value", None),), inclusive=True),
        "viscous_damping": Knob("B_v", "x", "scale", (("nominal", "damping", "value", None),), inclusive=True),
    }

    def __init__(self, physics_dt: float | None = None, fault_distribution: str = "paper"):
        where = type(self).__name__
        if fault_distribution not in ("paper", "pressure"):
            raise ConfigError(f"{where}: fault_distribution = {fault_distribution!r}; allowed: "
                              "'paper' (F = printed Psi), 'pressure' (F = Theta, fa in Pa)")
        self.fault_distribution = fault_distribution
        model = design_model(fault_distribution)
        self.units = {**UNITS, FAULT_INPUT: model.fault_units}
        self.fault_inputs = (FAULT_INPUT,)
        self.F = model.F[:, 0].copy()
        F = model.F
        generic = self._generic_step

        def stepper(x, u, c, h, n):
            out = _nominal_stepper(x, u, c, h, n)
            return generic(x, u, n) if out is None else out

        super().__init__(
            rhs=_nominal_rhs,
            coefficients=lambda p: _nominal_coefficients(p, F),
            parameters=NOMINAL_PARAMETERS,
            state_names=STATE_NAMES,
            input_names=(LOAD_PRESSURE, FAULT_INPUT),
            output_names=OUTPUT_NAMES,
            C=model.Y,
            x_operating_point=(0.0, 0.0),
            physics_dt=PHYSICS_DT if physics_dt is None else physics_dt,
            stepper=stepper,
            aliases=NOMINAL_ALIASES,
        )
        self._dist = {"friction_force": 0.0}

    def _generic_step(self, x, u, n):
        return self.rk4(x, u, n)

    def disturbances(self) -> dict[str, float]:
        """The friction force of f(chi) [N] (0 unless friction parameters are set)."""
        p = self._params
        v = self._x[1]
        fr = 0.0
        if p["coulomb_friction"] or p["stribeck_friction"]:
            fr = ((p["coulomb_friction"] + p["stribeck_friction"] * math.exp(-abs(v) / p["stribeck_velocity"]))
                  * math.tanh(v / FRICTION_REGULARIZATION))
        self._dist["friction_force"] = fr
        return self._dist


@physics_kernel
def friction_forces(v, coulomb, stribeck, v_s, out):
    """:func:`friction_force` of every run i (v[i], ...) into out[i]."""
    for i in range(v.shape[0]):
        out[i] = 0.0 if v[i] == 0.0 else math.copysign(coulomb[i] + stribeck[i] * math.exp(-abs(v[i]) / v_s[i]),
                                                       v[i])


class HydraulicRows(MujocoRows):
    """The slider's batched I/O: sensor outputs, and the friction force and leakage flow of
    ``disturbances()`` for every run."""

    def __init__(self, plants, physics):
        super().__init__(plants, physics)
        p0 = plants[0]
        self.dof, self.a1, self.a2 = p0._dof, p0._a1, p0._a2
        self.nc, self.ns, self.vs, self.ci = (np.array([getattr(p, k) for p in plants]) for k in
                                              ("_nc", "_ns", "_vs", "_ci"))
        self.friction = np.zeros(len(plants))

    def disturbances(self, out: np.ndarray) -> None:
        ph = self.physics
        friction_forces(ph.qvel[:, self.dof], self.nc, self.ns, self.vs, self.friction)
        out[:, 0] = self.friction
        out[:, 1] = self.ci * (ph.act[:, self.a1] - ph.act[:, self.a2])
