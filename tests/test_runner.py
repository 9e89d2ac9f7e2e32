"""The closed loop: reproducibility, zero-order hold, faults acting on the plant, divergence."""

import numpy as np
import pytest

from mjfault.config import load_scenario
from mjfault.errors import ConfigError, SimulationDiverged
from mjfault.sim import Session, run_scenario


def short(name="flexible-link-paper", *extra):
    """The scenario cut to 1 s (or to the duration=... among ``extra``), windows clipped."""
    duration = 1.0
    rest = [e for e in extra if not e.startswith("duration=")]
    for e in extra:
        if e.startswith("duration="):
            duration = float(e.split("=", 1)[1])
    return load_scenario(name, rest, duration=duration)


def test_same_seed_same_result_bit_for_bit():
    scenario = short()
    a = run_scenario(scenario, "mujoco", seed=7)
    b = run_scenario(scenario, "mujoco", seed=7)
    for key in ("state", "y_meas", "u_applied"):
        assert np.array_equal(getattr(a, key), getattr(b, key))
    for key in a.faults_est:
        assert np.array_equal(a.faults_est[key], b.faults_est[key], equal_nan=True)
    c = run_scenario(scenario, "mujoco", seed=8)
    # only the measurement noise is random: another seed changes the measurements
    assert not np.array_equal(a.y_meas, c.y_meas)
    assert np.array_equal(a.y_clean[0], c.y_clean[0])


def test_grid_and_counts():
    result = run_scenario(short(), "nominal")
    assert result.n == 1001 and result.control_steps == 1001
    assert np.array_equal(result.t, np.arange(1001) * 1e-3)
    assert result.physics_steps == 1000 * 10
    np.testing.assert_array_equal(result.state[0], [3.0, 2.75, 0.75, 1.5])


