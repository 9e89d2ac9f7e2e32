"""Single-link flexible-joint robot (seed 004_429384d5be43a514.txt, section 4).

The physical parameters and the paper's design model (eq. 28-29), which is all the
observers know, are :mod:`mjfault.design_models.flexible_link`'s; this module holds the link
friction S_L the design model leaves out (its perturbation xi), the MuJoCo plant and the
**nominal plant** (the design model as an ODE).

State order everywhere: ``theta_m, omega_m, theta_l, omega_l`` (paper's x1..x4).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from mjfault.design_models.flexible_link import (GRAVITY, J_L, J_M, K_SPRING, K_TAU, LINK_COM, LINK_MASS,
                                                 OUTPUT_NAMES, S_M, STATE_NAMES, UNITS, design_model)
from mjfault.errors import ConfigError
from mjfault.mismatch import Knob
from mjfault.models import model_path  # (models/ ships as mjfault.models)

from .base import MujocoPlant, MujocoRows, register_plant
from .nominal import NominalPlant

S_L = 0.02  # link viscous friction [N m s / rad]: not in the paper, our choice, unknown to the observer


def perturbation(omega_l: float, link_friction: float = S_L) -> float:
    """The paper's xi (eq. 28): the link friction the design model leaves out.

    Sign chosen so that Gamma = e4 (the printed Gamma2 = [0 0 1]^T).
    """
    return -link_friction / J_L * omega_l


# --- plants (true MuJoCo plant and nominal ODE plant) --------------------------------------
PHYSICS_DT = 1e-4  # the MJCF's <option timestep>; the nominal plant's default step
OPERATING_POINT = (0.0, 0.0, 0.0, 0.0)  # keyframe "operating_point": link hanging, at rest
PAPER_X0 = (3.0, 2.75, 0.75, 1.5)  # plant initial state of the paper's simulation (section 4)
FAULT_INPUT = "fault_input"


@register_plant("flexible_link")
class FlexibleLinkMujoco(MujocoPlant):
    """The MJCF ``models/flexible_link/flexible_link.xml`` as the true plant.

    It is eq. (27) with the link friction S_L that the design model (28)
    leaves out: MuJoCo = design model + Gamma xi, xi = -S_L/J_L omega_l.
    Its one input is the amplifier voltage; an actuator fault on it enters
    omega_m only (``design_model("motor")``).
    """

    units = UNITS
    mismatch_knobs = {
        "link_mass": Knob("the link's mass and inertia, shape kept (gravity torque and J_L)", "x",
                          "scale", (("body", "link", "mass", None), ("body", "link", "inertia", None))),
        "motor_inertia": Knob("the rotor's inertia J_M", "x", "scale",
                              (("body", "motor_rotor", "inertia", None),)),
        "joint_stiffness": Knob("the joint spring K", "x", "scale",
                                (("tendon", "joint_spring", "stiffness", None),)),
        "link_friction": Knob("the link's viscous friction S_L (what xi models)", "x", "scale",
                              (("dof", "link", "damping", None),), inclusive=True),
        "motor_friction": Knob("the motor's viscous friction S_M", "x", "scale",
                               (("dof", "motor", "damping", None),), inclusive=True),
    }

    state_spec = (
        ("theta_m", "qpos", "motor"),
        ("omega_m", "qvel", "motor"),
        ("theta_l", "qpos", "link"),
        ("omega_l", "qvel", "link"),
    )
    input_names = ("motor",)
    output_names = OUTPUT_NAMES

    def __init__(self, physics_dt: float | None = None, xml_path=None):
        super().__init__(model_path("flexible_link") if xml_path is None else xml_path, physics_dt)
        link = self._id(mujoco.mjtObj.mjOBJ_JOINT, "link", type(self).__name__)
        self._link_dof = int(self.model.jnt_dofadr[link])
        self._dof_damping = self.model.dof_damping
        self._dist = {"xi": 0.0}

    @classmethod
    def rows(cls, plants, physics):
        return FlexibleLinkRows(plants, physics)

    def disturbances(self) -> dict[str, float]:
        """{"xi": -S_L/J_L omega_l} with the link damping the model has now (eq. 28)."""
        d = self._link_dof
        self._dist["xi"] = perturbation(float(self._qvel[d]), float(self._dof_damping[d]))
        return self._dist


def _nominal_coefficients(p) -> tuple:
    """Eq. (28) folded into the scalars the RHS uses; E is appended by the plant."""
    jm, jl = p["motor_inertia"], p["link_inertia"]
    return (
        -p["stiffness"] / jm,  # a21 = -a23
        -p["motor_friction"] / jm,  # a22
        p["amplifier_gain"] / jm,  # b1 (the u column of B)
        p["stiffness"] / jl,  # a41 = -a43
        p["link_mass"] * p["gravity"] * p["link_com"] / jl,  # mgb/Jl (the sin column of B)
        -p["link_friction"] / jl,  # xi = this * omega_l, through Gamma = e4
    )


def _nominal_rhs(x, u, c):
    """Eq. (28): x' = A x + B [u, sin x3] + E fa + Gamma xi, scalar floats."""
    a21, a22, b1, a41, g4, d4, e1, e2, e3, e4 = c
    x1, x2, x3, x4 = x
    v, fa = u
    spring = x1 - x3
    return (
        x2 + e1 * fa,
        a21 * spring + a22 * x2 + b1 * v + e2 * fa,
        x4 + e3 * fa,
        a41 * spring - g4 * math.sin(x3) + d4 * x4 + e4 * fa,
    )


