"""The batched engine: run i of a batch is the single run with the same seed and overrides,
bit for bit, whatever the batch size and thread count; a diverging run stops alone."""

import numpy as np
import pytest

from mjfault.config import load_scenario, scenario_names
from mjfault.errors import ConfigError, SimulationDiverged
from mjfault.plants import mjc
from mjfault.sim.batch import BatchSession
from mjfault.sim.runner import Session

SHORT = 1.5  # s: long enough for the 4WS front fault (1-2 s) and every plant's start-up
# one knob per plant kind that changes the true plant's model or kernel parameters
KNOB = {"bicycle_car": ("mass", 1.2), "flexible_link": ("link_mass", 0.9),
        "hydraulic_slider": ("coulomb_friction", 5.0), "uav_longitudinal": ("mass", 1.1)}
# (the nominal car's only own knob, adhesion, cannot act on its shipped tyre models: refused)
NOMINAL_KNOB = {"bicycle_car": ("sensor_noise", 1.5), "flexible_link": ("link_mass", 0.9),
                "hydraulic_slider": ("coulomb_friction", 5.0), "uav_longitudinal": ("elevator_effectiveness", 0.9)}

ARRAYS = ("t", "state", "y_clean", "y_meas", "u_cmd", "u_applied")
GROUPS = ("faults_true", "faults_active", "disturbances_true", "faults_est", "disturbances_est",
          "state_est", "residuals", "alarms", "controller_signals", "outputs_est")


def assert_same_run(a, b):
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name, strict=True)
    for group in GROUPS:
        ga, gb = getattr(a, group), getattr(b, group)
        assert ga.keys() == gb.keys(), group
        for key in ga:
            np.testing.assert_array_equal(ga[key], gb[key], err_msg=f"{group}/{key}", strict=True)
    assert (a.status, a.status_message, a.stop, a.seed, a.physics_steps, a.control_steps) == (
        b.status, b.status_message, b.stop, b.seed, b.physics_steps, b.control_steps)


def engine_of(name, kind):
    """How a batch steps the plants: MuJoCo plants with per-step physics in one compiled period
    (mjfault.plants.mjc), the flexible link (none) by mujoco.batch, the nominal ODEs run by run,
    and so the plants of runs whose triggered faults' control runs run by run."""
    if kind == "nominal":
        return "run by run: the nominal plant integrates its own ODE"
    if any("trigger" in f for f in load_scenario(name)["faults"]):  # each run's own fault windows
        return "run by run: its control runs run by run"
    compiled = load_scenario(name)["plant"] != "flexible_link" and mjc.FUNCTIONS is not None
    return "compiled" if compiled else "mujoco.batch"


def cells_for(name, kind):
    base = load_scenario(name, duration=SHORT)
    knob, value = (KNOB if kind == "mujoco" else NOMINAL_KNOB)[base["plant"]]
    mismatched = load_scenario(name, duration=SHORT, values={f"mismatch.{knob}": value})
    return [(base, 0), (base, 7), (mismatched, 3)]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["mujoco", "nominal"])
@pytest.mark.parametrize("name", scenario_names())
def test_every_run_of_a_batch_is_the_single_run(name, kind):
    cells = cells_for(name, kind)
    batch = BatchSession(cells=cells, plant_kind=kind)
    # the MJCF plants are stepped together (what is compared is the batched physics)
    assert batch.engine == engine_of(name, kind)
    results = batch.run()
    for (scenario, seed), got in zip(cells, results):
        assert_same_run(got, Session(scenario, kind, seed=seed).run())


@pytest.mark.parametrize("name", ["hydraulic-slider-combined", "car-4ws-faults-apart-dry", "uav-model-1"])
def test_batch_size_and_threads_do_not_change_a_run(name):
    scenario = load_scenario(name, duration=0.5)
    alone = BatchSession(scenario, "mujoco", seeds=[5], threads=1).run()[0]
    many = BatchSession(scenario, "mujoco", seeds=[1, 5, 9, 2, 5], threads=2).run()
    assert_same_run(alone, many[1])
    assert_same_run(alone, many[4])
    assert not np.array_equal(many[0].y_meas, many[1].y_meas)  # the seeds do drive the noise


def stiff_link(start):
    # the divergence of tests/test_runner.py: a 1e9 N m/rad link spring from `start`
    scenario = load_scenario("flexible-link-healthy", duration=0.2)
    scenario["faults"].append({"name": "stiff_link", "port": "parameter", "kind": "set",
                               "element": "joint", "target": "link", "field": "stiffness",
                               "start": start, "value": 1e9})
    return scenario


