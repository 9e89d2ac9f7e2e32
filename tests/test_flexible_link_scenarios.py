"""Seed 004's headline results through the real pipeline (runner, faults, observers, metrics).

Measured values (seed 0, t in [1, 20] s; `mjfault run flexible-link-paper --plant both`):

=================  =========  =========  ========  ========
run                smo/fa     smo/fs     kf/fa     kf/fs
=================  =========  =========  ========  ========
nominal (paper E)  0.0443     0.517      0.0589    0.166
mujoco (motor E)   0.205      1.754      0.0203    0.0646
=================  =========  =========  ========  ========

The runs are deterministic for a seed; the +-5 % bands leave room for libm and
solver differences between machines (tests/test_design_portability.py re-solves the
designs with other solvers and tolerances) and catch regressions. fa starts at 2 s (the paper: at 0) so that the window keeps a
fault-free second; the figures before that were 0.0477 / 0.520 / 0.0590 / 0.167 and
0.205 / 1.739 / 0.0205 / 0.0659. The SMO figures
moved with issue 9's well-posed design (0.0329 / 0.548 / 0.153 / 0.727 before; the old
gains were a point of a flat optimal face that each solver left elsewhere). The paper's target
NRMSE(fs) <= 0.10 is not met by the paper's observer; the strict xfail keeps
that visible (docs/reproductions/flexible_link.md gives the evidence).
"""

import numpy as np
import pytest

from mjfault.config import load_scenario
from mjfault.metrics import metrics_for
from mjfault.sim import run_scenario

pytestmark = pytest.mark.slow

MOTOR_ON_NOMINAL = ["faults.0.plants=['mujoco']", "faults.1.plants=['mujoco', 'nominal']",
                    "faults.2.plants=['mujoco']", "faults.3.plants=['mujoco', 'nominal']",
                    "observers.0.design='motor'", "observers.1.design='motor'"]


@pytest.fixture(scope="module")
def runs():
    paper = load_scenario("flexible-link-paper")
    healthy = load_scenario("flexible-link-healthy")
    out = {}
    for kind in ("nominal", "mujoco"):
        out["paper", kind] = metrics_for(run_scenario(paper, kind))
        # the thresholds were set on seeds 0-4: false alarms are measured on held-out seeds
        for seed in (5, 6):
            out["healthy", kind, seed] = metrics_for(run_scenario(healthy, kind, seed=seed))
    out["paper", "nominal-motor"] = metrics_for(
        run_scenario(load_scenario("flexible-link-paper", MOTOR_ON_NOMINAL), "nominal"))
    return out


def nrmse(runs, key, estimate):
    return runs[key]["faults"][estimate]["nrmse"]


def test_nominal_actuator_fault_meets_the_target(runs):
    # target 0.10; measured 0.0443
    assert nrmse(runs, ("paper", "nominal"), "smo/fa") == pytest.approx(0.0443, rel=0.05)


def test_nominal_sensor_fault_shortfall_is_what_was_measured(runs):
    # measured 0.517 (the paper's observer), 0.166 and 0.0589 (EKF baseline)
    assert nrmse(runs, ("paper", "nominal"), "smo/fs") == pytest.approx(0.517, rel=0.05)
    assert nrmse(runs, ("paper", "nominal"), "kf/fs") == pytest.approx(0.166, rel=0.05)
    assert nrmse(runs, ("paper", "nominal"), "kf/fa") == pytest.approx(0.0589, rel=0.05)


@pytest.mark.xfail(strict=True, reason="seed 004's descriptor SMO cannot reconstruct fs to 10 % "
                   "on its own example: xi has relative degree 2 in the descriptor form and "
                   "(fa, xi, fs) -> y has an invariant zero at +6.87 (see the reproduction doc)")
def test_nominal_sensor_fault_meets_the_paper_target(runs):
    assert nrmse(runs, ("paper", "nominal"), "smo/fs") <= 0.10


def test_mujoco_numbers(runs):
    for estimate, measured in (("smo/fa", 0.205), ("smo/fs", 1.754), ("kf/fa", 0.0203),
                               ("kf/fs", 0.0646)):
        assert nrmse(runs, ("paper", "mujoco"), estimate) == pytest.approx(measured, rel=0.05)


@pytest.mark.parametrize("kind, kf_delay", [("nominal", 0.181), ("mujoco", 0.235)])
def test_sensor_fault_detection_from_its_episode(runs, kind, kf_delay):
    """fs counts as a fault from t = 5 s (the paper: before that "no sensor
    fault"). The EKF's |f̂s| crosses its threshold within a quarter second; the
    SMO's healthy bias forces a threshold (13.9) its estimate never reaches."""
    detection = runs["paper", kind]["detection"]
    assert detection["kf/fs"]["episodes"] == 1 and detection["kf/fs"]["missed_episodes"] == 0
    assert detection["kf/fs"]["detection_delay_s"] == pytest.approx(kf_delay, abs=0.02)
    assert detection["smo/fs"]["episodes"] == 1 and detection["smo/fs"]["missed_episodes"] == 1


@pytest.mark.parametrize("kind, kf_delay", [("nominal", 0.037), ("mujoco", 0.022)])
def test_actuator_fault_detection_and_false_alarms_are_scored(runs, kind, kf_delay):
    """fa starts at 2 s, inside the window [1, 20] s, after a fault-free second
    (t = 1.000 .. 1.999 s): every residual gets a false-alarm rate and an AUC. The
    EKF's |f̂a| detects fa within 40 ms with no false alarm; the SMO's separates the
    fault from the fault-free second worse than chance (AUC 0.66 nominal, 0.21
    MuJoCo, measured) because its start-up bias there is larger than its fault response."""
    detection = runs["paper", kind]["detection"]
    for residual, entry in detection.items():
        assert entry["fault_free_samples"] == 1000, residual
        assert entry["false_alarm_rate"] == 0.0, residual
        assert entry["auc"] is not None, residual
    kf = detection["kf/fa"]
    assert kf["episodes"] == 1 and kf["missed_episodes"] == 0
    assert kf["detection_delay_s"] == pytest.approx(kf_delay, abs=0.02)
    assert kf["auc"] > 0.9  # measured 0.9999 nominal, 0.961 MuJoCo


def test_mujoco_gap_is_the_fault_distribution(runs):
    """The MJCF link has exactly the paper's dynamics (plus the same link
    friction), so running the nominal plant with the motor's fault
    distribution reproduces the MuJoCo numbers."""
    for estimate in ("smo/fa", "smo/fs", "kf/fa", "kf/fs"):
        assert nrmse(runs, ("paper", "nominal-motor"), estimate) == pytest.approx(
            nrmse(runs, ("paper", "mujoco"), estimate), rel=1e-3)


@pytest.mark.parametrize("kind", ["nominal", "mujoco"])
@pytest.mark.parametrize("seed", [5, 6])
def test_healthy_false_alarm_rate_at_most_one_percent(runs, kind, seed):
    detection = runs["healthy", kind, seed]["detection"]
    assert set(detection) == {"smo/fa", "smo/fs", "kf/fa", "kf/fs"}
    for residual, entry in detection.items():
        assert entry["fault_free_samples"] == 19001, residual  # t = 1.000 .. 20.000 s
        assert entry["false_alarm_rate"] <= 0.01, (residual, entry)
