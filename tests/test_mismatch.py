"""Mismatch knobs (issue 12): each perturbs the true plant only, by the documented amount."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjfault.config import load_scenario
from mjfault.errors import ConfigError
from mjfault.kinds import PLANT_KINDS
from mjfault.mismatch import apply_mismatch
from mjfault.plants import MujocoPlant, make_plant, plant_names
from mjfault.plants.base import _MODEL_ARRAYS, plants
from mjfault.sim.runner import Session, run_scenario

PLANTS = plants()

ROOT = Path(__file__).resolve().parents[1]
plant_names()
KNOBS = [(name, kind, knob) for name in sorted(PLANTS) for kind in PLANT_KINDS if kind in PLANTS[name]
         for knob in sorted(PLANTS[name][kind].mismatch_knobs)]


def _field(plant, element, target, field):
    """The value as MuJoCo's own model arrays hold it (MJCF elements), else the plant's."""
    if isinstance(plant, MujocoPlant) and element == "numeric":
        i = mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_NUMERIC, target)
        adr, size = plant.model.numeric_adr[i], plant.model.numeric_size[i]
        return np.array(plant.model.numeric_data[adr:adr + size], dtype=float)
    if isinstance(plant, MujocoPlant) and element in _MODEL_ARRAYS:
        objtype, prefix = _MODEL_ARRAYS[element]
        array = getattr(plant.model, prefix + field)
        return np.array(array[mujoco.mj_name2id(plant.model, objtype, target)], dtype=float).reshape(-1)
    return np.array(plant.get_parameter(element, target, field), dtype=float).reshape(-1)


@pytest.mark.parametrize("name, kind, knob", KNOBS, ids=[f"{n}-{k}-{b}" for n, k, b in KNOBS])
def test_knob_changes_the_model_by_the_documented_amount(name, kind, knob):
    # (the nominal car feels mu only through its magic-formula tyres)
    plant = make_plant(name, kind, None, **({"tire": "pacejka"} if (name, kind) == ("bicycle_car", "nominal") else {}))
    spec = plant.mismatch_knobs[knob]
    value = 1.25 if spec.mode == "scale" else (0.07 if spec.unit == "s" else 3.0)
    before = [_field(plant, *t[:3]) for t in spec.targets]
    applied, _, _ = apply_mismatch(plant, {knob: value}, "test", 0.01, [])
    assert applied == {knob: value}
    for (element, target, field, index), old in zip(spec.targets, before):
        new = _field(plant, element, target, field)
        expected = old.copy()
        part = slice(None) if index is None else index
        expected[part] = old[part] * value if spec.mode == "scale" else value
        np.testing.assert_array_equal(new, expected)
        untouched = np.ones(old.size, bool)
        untouched[part] = False
        np.testing.assert_array_equal(new[untouched], old[untouched])


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_every_knob_is_documented_in_the_model_readme(name):
    readme = (ROOT / "models" / name / "README.md").read_text()
    for kind, cls in PLANTS[name].items():
        for knob, spec in cls.mismatch_knobs.items():
            assert f"`{knob}`" in readme, (kind, knob)
            assert spec.doc and spec.unit


def test_mismatch_acts_on_the_true_plant_and_not_the_design():
    base = load_scenario("car-4ws-faults-apart-dry", duration=2.0)
    heavy = load_scenario("car-4ws-faults-apart-dry", ["mismatch={mass=1.2}"], duration=2.0)
    a, b = run_scenario(base, "mujoco"), run_scenario(heavy, "mujoco")
    assert a.designs["hinf"]["design_hash"] == b.designs["hinf"]["design_hash"]
    assert not np.array_equal(a.state, b.state)
    session = Session(heavy, "mujoco")
    assert session.mismatch == {"mass": 1.2}
    assert np.isclose(session.plant.model.body_mass.sum(), 1.2 * Session(base, "mujoco").plant.model.body_mass.sum())


def test_a_value_for_one_kind_leaves_the_other_as_it_was():
    base = load_scenario("car-4ws-healthy", duration=1.0)
    only_mujoco = load_scenario("car-4ws-healthy", ["mismatch={servo_lag={mujoco=0.08}}"], duration=1.0)
    assert run_scenario(only_mujoco, "nominal").state.tobytes() == run_scenario(base, "nominal").state.tobytes()
    assert Session(only_mujoco, "nominal").mismatch == {}
    assert Session(only_mujoco, "mujoco").mismatch == {"servo_lag": 0.08}


@pytest.mark.parametrize("override, message", [
    ("mismatch={wingspan=2.0}", "mismatch.wingspan: no such knob on plant 'bicycle_car' (mujoco); "
                                "allowed: actuator_delay, adhesion, mass, sensor_noise, servo_lag, tire_stiffness, yaw_inertia"),
    ("mismatch={mass=-1.0}", "mismatch.mass = -1.0; allowed: > 0.0 [x]"),
    ("mismatch={mass='heavy'}", "mismatch.mass = 'heavy'; allowed: a finite number"),
    ("mismatch={mass={real=1.2}}", "allowed: a table with keys among mujoco, nominal"),
    ("mismatch={servo_lag=0.0}", "mismatch.servo_lag = 0.0; allowed: > 0.0 [s]"),
    ("mismatch=3", "key 'mismatch'"),
])
def test_bad_knobs_are_one_line_errors(override, message):
    with pytest.raises(ConfigError) as err:
        Session(load_scenario("car-4ws-healthy", [override]), "mujoco")
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_knob_the_nominal_plant_lacks_is_named():
    with pytest.raises(ConfigError, match=r"mismatch.servo_lag: no such knob on plant 'bicycle_car' \(nominal\)"):
        Session(load_scenario("car-4ws-healthy", ["mismatch={servo_lag=0.08}"]), "nominal")



def test_sensor_noise_scales_every_noise_fault_exactly():
    base = load_scenario("flexible-link-healthy", duration=1.0)
    loud = load_scenario("flexible-link-healthy", ["mismatch={sensor_noise=2.0}"], duration=1.0)
    a, b = run_scenario(base, "nominal"), run_scenario(loud, "nominal")
    # open loop: the true plant is the same run; the same random stream at twice the std
    # doubles the noise, to the round-off of y + n - y (an ulp of |y| ~ 3: 4e-16)
    assert a.y_clean.tobytes() == b.y_clean.tobytes()
    np.testing.assert_allclose(b.y_meas - b.y_clean, 2.0 * (a.y_meas - a.y_clean), rtol=0, atol=1e-14)
    assert np.abs(a.y_meas - a.y_clean).max() > 1e-4
    assert Session(loud, "nominal").mismatch == {"sensor_noise": 2.0}


@pytest.mark.parametrize("kind", PLANT_KINDS)
def test_actuator_delay_hands_the_plant_an_older_command(kind):
    scenario = load_scenario("flexible-link-healthy", ["mismatch={actuator_delay=0.003}"], duration=0.2)
    result = run_scenario(scenario, kind)
    steps = round(0.003 / scenario["control_dt"])
    assert steps == 3
    # replay: the same plant driven by the recorded commands, three control periods late
    plant = Session(scenario, kind).plant
    plant.reset(result.state[0])
    x = np.zeros(result.state.shape[1])
    substeps = round(scenario["control_dt"] / scenario["physics_dt"])
    for k in range(result.n - 1):
        plant.advance(result.u_applied[max(k - steps, 0)], substeps)
        plant.state(x)
        assert x.tobytes() == result.state[k + 1].tobytes(), k
    undelayed = run_scenario(load_scenario("flexible-link-healthy", duration=0.2), kind)
    assert not np.array_equal(undelayed.state, result.state)


def test_actuator_delay_must_be_whole_control_periods():
    with pytest.raises(ConfigError, match=r"mismatch.actuator_delay = 0.0015; allowed: a whole number of "
                                          r"control periods \(control_dt = 0.001 s\)"):
        Session(load_scenario("flexible-link-healthy", ["mismatch={actuator_delay=0.0015}"]), "mujoco")


def test_docs_say_what_the_seed_drives_in_every_shipped_scenario():
    from mjfault.config import scenario_names

    doc = (ROOT / "docs" / "seeds.md").read_text()
    for name in scenario_names():
        random = [f for f in load_scenario(name)["faults"] if f.get("kind") in ("noise", "dropout", "spikes")]
        rows = [line for line in doc.splitlines() if line.startswith(f"| `{name}` |")]
        assert len(rows) == len(random), name
        for f, row in zip(random, rows):
            assert f"`{f['name']}` ({f['kind']})" in row and all(c in row for c in f["channels"])