def _nominal_stepper(x, u, c, h, n):
    """``n`` classic RK4 steps of :func:`_nominal_rhs`, unrolled (several times faster than the generic RK4)."""
    a21, a22, b1, a41, g4, d4, e1, e2, e3, e4 = c
    x1, x2, x3, x4 = x
    v, fa = u
    # Input terms are constant over the hold.
    c1, c2, c3, c4 = e1 * fa, b1 * v + e2 * fa, e3 * fa, e4 * fa
    h2, h6, sin = 0.5 * h, h / 6.0, math.sin
    for _ in range(n):
        s = x1 - x3
        p1 = x2 + c1
        q1 = a21 * s + a22 * x2 + c2
        r1 = x4 + c3
        w1 = a41 * s - g4 * sin(x3) + d4 * x4 + c4
        y1, y2, y3, y4 = x1 + h2 * p1, x2 + h2 * q1, x3 + h2 * r1, x4 + h2 * w1
        s = y1 - y3
        p2 = y2 + c1
        q2 = a21 * s + a22 * y2 + c2
        r2 = y4 + c3
        w2 = a41 * s - g4 * sin(y3) + d4 * y4 + c4
        y1, y2, y3, y4 = x1 + h2 * p2, x2 + h2 * q2, x3 + h2 * r2, x4 + h2 * w2
        s = y1 - y3
        p3 = y2 + c1
        q3 = a21 * s + a22 * y2 + c2
        r3 = y4 + c3
        w3 = a41 * s - g4 * sin(y3) + d4 * y4 + c4
        y1, y2, y3, y4 = x1 + h * p3, x2 + h * q3, x3 + h * r3, x4 + h * w3
        s = y1 - y3
        p4 = y2 + c1
        q4 = a21 * s + a22 * y2 + c2
        r4 = y4 + c3
        w4 = a41 * s - g4 * sin(y3) + d4 * y4 + c4
        x1 += h6 * (p1 + 2.0 * (p2 + p3) + p4)
        x2 += h6 * (q1 + 2.0 * (q2 + q3) + q4)
        x3 += h6 * (r1 + 2.0 * (r2 + r3) + r4)
        x4 += h6 * (w1 + 2.0 * (w2 + w3) + w4)
    return [x1, x2, x3, x4]


