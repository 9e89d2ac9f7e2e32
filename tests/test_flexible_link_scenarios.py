"""Seed 004's headline results through the real pipeline (runner, faults, observers, metrics).

Measured values (seed 0, t in [1, 20] s; `mjfault run flexible-link-paper --plant both`):

=================  =========  =========  ========  ========
run                smo/fa     smo/fs     kf/fa     kf/fs
=================  =========  =========  ========  ========
nominal (paper E)  0.0477     0.520      0.0590    0.167
mujoco (motor E)   0.205      1.739      0.0205    0.0659
=================  =========  =========  ========  ========

The runs are deterministic for a seed; the +-5 % bands leave room for libm and
solver differences between machines (tests/test_design_portability.py re-solves the
designs with other solvers and tolerances) and catch regressions. The SMO figures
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
    # target 0.10; measured 0.0477
    assert nrmse(runs, ("paper", "nominal"), "smo/fa") == pytest.approx(0.0477, rel=0.05)


def test_nominal_sensor_fault_shortfall_is_what_was_measured(runs):
    # measured 0.520 (the paper's observer), 0.167 and 0.0590 (EKF baseline)
    assert nrmse(runs, ("paper", "nominal"), "smo/fs") == pytest.approx(0.520, rel=0.05)
    assert nrmse(runs, ("paper", "nominal"), "kf/fs") == pytest.approx(0.167, rel=0.05)
    assert nrmse(runs, ("paper", "nominal"), "kf/fa") == pytest.approx(0.0590, rel=0.05)


@pytest.mark.xfail(strict=True, reason="seed 004's descriptor SMO cannot reconstruct fs to 10 % "
                   "on its own example: xi has relative degree 2 in the descriptor form and "
                   "(fa, xi, fs) -> y has an invariant zero at +6.87 (see the reproduction doc)")
def test_nominal_sensor_fault_meets_the_paper_target(runs):
    assert nrmse(runs, ("paper", "nominal"), "smo/fs") <= 0.10


def test_mujoco_numbers(runs):
    for estimate, measured in (("smo/fa", 0.205), ("smo/fs", 1.739), ("kf/fa", 0.0205),
                               ("kf/fs", 0.0659)):
        assert nrmse(runs, ("paper", "mujoco"), estimate) == pytest.approx(measured, rel=0.05)


@pytest.mark.parametrize("kind, kf_delay", [("nominal", 0.178), ("mujoco", 0.236)])
def test_sensor_fault_detection_from_its_episode(runs, kind, kf_delay):
    """fs counts as a fault from t = 5 s (the paper: before that "no sensor
    fault"). The EKF's |f̂s| crosses its threshold within a quarter second; the
    SMO's healthy bias forces a threshold (13.9) its estimate never reaches."""
    detection = runs["paper", kind]["detection"]
    assert detection["kf/fs"]["episodes"] == 1 and detection["kf/fs"]["missed_episodes"] == 0
    assert detection["kf/fs"]["detection_delay_s"] == pytest.approx(kf_delay, abs=0.02)
    assert detection["smo/fs"]["episodes"] == 1 and detection["smo/fs"]["missed_episodes"] == 1
    # fa acts from t = 0, before the window: no episode starts inside it
    assert detection["kf/fa"]["episodes"] == 0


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
