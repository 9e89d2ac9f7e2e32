"""Contract checks over every registered plant, observer kind and controller kind (issue 11).

The parameters are read from the registries when this module is collected, so a plant,
observer or controller added to the package is checked without a line here. What each
contract asks is in the docstrings of :class:`mjfault.plants.base.Plant`,
:class:`mjfault.observers.base.Observer` and :class:`mjfault.control.base.Controller`.
"""

import numpy as np
import pytest
import scipy.linalg

from mjfault.config import load_scenario, scenario_names
from mjfault.control.base import CONTROLLERS, Controller
from mjfault.errors import ConfigError
from mjfault.kinds import PLANT_KINDS
from mjfault.linear import LinearModel
from mjfault.models import unnamed_elements
from mjfault.observers.base import Observer
from mjfault.observers.registry import observer_kinds
from mjfault.plants import MujocoPlant, Plant, make_plant, plant_names
from mjfault.plants.base import plants
from mjfault.sim.runner import Session

PLANTS = plants()

plant_names()  # imports the built-in plants
PLANT_CASES = [(name, kind) for name in sorted(PLANTS) for kind in PLANT_KINDS if kind in PLANTS[name]]
OBSERVER_KINDS = sorted(observer_kinds())
CONTROLLER_KINDS = sorted(CONTROLLERS)


def _shipped_users(section: str) -> dict[str, str]:
    """kind -> the first shipped scenario (by name) whose ``section`` uses it."""
    users = {}
    for name in scenario_names():
        scenario = load_scenario(name)
        specs = scenario["observers"] if section == "observers" else [scenario["controller"]]
        for spec in specs:
            users.setdefault(spec["kind"], name)
    return users


OBSERVER_USERS = _shipped_users("observers")
CONTROLLER_USERS = _shipped_users("controller")


@pytest.fixture(scope="module", params=PLANT_CASES, ids=[f"{n}-{k}" for n, k in PLANT_CASES])
def plant(request):
    name, kind = request.param
    return make_plant(name, kind, None)


def _operating_point(plant):
    plant.reset(None)
    x = np.zeros(len(plant.state_names))
    plant.state(x)
    return x


# --- plants -----------------------------------------------------------------------------------

def test_plant_names_its_signals_with_units(plant):
    assert isinstance(plant, Plant) and plant.kind in PLANT_KINDS
    for names in (plant.state_names, plant.input_names, plant.output_names, plant.disturbance_inputs):
        assert len(set(names)) == len(names), names
    declared = {*plant.state_names, *plant.input_names, *plant.output_names, *plant.disturbance_inputs,
                *plant.disturbances()}  # (the true signals a run records, too: issue 15)
    assert sorted(n for n in declared if not plant.units.get(n)) == []
    assert plant.u_operating_point.shape == (len(plant.input_names),)


def test_mjcf_elements_are_all_named(plant):
    if not isinstance(plant, MujocoPlant):
        pytest.skip("a nominal plant has no MJCF")
    assert unnamed_elements(plant.model) == []


def test_linearize_is_a_named_model_and_leaves_the_simulation_alone(plant):
    x0 = _operating_point(plant)
    plant.advance(plant.u_operating_point, 3)
    before, t = np.zeros_like(x0), plant.time
    plant.state(before)
    lin = plant.linearize()
    after = np.zeros_like(x0)
    plant.state(after)
    assert after.tobytes() == before.tobytes() and plant.time == t
    assert isinstance(lin, LinearModel)
    assert (lin.state_names, lin.input_names, lin.output_names) == (
        plant.state_names, plant.input_names, plant.output_names)
    assert all(np.isfinite(m).all() for m in (lin.A, lin.B, lin.C, lin.D))
    again = plant.linearize()
    assert again.A.tobytes() == lin.A.tobytes() and again.C.tobytes() == lin.C.tobytes()


def test_output_matrix_is_the_finite_difference_of_outputs(plant):
    """C of linearize() against central differences of ``outputs()`` at reset states."""
    x0 = _operating_point(plant)
    lin = plant.linearize()
    ny = len(plant.output_names)
    C = np.zeros((ny, x0.size))
    yp, ym = np.zeros(ny), np.zeros(ny)
    for i in range(x0.size):
        e = np.zeros_like(x0)
        e[i] = 1e-6 * max(1.0, abs(x0[i]))
        plant.reset(x0 + e)
        plant.outputs(yp)
        plant.reset(x0 - e)
        plant.outputs(ym)
        C[:, i] = (yp - ym) / (2 * e[i])
    # both are central differences of smooth outputs at one step 1e-6: they agree to ~1e-7
    # of the entries' scale (measured <= 3e-8 over all plants); 1e-5 leaves room for round-off
    scale = np.maximum(np.abs(lin.C), np.abs(lin.C).max(axis=1, keepdims=True) * 1e-3 + 1e-12)
    assert np.max(np.abs(C - lin.C) / scale) < 1e-5


