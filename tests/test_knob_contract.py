"""Every mismatch knob acts on the dynamics (issue 25), read from the registries.

A knob is held to what it does to the run, not to the field it writes: a non-identity level
changes the trajectory (states or measured sensors), an inertial knob changes MuJoCo's mass
matrix (``mj_fullM``, which bodies compiled as simple rebuild from constants ``mj_setConst``
derives), the identity level is the unperturbed run bit for bit, and a parameter fault on an
inertial field changes the dynamics from its onset and not before. A knob that cannot act on a
plant's configuration is refused for it with the reason.
"""

import mujoco
import numpy as np
import pytest

from mjfault.config import load_scenario
from mjfault.errors import ConfigError, RunStopped
from mjfault.mismatch import GENERIC_KNOBS
from mjfault.plants import MujocoPlant, plant_names
from mjfault.plants.base import plants
from mjfault.sim.batch import BatchSession
from mjfault.sim.runner import Session

PLANTS = plants()

plant_names()
# per plant kind: a shipped scenario (and overrides) on which every knob of the kind can act,
# and how long to run it (the lane change begins at 3 s). The nominal car's adhesion needs a
# tyre model that feels mu (pacejka).
SCENARIOS = {
    ("hydraulic_slider", "mujoco"): ("hydraulic-slider-combined", [], 3.0),
    ("hydraulic_slider", "nominal"): ("hydraulic-slider-combined", [], 3.0),
    ("flexible_link", "mujoco"): ("flexible-link-paper", [], 3.0),
    ("flexible_link", "nominal"): ("flexible-link-paper", [], 3.0),
    ("bicycle_car", "mujoco"): ("car-lane-keeping-sensor-faults", [], 5.0),
    ("bicycle_car", "nominal"): ("car-lane-keeping-sensor-faults", ['plant_options.nominal.tire="pacejka"'], 5.0),
    ("uav_longitudinal", "mujoco"): ("uav-model-1", [], 3.0),
    ("uav_longitudinal", "nominal"): ("uav-model-1", [], 3.0),
}
CASES = [(name, kind, knob) for name in sorted(PLANTS) for kind in sorted(PLANTS[name])
         for knob in sorted({*PLANTS[name][kind].mismatch_knobs, *GENERIC_KNOBS})]
INERTIAL_FIELDS = {"mass", "inertia", "armature"}


def _scenario(name, kind, mismatch=None):
    scenario, overrides, duration = SCENARIOS[(name, kind)]
    extra = [] if mismatch is None else [f"mismatch.{k}={v!r}" for k, v in mismatch.items()]
    return load_scenario(scenario, [*overrides, *extra], duration=duration)


def _run(scenario, kind):
    """The session after its run (one that left its envelope or diverged keeps what it has)."""
    session = Session(scenario, kind)
    try:
        session.run()
    except RunStopped:
        pass
    return session


def _levels(session, knob):
    """(identity, non-identity) levels of a knob on this session's plant."""
    if knob == "sensor_noise":
        return 1.0, 2.0
    if knob == "actuator_delay":
        return 0.0, 2 * session.control_dt
    spec = session.plant.mismatch_knobs[knob]
    if spec.mode == "scale":
        return 1.0, 1.5
    element, target, field, index = spec.targets[0]
    current = float(np.asarray(session.plant.get_parameter(element, target, field)).reshape(-1)[index or 0])
    return current, (1.5 * current if current > 0 else current + 1.0)


def _full_m(plant):
    """The mass matrix at the keyframe, on a scratch mjData of the plant's (mismatched) model."""
    m = plant.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, plant._key_id)
    mujoco.mj_forward(m, d)
    out = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, out)
    return out


_BASE: dict = {}


def _base(name, kind):
    if (name, kind) not in _BASE:
        _BASE[(name, kind)] = _run(_scenario(name, kind), kind)
    return _BASE[(name, kind)]


@pytest.mark.parametrize("name, kind, knob", CASES, ids=[f"{n}-{k}-{b}" for n, k, b in CASES])
def test_every_knob_acts_on_the_dynamics_and_its_identity_is_exact(name, kind, knob):
    base = _base(name, kind)
    identity, level = _levels(base, knob)
    same = _run(_scenario(name, kind, {knob: identity}), kind)
    for array in ("state", "y_meas", "u_applied"):
        assert getattr(same, array).tobytes() == getattr(base, array).tobytes(), (knob, array)
    moved = _run(_scenario(name, kind, {knob: level}), kind)
    n = moved.k  # (the UAV with two periods of delay loses control: its run so far)
    # the change: well above round-off of the signals' scale (1e-9 relative), states or sensors
    change = max(np.max(np.abs(moved.state[:n] - base.state[:n])) / (np.max(np.abs(base.state)) + 1e-300),
                 np.max(np.abs(moved.y_meas[:n] - base.y_meas[:n])) / (np.max(np.abs(base.y_meas)) + 1e-300))
    assert change > 1e-9, f"{knob} = {level} left the run as it was (relative change {change:.3g})"
    spec = base.plant.mismatch_knobs.get(knob)
    if isinstance(base.plant, MujocoPlant) and spec is not None and any(
            t[0] == "body" and t[2] in INERTIAL_FIELDS for t in spec.targets):
        assert not np.array_equal(_full_m(moved.plant), _full_m(base.plant)), f"{knob}: mj_fullM unchanged"