def test_actuator_fault_really_acts_on_the_mujoco_plant():
    """The applied input differs from the command by exactly the fault, and the
    trajectory moves away from the fault-free one."""
    # the scenario's fa starts at 2 s; from 0 here, within the short run
    faulty = run_scenario(short("flexible-link-paper", "faults.1.start=0.0"), "mujoco")
    healthy = run_scenario(short("flexible-link-healthy"), "mujoco")
    assert np.abs(faulty.faults_true["fa"]).max() > 0.4
    motor = faulty.input_names.index("motor")
    np.testing.assert_allclose(faulty.u_applied[:, motor] - faulty.u_cmd[:, motor],
                               faulty.faults_true["fa"], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(faulty.u_cmd, healthy.u_cmd)
    gap = np.abs(faulty.state[:, 1] - healthy.state[:, 1]).max()
    assert gap > 0.1  # omega_m: 0.5 sin(10 t) V through Ktau/Jm = 21.6 rad/s^2/V


def test_sensor_fault_through_its_weights():
    result = run_scenario(short(), "nominal")
    names = result.output_names
    noise_free = result.y_meas - result.y_clean
    fs = result.faults_true["fs"]
    # D = (0, 0.1, 0.2) on (theta_m, omega_m, omega_l) plus noise of std 1e-3
    for channel, weight in (("omega_m", 0.1), ("omega_l", 0.2)):
        residual = noise_free[:, names.index(channel)] - weight * fs
        assert np.abs(residual).max() < 6e-3 and np.std(residual) == pytest.approx(1e-3, rel=0.15)
    assert np.abs(noise_free[:, names.index("theta_m")]).max() < 6e-3


def test_zero_order_hold_between_control_instants():
    scenario = short("flexible-link-healthy", "control_dt=0.01")
    session = Session(scenario, "nominal")
    session.reset()
    assert session.substeps == 100
    session.step()
    # after one control interval the nominal plant integrated 100 RK4 steps with u_0 held
    plant = session.plant
    from mjfault.plants.flexible_link import FlexibleLinkNominal

    ref = FlexibleLinkNominal(physics_dt=1e-4)
    ref.reset(np.array([3.0, 2.75, 0.75, 1.5]))
    ref.advance(session.u_applied[0], 100)
    x, xr = np.zeros(4), np.zeros(4)
    plant.state(x)
    ref.state(xr)
    np.testing.assert_array_equal(x, xr)


def test_divergence_keeps_the_partial_result():
    # a link spring of 1e9 N m/rad from t = 0.05 s (a physical value: a negative damping is
    # refused since issue 10) rings at sqrt(1e9 / Jl) ~ 1e5 rad/s, far past what the 1e-4 s
    # step integrates stably (~2e4 rad/s): MuJoCo flags the accelerations within a step or
    # two, the run stops naming time and channel, and returns what was simulated so far
    scenario = short("flexible-link-healthy")
    scenario["faults"].append({"name": "stiff_link", "port": "parameter", "kind": "set",
                               "element": "joint", "target": "link", "field": "stiffness",
                               "start": 0.05, "value": 1e9})
    with pytest.raises(SimulationDiverged) as info:
        run_scenario(scenario, "mujoco")
    error, partial = info.value, info.value.partial
    assert error.channel == "mjWARN_BADQACC"
    assert 0.05 <= error.time < 0.06 and "t = 0.05" in str(error)
    assert partial.n == 51 and np.isfinite(partial.state).all()
    assert (partial.status, partial.status_message) == ("diverged", str(error))


def test_bad_control_period_and_initial_state():
    with pytest.raises(ConfigError, match="integer multiple"):
        load_scenario("flexible-link-paper", ["control_dt=0.00015"])
    with pytest.raises(ConfigError, match="initial_state.*3 values.*4 states"):
        Session(load_scenario("flexible-link-paper", ["initial_state=[1.0, 2.0, 3.0]"]), "mujoco")
    with pytest.raises(ConfigError, match="plant kind 'real'"):
        Session(short(), "real")


def test_huge_finite_values_stop_the_nominal_plant_like_mujoco(tmp_path):
    """MuJoCo flags |x| > 1e10; the nominal plant and the estimates are held to
    the same bound, and the partial result is still written."""
    from mjfault.pipeline import run_and_write

    scenario = load_scenario("flexible-link-paper", ["initial_state=[1e200, 0.0, 0.0, 0.0]"])
    result, doc, paths, error = run_and_write(scenario, "nominal", tmp_path)
    assert isinstance(error, SimulationDiverged) and error.channel == "plant state/theta_m"
    assert result.n == 1 and doc["status"] == "diverged"
    assert doc["status_message"].startswith("simulation diverged at t = 0 s")
    assert all(path.is_file() for path in paths.values())


def test_dropout_nan_is_recorded_and_held_for_the_observers():
    scenario = short("flexible-link-healthy")
    scenario["faults"].append({"name": "drop", "port": "sensor", "kind": "dropout", "mode": "nan",
                               "channels": ["omega_l"], "probability": 0.05, "start": 0.2})
    result = run_scenario(scenario, "nominal")  # runs to the end: no NaN reaches an estimate
    column = result.y_meas[:, result.output_names.index("omega_l")]
    dropped = np.isnan(column)
    assert 20 < dropped.sum() < 80 and not dropped[:200].any()
    assert np.isfinite(result.state_est["smo"]).all() and np.isfinite(result.faults_est["kf/fs"]).all()


def test_output_files_follow_the_umask(tmp_path):
    import os

    from mjfault.pipeline import run_and_write

    old = os.umask(0o022)
    try:
        _, _, paths, _ = run_and_write(short("flexible-link-healthy", "duration=0.01"), "nominal", tmp_path)
    finally:
        os.umask(old)
    assert {oct(p.stat().st_mode & 0o777) for p in paths.values()} == {"0o644"}


def test_metrics_must_name_known_faults_and_duration_fit_the_grid():
    with pytest.raises(ConfigError, match="names fault 'nope'"):
        Session(short("flexible-link-paper", "metrics.detection.0.fault='nope'"), "mujoco")
    with pytest.raises(ConfigError, match="'duration' = 1e-09: must be a positive integer multiple"):
        load_scenario("flexible-link-paper", ["duration=1e-9"])
    with pytest.raises(ConfigError, match="'duration' = 1.0005"):
        load_scenario("flexible-link-paper", ["duration=1.0005"])


def test_episode_key_sets_when_a_fault_counts():
    result = run_scenario(short("flexible-link-paper", "duration=6.0"), "nominal")
    active = result.faults_active["fs"]
    assert not active[result.t < 5.0].any() and active[result.t >= 5.0].all()
    assert result.faults_true["fs"][100] != 0.0  # the signal acts before its episode


def test_plant_options_reach_the_plant_per_kind():
    from mjfault.config import plant_options_for

    scenario = load_scenario("uav-healthy", duration=0.01)
    scenario["plant_options"] = {"mujoco": {"xml_path": "nope.xml"}}
    assert plant_options_for(scenario, "nominal") == {}
    assert plant_options_for(scenario, "mujoco") == {"xml_path": "nope.xml"}
    Session(scenario, "nominal")  # the nominal plant gets none of them
    scenario["plant_options"] = {"colour": "red"}
    with pytest.raises(ConfigError, match="plant_options: .*unknown option.*colour"):
        Session(scenario, "nominal")