def test_one_physics_step_follows_the_linearization(plant):
    """The plant's own step map around the operating point against expm(A h).

    Measured relative error (max |Phi_fd - expm(A h)| / max |expm(A h) - I|) over one
    physics step: <= 5e-14 for the RK4 flexible link, 5e-11..4e-6 for the nominal ODEs,
    8e-3 (car) and 6e-3 (UAV) for MuJoCo's semi-implicit Euler at 1 ms, which is O(h) by
    construction. 5e-2 is that with a margin; a plant whose linearize() leaves something
    out on purpose says what in ``linearization_excludes`` and is held to C only.
    """
    if plant.linearization_excludes:
        assert len(plant.linearization_excludes) > 20  # a reason, not a flag
        pytest.skip(f"{type(plant).__name__}: linearize() leaves out {plant.linearization_excludes}")
    x0 = _operating_point(plant)
    lin = plant.linearize()
    Phi = np.zeros((x0.size, x0.size))
    xp, xm = np.zeros_like(x0), np.zeros_like(x0)
    for i in range(x0.size):
        e = np.zeros_like(x0)
        e[i] = 1e-6 * max(1.0, abs(x0[i]))
        plant.reset(x0 + e)
        plant.advance(plant.u_operating_point, 1)
        plant.state(xp)
        plant.reset(x0 - e)
        plant.advance(plant.u_operating_point, 1)
        plant.state(xm)
        Phi[:, i] = (xp - xm) / (2 * e[i])
    ref = scipy.linalg.expm(lin.A * plant.physics_dt)
    assert np.abs(Phi - ref).max() < 5e-2 * np.abs(ref - np.eye(x0.size)).max()


def test_reset_is_deterministic(plant):
    x0 = _operating_point(plant)
    u = plant.u_operating_point + 1e-3
    runs = []
    for _ in range(2):
        plant.reset(None)
        plant.advance(u, 20)
        x = np.zeros_like(x0)
        plant.state(x)
        runs.append(x)
    assert runs[0].tobytes() == runs[1].tobytes()
    plant.reset(None)
    again = np.zeros_like(x0)
    plant.state(again)
    assert again.tobytes() == x0.tobytes() and plant.time == 0.0


# --- observers and controllers ------------------------------------------------------------------

def _controller_case(kind: str) -> tuple[str, list[str]]:
    """A shipped scenario and overrides that run controller ``kind``: the first scenario that
    uses it, else the first one that accepts ``controller = {kind = ...}`` alone (a kind
    whose keys all have defaults, e.g. 'none')."""
    if kind in CONTROLLER_USERS:
        return CONTROLLER_USERS[kind], []
    for name in scenario_names():
        overrides = [f"controller={{kind='{kind}'}}", "ftc='none'", "metrics={}"]
        try:
            Session(load_scenario(name, overrides), "nominal")
        except ConfigError:
            continue
        return name, overrides
    raise AssertionError(f"controller kind {kind!r}: no shipped scenario runs it")


def _session_twice(name: str, plant_kind: str, overrides=(), steps: int = 40) -> tuple[dict, dict]:
    """Two passes of ``steps`` control instants from ``reset()``: everything an observer and a
    controller produce, as bytes."""
    session = Session(load_scenario(name, list(overrides)), plant_kind)
    passes = []
    for _ in range(2):
        session.reset()
        for _ in range(steps):
            session.step()
        arrays = {"u_cmd": session.u_cmd[:steps], **session.faults_est, **session.residuals,
                  **{f"xhat/{k}": v for k, v in session.state_est.items()},
                  **{f"signal/{k}": v for k, v in session.controller_signals.items()}}
        passes.append({k: np.asarray(v)[:steps].tobytes() for k, v in arrays.items()})
    return session, passes