def test_inertial_knobs_reach_the_mass_matrix_of_bodies_compiled_as_simple():
    """The two bodies MuJoCo compiles as simple: the UAV's airframe, the flexible link's rotor."""
    for plant_name, scenario, knob, body in (("uav_longitudinal", "uav-model-1", "pitch_inertia", "airframe"),
                                             ("uav_longitudinal", "uav-model-1", "mass", "airframe"),
                                             ("flexible_link", "flexible-link-paper", "motor_inertia", "motor_rotor")):
        base = Session(load_scenario(scenario, duration=1.0), "mujoco")
        b = mujoco.mj_name2id(base.plant.model, mujoco.mjtObj.mjOBJ_BODY, body)
        assert base.plant.model.body_simple[b] == 1
        moved = Session(load_scenario(scenario, [f"mismatch.{knob}=1.5"], duration=1.0), "mujoco")
        M0, M1 = _full_m(base.plant), _full_m(moved.plant)
        dofs = [j for j in range(base.plant.model.nv) if base.plant.model.dof_bodyid[j] == b]
        changed = [j for j in dofs if M1[j, j] != M0[j, j]]
        assert changed, (knob, body)
        if knob == "mass":  # the translational dofs carry the mass: 1.5 x, to round-off
            translations = [j for j in dofs if base.plant.model.jnt_type[base.plant.model.dof_jntid[j]]
                            == mujoco.mjtJoint.mjJNT_SLIDE]
            np.testing.assert_allclose(np.diag(M1)[translations], 1.5 * np.diag(M0)[translations], rtol=1e-12)


# (plant, body, field) of every moving body's inertial field that its joints feel (a slide
# joint's body has no rotational inertia to feel, a rotor on its axis no mass), and the onset
MUJOCO_INERTIAL = [("hydraulic_slider", "load", "mass", 1.0), ("flexible_link", "motor_rotor", "inertia", 1.0),
                   ("flexible_link", "link", "mass", 1.0), ("flexible_link", "link", "inertia", 1.0),
                   ("bicycle_car", "car", "mass", 3.5), ("bicycle_car", "car", "inertia", 3.5),
                   ("bicycle_car", "chassis", "mass", 3.5), ("uav_longitudinal", "airframe", "mass", 1.0),
                   ("uav_longitudinal", "airframe", "inertia", 1.0)]


@pytest.mark.parametrize("name, body, field, onset", MUJOCO_INERTIAL,
                         ids=[f"{n}-{b}-{f}" for n, b, f, _ in MUJOCO_INERTIAL])
def test_a_parameter_fault_on_an_inertial_field_acts_from_its_onset_and_not_before(name, body, field, onset):
    scenario, overrides, duration = SCENARIOS[(name, "mujoco")]
    fault = (f'faults=[{{name = "p", port = "parameter", kind = "scale", element = "body", target = "{body}", '
             f'field = "{field}", factor = 1.5, start = {onset}}}]')
    base = _run(load_scenario(scenario, [*overrides, "faults=[]"], duration=onset + 1.0), "mujoco")
    faulted = _run(load_scenario(scenario, [*overrides, fault], duration=onset + 1.0), "mujoco")
    k = int(np.flatnonzero(faulted.t >= onset)[0])  # the fault is written at instant k
    assert faulted.state[:k + 1].tobytes() == base.state[:k + 1].tobytes()
    assert not np.array_equal(faulted.state[k + 1:], base.state[k + 1:]), f"{body}.{field} x1.5 did nothing"
    assert faulted.fault_active[k:, 0].all() and not faulted.fault_active[:k, 0].any()


def test_a_batch_of_inertial_mismatch_is_the_single_run_bit_for_bit():
    for scenario, knob in (("uav-model-1", "pitch_inertia"), ("flexible-link-paper", "motor_inertia")):
        cells = [(load_scenario(scenario, [f"mismatch.{knob}={v}"], duration=2.0), 0) for v in (1.0, 1.3, 0.8)]
        results = BatchSession(cells=cells, plant_kind="mujoco").run()
        for (sc, seed), r in zip(cells, results):
            single = Session(sc, "mujoco", seed).run()
            assert r.state.tobytes() == single.state.tobytes(), (scenario, sc["mismatch"])


def test_a_knob_the_plant_cannot_feel_is_refused_with_the_reason():
    for scenario in ("car-4ws-faults-together-wet", "car-lane-keeping-sensor-faults"):
        with pytest.raises(ConfigError, match="cannot feel knob 'adhesion'"):
            Session(load_scenario(scenario, ["mismatch.adhesion=1.5"]), "nominal")
        Session(load_scenario(scenario, ["mismatch.adhesion=1.5"]), "mujoco")  # felt there


def test_a_frame_of_a_simple_body_may_not_move():
    session = Session(load_scenario("uav-model-1", duration=1.0), "mujoco")
    with pytest.raises(ConfigError, match="compiled body 'airframe' as simple"):
        session.plant.set_parameter("body", "airframe", "ipos", [0.1, 0.0, 0.0])
    session.plant.set_parameter("body", "airframe", "mass", [30.0])  # mass and inertia may


def test_set_parameter_keeps_the_state():
    session = Session(load_scenario("flexible-link-paper", duration=1.0), "mujoco")
    session.reset()
    for _ in range(20):
        session.step()
    plant = session.plant
    before = np.concatenate([plant.data.qpos, plant.data.qvel, plant.data.act])
    plant.set_parameter("body", "motor_rotor", "inertia",
                        1.5 * plant.get_parameter("body", "motor_rotor", "inertia"))
    after = np.concatenate([plant.data.qpos, plant.data.qvel, plant.data.act])
    assert before.tobytes() == after.tobytes()