def test_a_diverging_run_stops_alone_with_the_single_runs_report():
    healthy = load_scenario("flexible-link-healthy", duration=0.2)
    cells = [(healthy, 0), (stiff_link(0.05), 0), (healthy, 1)]
    batch = BatchSession(cells=cells, plant_kind="mujoco")
    # run 1 has a fault the others have not (a parameter fault, which has no batched form either):
    # the runs run one after another
    assert batch.engine == "run by run: its control runs run by run"
    assert batch.control.startswith("run by run: run 1 differs from run 0")
    results = batch.run()
    with pytest.raises(SimulationDiverged) as info:
        Session(cells[1][0], "mujoco", seed=0).run()
    single = info.value.partial
    assert results[1].status_message == single.status_message and "mjWARN_BADQACC" in results[1].status_message
    assert results[1].status == single.status == "diverged" and results[1].stop == single.stop
    assert_same_run(results[1], single)
    for i in (0, 2):
        assert results[i].status == "ok" and results[i].control_steps == 201
        assert_same_run(results[i], Session(healthy, "mujoco", seed=cells[i][1]).run())


def test_a_run_failing_its_finiteness_checks_stops_alone():
    ok = load_scenario("flexible-link-paper", duration=0.05)
    bad = load_scenario("flexible-link-paper", ["initial_state=[1e200, 0.0, 0.0, 0.0]"], duration=0.05)
    results = BatchSession(cells=[(ok, 0), (bad, 0)], plant_kind="nominal").run()
    assert results[0].status == "ok" and results[0].control_steps == 51
    assert results[1].status_message.startswith("simulation diverged at t = 0 s on plant state/theta_m")


@pytest.mark.parametrize("kwargs, message", [
    ({}, "give a scenario with seeds, or cells"),
    ({"seeds": [-1]}, r"seed = -1; allowed: an integer 0\.\.2\*\*63-1"),
    ({"seeds": [0], "threads": 0}, "threads = 0; allowed: an integer >= 1"),
    ({"seeds": []}, r"0 runs; allowed: 1\.\.4096"),
])
def test_bad_batches_are_refused(kwargs, message):
    scenario = load_scenario("flexible-link-paper", duration=0.05) if kwargs else None
    with pytest.raises(ConfigError, match=message):
        BatchSession(scenario, "mujoco", **kwargs)


def test_runs_of_a_batch_share_the_clock():
    a = load_scenario("flexible-link-paper", duration=0.05)
    b = load_scenario("flexible-link-paper", duration=0.1)
    with pytest.raises(ConfigError, match=r"run 1: key 'duration' = 0\.1, run 0 has 0\.05; allowed: the "
                                          "same for every run of a batch"):
        BatchSession(cells=[(a, 0), (b, 0)])


def test_per_step_physics_in_python_is_stepped_run_by_run(monkeypatch):
    from mjfault.plants.base import MujocoPlant
    from mjfault.plants.uav_longitudinal import UavLongitudinalMujoco

    scenario = load_scenario("uav-model-1", duration=0.2)
    reference = Session(scenario, "mujoco", seed=2).run()
    calls = []

    def python_physics(self):  # an override in Python (here: counting, then the kernel)
        calls.append(1)
        MujocoPlant.custom_physics(self)

    monkeypatch.setattr(UavLongitudinalMujoco, "custom_physics", python_physics)
    batch = BatchSession(scenario, "mujoco", seeds=[2, 3])
    assert batch.engine == ("run by run: UavLongitudinalMujoco has its per-step physics in Python, "
                            "not as a kernel")
    results = batch.run()
    assert len(calls) == 2 * reference.physics_steps  # the override ran, every physics step
    assert_same_run(results[0], reference)


# -- the vectorised control (mjfault.sim.vector) --------------------------------------------------
VECTORISED = {"car-4ws-faults-apart-dry", "car-4ws-faults-together-dry", "car-4ws-faults-together-wet",
              "car-4ws-healthy", "car-healthy", "car-lane-keeping-sensor-faults",
              "hydraulic-slider-actuator-fault", "hydraulic-slider-combined",
              "hydraulic-slider-healthy", "hydraulic-slider-position-sensor-fault",
              "hydraulic-slider-velocity-sensor-fault", "uav-healthy", "uav-model-1", "uav-model-2",
              "flexible-link-healthy", "flexible-link-paper"}