@pytest.mark.parametrize("kind", OBSERVER_KINDS)
def test_observer_kind_is_shipped_and_resets_at_t0(kind):
    """Every registered kind runs in a shipped scenario, on each plant kind, and ``reset``
    at t0 starts it afresh: a second pass from ``Session.reset()`` repeats the first bit
    for bit (nothing carried over from the earlier run)."""
    assert kind in OBSERVER_USERS, f"observer kind {kind!r}: no shipped scenario uses it"
    for plant_kind in PLANT_KINDS:
        session, (first, second) = _session_twice(OBSERVER_USERS[kind], plant_kind)
        assert any(isinstance(o, Observer) and o.name for o in session.observers)
        assert first == second


@pytest.mark.parametrize("kind", OBSERVER_KINDS)
def test_observer_kind_declares_the_unit_of_each_estimate(kind):
    """An observer knows what its numbers are from its design model (``Observer.units``), also
    where no fault of that name is injected: every fault and disturbance estimate and residual
    has a unit (an output estimate's is the plant's own)."""
    scenario = load_scenario(OBSERVER_USERS[kind])
    kinds = [spec["kind"] for spec in scenario["observers"] if spec.get("enabled", True)]
    for plant_kind in PLANT_KINDS:
        session = Session(scenario, plant_kind)
        for o in (o for o, k in zip(session.observers, kinds, strict=True) if k == kind):
            names = {*o.fault_names, *o.disturbance_names, *o.residual_names}
            assert sorted(n for n in names if not o.units.get(n)) == [], (kind, plant_kind)


SCENARIO_CASES = [(name, kind) for name in scenario_names() for kind in PLANT_KINDS]


@pytest.mark.parametrize(("name", "plant_kind"), SCENARIO_CASES, ids=[f"{n}-{k}" for n, k in SCENARIO_CASES])
def test_every_channel_of_a_shipped_run_has_a_unit(name, plant_kind):
    """The units a run records (issue 15): none blank, and an observer's estimate of an
    injected fault is in that fault's unit (else an estimate and its truth share an axis and
    an error metric without being the same quantity)."""
    session = Session(load_scenario(name), plant_kind)
    units = session.units()
    assert {g: sorted(n for n, u in units[g].items() if not u) for g in units} == {g: [] for g in units}
    for o in session.observers:
        for fault in o.fault_names:
            if fault in units["fault"]:
                assert o.units[fault] == units["fault"][fault], (o.name, fault)

@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_controller_kind_runs_and_resets(kind):
    name, overrides = _controller_case(kind)
    for plant_kind in PLANT_KINDS:
        session, (first, second) = _session_twice(name, plant_kind, overrides)
        assert isinstance(session.controller, Controller)
        assert first == second
        assert np.isfinite(np.frombuffer(first["u_cmd"])).all()


@pytest.mark.parametrize("kind", OBSERVER_KINDS)
def test_observer_keys_are_validated(kind):
    """An unknown key, and every declared key given a table instead of its value, is a
    ConfigError naming that key, never a traceback."""
    name = OBSERVER_USERS[kind]
    scenario = load_scenario(name)
    i = next(j for j, spec in enumerate(scenario["observers"]) if spec["kind"] == kind)
    for key in ["bogus_key", *sorted(observer_kinds()[kind].keys)]:
        with pytest.raises(ConfigError, match=key):
            Session(load_scenario(name, [f"observers.{i}.{key}={{ nested = 1 }}"]))


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_controller_unknown_key_is_refused(kind):
    with pytest.raises(ConfigError, match="bogus_key"):
        name, overrides = _controller_case(kind)
        Session(load_scenario(name, [*overrides, "controller.bogus_key=1"]))



@pytest.mark.parametrize(("name", "override"), [
    ("hydraulic-slider-combined", "observers.0.fault='output'"),
    ("hydraulic-slider-combined", "observers.1.faults=['output', 'fv']"),
    ("car-lane-keeping-sensor-faults", "observers.0.faults=['sensor', 'f_yL']"),
    ("car-4ws-faults-apart-dry", "observers.0.faults=['output', 'f_rear']"),
])
def test_a_fault_estimate_may_not_take_a_residuals_name(name, override):
    """An estimate named like one of the observer's own residuals would share its key in the
    run's residuals and units (the norm's unit on the fault's estimate)."""
    with pytest.raises(ConfigError, match=r"not 'output'") as info:
        Session(load_scenario(name, [override]))
    assert "\n" not in str(info.value) and override.split("=")[0].split(".")[-1] in str(info.value)
