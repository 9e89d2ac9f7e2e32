"""Seed 000 (hydraulic slider) through the real pipeline: faults, SMO/UIO, PID with FTC, Table 2.

Measured values (seed 0; ``mjfault run hydraulic-slider-<name> --plant both``):

=================================  ===========  ===========
quantity                           nominal      MuJoCo
=================================  ===========  ===========
NRMSE smo/fa, actuator-fault 2-5s  0.0316       0.596
NRMSE uio/fp, position-sensor      0.00144      0.254
NRMSE uio/fv, velocity-sensor      0.0162       0.283
Table 2 eta actuator-sensor [%]    9.6 93.4     -1122 56.2
  (1-5, 5-8, 8-11, 11-15 s)        92.4 97.0    53.3 68.7
Table 2 eta sensor [%]             0.0 93.4     -1100 56.7
                                   92.4 97.0    53.8 68.6
=================================  ===========  ===========

Runs are deterministic for a seed; the +-5 % bands (absolute 2 points on eta) catch regressions.
Targets the method cannot reach are strict xfails with the reason
(docs/reproductions/hydraulic_slider.md gives the evidence).
"""

import pytest

from mjfault.config import load_scenario
from mjfault.pipeline import run_and_write

pytestmark = pytest.mark.slow

NAMES = ("combined", "actuator-fault", "position-sensor-fault", "velocity-sensor-fault")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("hs")
    docs = {}
    for kind in ("nominal", "mujoco"):
        for name in NAMES:
            _, doc, _, error = run_and_write(load_scenario(f"hydraulic-slider-{name}"), kind, out,
                                             record=False)
            assert error is None
            docs[name, kind] = doc
        # thresholds were set on seeds 0-4: false alarms are measured on held-out seeds
        for seed in (5, 6):
            _, doc, _, error = run_and_write(load_scenario("hydraulic-slider-healthy"), kind, out,
                                             seed=seed, record=False)
            docs["healthy", kind, seed] = doc
    return docs


def nrmse(runs, name, kind, estimate):
    return runs[name, kind]["faults"][estimate]["nrmse"]


def eta(runs, kind, mode):
    return runs["combined", kind]["tracking"]["eta_percent"][mode]


@pytest.mark.parametrize("name, estimate, nominal, mujoco", [
    ("actuator-fault", "smo/fa", 0.0316, 0.596),
    ("position-sensor-fault", "uio/fp", 0.00144, 0.254),
    ("velocity-sensor-fault", "uio/fv", 0.0162, 0.283),
])
def test_fault_estimates(runs, name, estimate, nominal, mujoco):
    assert nrmse(runs, name, "nominal", estimate) == pytest.approx(nominal, rel=0.05)
    assert nrmse(runs, name, "mujoco", estimate) == pytest.approx(mujoco, rel=0.05)
    # issue target on the nominal plant: NRMSE <= 0.15 (fa over 2-5 s)
    assert nrmse(runs, name, "nominal", estimate) <= 0.15


@pytest.mark.parametrize("kind", ["nominal", "mujoco"])
def test_false_alarms_on_held_out_seeds(runs, kind):
    for seed in (5, 6):
        det = runs["healthy", kind, seed]["detection"]
        if kind == "nominal":  # target: FAR <= 1 % on the healthy scenario
            assert all(d["false_alarm_rate"] <= 0.01 for d in det.values())
        else:
            # uio/fp's threshold covers MuJoCo; smo/fa and uio/fv cannot (healthy residual >
            # fault size), measured FAR 0.78 / 0.65 on seeds 5, 6
            assert det["uio/fp"]["false_alarm_rate"] <= 0.01
            assert det["smo/fa"]["false_alarm_rate"] > 0.5
            assert det["uio/fv"]["false_alarm_rate"] > 0.5