@pytest.mark.parametrize("name", scenario_names())
def test_which_batches_run_their_control_vectorised(name):
    batch = BatchSession(load_scenario(name, duration=0.05), "mujoco", seeds=[0, 1])
    if name in VECTORISED:
        assert batch.control == "vectorised"
    else:  # every other family says which part has no batched form
        assert batch.control.startswith("run by run: ") and len(batch.control) > len("run by run: ")


def test_the_reallocation_qp_runs_its_control_run_by_run():
    scenario = load_scenario("car-4ws-faults-apart-dry", ["ftc=reallocation"], duration=0.05)
    batch = BatchSession(scenario, "mujoco", seeds=[0])
    assert batch.control == "run by run: controller: ftc = 'reallocation' solves a QP per run (osqp)"


def vector_cells():
    """4WS cells that share the structure and differ in every number a sweep varies."""
    import copy

    base = load_scenario("car-4ws-faults-apart-dry", duration=SHORT)
    later = copy.deepcopy(base)
    later["faults"][0].update(start=1.2, profile={"kind": "step", "value": 0.02})  # size and onset
    later["faults"][2]["std"] = 5e-5  # noise level
    other = copy.deepcopy(base)
    other["observers"][0]["mu"] = 0.5  # another design (the stacked gains differ per run)
    other["disturbances"][0]["profile"]["amplitude"] = 0.05
    delayed = load_scenario("car-4ws-faults-apart-dry", duration=SHORT,
                            values={"mismatch.mass": 1.2, "mismatch.actuator_delay": 0.02})
    return [(base, 0), (later, 1), (other, 2), (delayed, 3), (base, 4)]


def test_a_vectorised_batch_of_different_cells_is_each_single_run():
    cells = vector_cells()
    batch = BatchSession(cells=cells, plant_kind="mujoco")
    assert batch.control == "vectorised"
    for (scenario, seed), got in zip(cells, batch.run()):
        assert_same_run(got, Session(scenario, "mujoco", seed=seed).run())


def with_gust(base):
    """The car scenario ``base`` with a 1e13 N gust from 0.25 s: MuJoCo's qacc bound trips."""
    import copy

    gust = copy.deepcopy(base)
    gust["disturbances"][0].update(profile={"kind": "step", "value": 1.0}, start=0.25,
                                   acts_on={"nominal": {"d": 1.0}, "mujoco": {"gust_force": 1e13}})
    return gust


def single_or_partial(scenario, seed):
    try:
        return Session(scenario, "mujoco", seed=seed).run()
    except SimulationDiverged as exc:
        return exc.partial


def test_vectorised_runs_that_diverge_or_fail_a_check_stop_alone():
    base = load_scenario("car-4ws-faults-apart-dry", duration=0.5)
    gust = with_gust(base)
    huge = load_scenario("car-4ws-faults-apart-dry", ["initial_state.yaw_rate=2e10"], duration=0.5)
    cells = [(base, 0), (gust, 0), (huge, 0), (base, 1)]
    batch = BatchSession(cells=cells, plant_kind="mujoco")
    assert batch.control == "vectorised"
    results = batch.run()
    for (scenario, seed), got in zip(cells, results):
        assert_same_run(got, single_or_partial(scenario, seed))
    assert "mjWARN_BADQACC" in results[1].status_message and results[1].control_steps < 51
    assert results[2].status_message.startswith("simulation diverged at t = 0 s on plant state/")
    assert results[0].status == results[3].status == "ok"


def test_lane_keeping_rows_cover_its_options():
    # the TS observer's start and schedule options and the controller without FTC, as rows
    name = "car-lane-keeping-sensor-faults"
    cells = [(load_scenario(name, duration=0.6), 0),
             (load_scenario(name, ["ftc=false"], duration=0.6), 1),
             (load_scenario(name, ["observers.0.initial=measured"], duration=0.6), 2),
             (load_scenario(name, ["observers.0.schedule=estimated"], duration=0.6), 3)]
    for scenario, seed in cells:  # each option its own batch (they differ in structure)
        batch = BatchSession(cells=[(scenario, seed), (scenario, seed + 10)], plant_kind="mujoco")
        assert batch.control == "vectorised"
        for s, got in zip((seed, seed + 10), batch.run()):
            assert_same_run(got, Session(scenario, "mujoco", seed=s).run())