NOMINAL_PARAMETERS = {
    "motor_inertia": J_M,
    "link_inertia": J_L,
    "stiffness": K_SPRING,
    "motor_friction": S_M,
    "link_friction": S_L,
    "amplifier_gain": K_TAU,
    "link_mass": LINK_MASS,
    "link_com": LINK_COM,
    "gravity": GRAVITY,
}
# MuJoCo spellings of the same physical parameters, so a parameter fault runs on both plants.
NOMINAL_ALIASES = {
    ("dof", "link", "damping"): "link_friction",
    ("dof", "motor", "damping"): "motor_friction",
    ("tendon", "joint_spring", "stiffness"): "stiffness",
}


@register_plant("flexible_link")
class FlexibleLinkNominal(NominalPlant):
    """The paper's model (28) as an ODE, as the paper simulated it.

    x' = A x + B [u, sin x3] + E fa + Gamma xi, with the link friction
    perturbation xi = -S_L/J_L omega_l included (parameter ``link_friction``;
    0 gives exactly the design model). Inputs: ``motor`` (u, V) and
    ``fault_input``, a pseudo-actuator whose column is E of
    ``design_model(fault_distribution)``: the controller commands 0 on it and a
    bias fault on it is the paper's E fa. No ctrlrange clamp (the paper has
    none; the MJCF clamps at +-30 V).
    """

    units = UNITS
    mismatch_knobs = {
        "link_mass": Knob("the link's mass and inertia, shape kept", "x", "scale",
                          (("nominal", "link_mass", "value", None), ("nominal", "link_inertia", "value", None))),
        "motor_inertia": Knob("J_M", "x", "scale", (("nominal", "motor_inertia", "value", None),)),
        "joint_stiffness": Knob("K", "x", "scale", (("nominal", "stiffness", "value", None),)),
        "link_friction": Knob("S_L", "x", "scale", (("nominal", "link_friction", "value", None),),
                              inclusive=True),
        "motor_friction": Knob("S_M", "x", "scale", (("nominal", "motor_friction", "value", None),),
                               inclusive=True),
    }

    def __init__(self, physics_dt: float | None = None, fault_distribution: str = "paper"):
        where = type(self).__name__
        if fault_distribution not in ("paper", "motor"):
            raise ConfigError(f"{where}: fault_distribution = {fault_distribution!r}; "
                              "allowed: 'paper' (printed e1..e4), 'motor' (the amplifier column of B)")
        self.fault_distribution = fault_distribution
        model = design_model(fault_distribution)
        self.units = {**UNITS, FAULT_INPUT: model.fault_units}
        self.fault_inputs = (FAULT_INPUT,)
        e = tuple(float(v) for v in model.E[:, 0])
        self.E = model.E[:, 0].copy()
        super().__init__(
            rhs=_nominal_rhs,
            coefficients=lambda p: _nominal_coefficients(p) + e,
            parameters=NOMINAL_PARAMETERS,
            state_names=STATE_NAMES,
            input_names=("motor", FAULT_INPUT),
            output_names=OUTPUT_NAMES,
            C=model.C,
            x_operating_point=OPERATING_POINT,
            physics_dt=PHYSICS_DT if physics_dt is None else physics_dt,
            stepper=_nominal_stepper,
            aliases=NOMINAL_ALIASES,
        )
        self._dist = {"xi": 0.0}

    def disturbances(self) -> dict[str, float]:
        """{"xi": -S_L/J_L omega_l} with the current ``link_friction`` (eq. 28)."""
        # The coefficient the RHS uses, so that xi follows link_inertia faults too
        # (equal to perturbation(omega_l, link_friction) at the nominal J_L).
        self._dist["xi"] = self._coef[5] * self._x[3]
        return self._dist


class FlexibleLinkRows(MujocoRows):
    """The link's batched I/O: sensor outputs, and xi of ``disturbances()`` for every run."""

    def __init__(self, plants, physics):
        super().__init__(plants, physics)
        self.dof = plants[0]._link_dof
        self.damping = np.array([float(p._dof_damping[self.dof]) for p in plants])

    def disturbances(self, out: np.ndarray) -> None:
        out[:, 0] = -self.damping / J_L * self.physics.qvel[:, self.dof]