@pytest.mark.parametrize("kind, mode, measured", [
    ("nominal", "actuator-sensor", [9.56, 93.45, 92.43, 96.95]),
    ("nominal", "sensor", [0.0, 93.44, 92.43, 96.95]),
    ("mujoco", "actuator-sensor", [-1122.1, 56.22, 53.26, 68.72]),
    ("mujoco", "sensor", [-1100.3, 56.72, 53.75, 68.59]),
])
def test_table2_eta_is_what_was_measured(runs, kind, mode, measured):
    for got, want in zip(eta(runs, kind, mode), measured):
        assert got == pytest.approx(want, rel=0.05, abs=2.0)


def test_nominal_sensor_periods_meet_80_percent(runs):
    # 5-8, 8-11 and 11-15 s: the position sensor fault is compensated (the switch's
    # hysteresis keeps it on while fp dips to 0.9 mm at 12.7 s)
    for period in (1, 2, 3):
        assert eta(runs, "nominal", "actuator-sensor")[period] >= 80.0


def test_nominal_actuator_sensor_not_worse_than_sensor(runs):
    a, s = eta(runs, "nominal", "actuator-sensor"), eta(runs, "nominal", "sensor")
    assert a[0] > s[0]  # the paper: better in 1-5 s
    assert all(x >= y - 0.1 for x, y in zip(a, s))


@pytest.mark.xfail(strict=True, reason="1-5 s: the PI's own tracking lag (0.232 mm healthy) is "
                   "87 % of its error under fa (0.266 mm); perfect compensation gives eta <= 12.8 %")
def test_nominal_eta_1_5_s_reaches_80_percent(runs):
    assert eta(runs, "nominal", "actuator-sensor")[0] >= 80.0


@pytest.mark.xfail(strict=True, reason="MuJoCo: the UIO's xhat is an open-loop run of model (8); "
                   "with (83) on, the PID tracks the model and the plant drifts by the model error "
                   "(friction, drive lag, leakage); 1-5 s also switches on fa's 3.9 mm leak")
def test_mujoco_ftc_beats_pid_in_every_period(runs):
    assert all(e > 0.0 for e in eta(runs, "mujoco", "actuator-sensor"))


def test_state_estimates_reach_the_result_through_the_runner():
    """The observers' state estimates (design-model states) are what the result records;
    the chamber pressures, which the design model lacks, stay NaN."""
    import numpy as np

    from mjfault.sim import run_scenario

    for kind in ("nominal", "mujoco"):
        result = run_scenario(load_scenario("hydraulic-slider-healthy", duration=4.0), kind)
        position = result.state_names.index("position")
        late = result.t >= 1.0
        for observer in ("smo", "uio"):
            xhat = result.state_est[observer]
            error = np.abs(xhat[late, position] - result.state[late, position]).max()
            # measured max error over 1-4 s: smo 3.6e-5 m on both plants; uio 2.0e-6 m
            # (nominal) and 2.6e-3 m on MuJoCo (its x-hat is an open-loop run of model (8))
            assert error < (1e-3 if kind == "nominal" else 6e-3), (kind, observer, error)
            # it moves with the piston (a frozen estimate has ptp 0)
            assert np.ptp(xhat[late, position]) > 0.5 * np.ptp(result.state[late, position])
        if kind == "mujoco":
            assert np.isnan(result.state_est["smo"][:, result.state_names.index("p1")]).all()


@pytest.mark.parametrize("override, needle", [
    ("observers.0.design='paper'", "'design' = 'paper' .* no physical actuator port on the MuJoCo plant"),
    ("controller.compensation.actuator.estimate='smo/nope'", "actuator.estimate = 'smo/nope': no such fault"),
    ("metrics.tracking.modes=['none', 'bogus']", "'bogus' is not an FTC mode"),
    ("metrics.tracking.state='nope'", "'metrics.tracking.state' = 'nope'"),
    ("ftc='bogus'", "key 'ftc' = 'bogus'; allowed: none, sensor, actuator-sensor"),
    ("controller.compensation.sensor.release=-1.0", "'release' = -1.0: must be >= 0.0"),
])
def test_bad_hydraulic_settings_fail_before_the_run(override, needle):
    from mjfault.errors import ConfigError
    from mjfault.sim import Session

    with pytest.raises(ConfigError, match=needle):
        Session(load_scenario("hydraulic-slider-combined", [override]), "mujoco")
