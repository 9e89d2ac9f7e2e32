"""Seed 003 end to end: LMI designs (11), (15), (20), the FDO (2) + DO (7)-(8), the adaptive
SMC (22)-(23), and the scenarios uav-model-1, uav-model-2, uav-healthy on both plants.

Every bound is a measured value (seed 0 unless stated; `mjfault run <scenario> --plant both`)
with its margin; the issue's targets are asserted where they are met and reported where not
(docs/reproductions/uav_longitudinal.md).
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from mjfault.errors import LostControl

from mjfault.config import load_scenario
from mjfault.errors import ConfigError
from mjfault.metrics import metrics_for
from mjfault.observers.registry import design_summaries
from mjfault.observers.uav_composite import uav_composite_design
from mjfault.design_models.uav_longitudinal import PAPER_B1, PAPER_B2, design_model, model_parameters, trim
from mjfault.sim.runner import Session, run_scenario
from mjfault.synthesis.uav_composite import design_uav_composite, lmi11, lmi15, lmi20

SCENARIOS = ("uav-model-1", "uav-model-2")


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name in (*SCENARIOS, "uav-healthy"):
        for kind in ("nominal", "mujoco"):
            r = run_scenario(load_scenario(name), kind)
            out[name, kind] = (r, metrics_for(r))
    return out


# --- synthesis ---------------------------------------------------------------------------------
@pytest.mark.parametrize("model", [1, 2])
def test_lmis_met_and_coupled_error_converges(model):
    d = uav_composite_design(model, model_parameters(model)["decay"])
    c, g = d.certificate, d.gains
    p = model_parameters(model)
    # the numpy rechecks of (11), (15), (20) with the returned certificate
    assert np.linalg.eigvalsh(-lmi11(c["P1"], c["P1"] @ g["L1"], d.B1, d.B2, p["decay"], 1.0,
                                     p["lambda1"])).min() > 0
    assert np.linalg.eigvalsh(-lmi15(c["P2"], c["P2"] @ g["L2"], d.W, d.V, d.B1, d.B2, p["decay"],
                                     p["lambda2"])).min() > 0
    M20 = lmi20(c["X"], d.A, d.B1, d.B2, p["gamma"], p["eta"], p["sliding_decay"])
    assert np.linalg.eigvalsh(-0.5 * (M20 + M20.T)).min() > 0
    assert np.linalg.eigvalsh(c["X"]).min() > 1.0 - 1e-6  # the normalisation X >= I
    # the decay we add: the fault error pole L1 B1 <= -decay (measured -7.73 / -5.33)
    assert (g["L1"] @ d.B1).item() < -p["decay"]
    # (10): the coupled (e_w, e_F) matrix is Hurwitz, slower than nothing above -decay
    eig = c["coupled_eigs"][:, 0]
    assert eig.max() < -p["decay"] + 1e-3  # measured -4.00 (both models)
    # (20) with beta certifies the sliding motion's decay: measured -0.099 +- 0.155j, -0.065
    # (Model 1), -0.087 +- 0.162j, -0.062 (Model 2)
    assert c["sliding_eigs"][:, 0].max() < -p["sliding_decay"]
    assert d.margin > 0


def test_paper_gains_compared():
    """The printed L1 (magnitudes; both entries taken with B1's signs) gives L1 B1 = -1.50 with
    the recovered B1 in both models, a 0.67 s fault time constant; ours is faster by design."""
    for model, printed in ((1, [0.0, 9.9370, 0.0641, 0.0]), (2, [0.0, 13.4033, 0.0187, 0.0])):
        assert (np.array(printed) @ PAPER_B1).item() == pytest.approx(-1.50, abs=0.01)
        ours = uav_composite_design(model, model_parameters(model)["decay"]).gains["L1"]
        # LMI (11) with our decay: L1 B1 < -decay (measured -7.73, -5.33), 3.5-5x the paper's pole
        assert (ours @ PAPER_B1).item() < -model_parameters(model)["decay"] < -1.50
    # the printed L2 barely moves W: |L2 B2| = 0.038, 0.0072 (Model 1)
    L2 = np.array([[0.0, 0.9665, 0.0126, 0.0], [0.0, 0.1826, 0.0024, 0.0]])
    assert np.abs(L2 @ PAPER_B2).max() < 0.04


def test_bad_design_parameters_are_config_errors():
    m = design_model(1)
    with pytest.raises(ConfigError, match="decay = -1.0"):
        design_uav_composite(m, decay=-1.0)
    with pytest.raises(ConfigError, match="shapes"):
        design_uav_composite(dataclasses.replace(m, V=m.V[:, :1]))


def test_design_summary_is_printed_for_mjfault_design():
    out = design_summaries(load_scenario("uav-model-1"), "nominal")["fdo"]
    assert out["kind"] == "uav_fdo_do" and out["solver_status"] == "optimal"
    assert set(out["gains"]) == {"L1", "L2", "P3", "G", "H", "B1P3B1"}


# --- the observers are exact on their own model -------------------------------------------------
@pytest.mark.parametrize("name", SCENARIOS)
def test_noise_free_estimates_converge_on_the_design_model(name):
    scenario = load_scenario(name)
    scenario = copy.deepcopy(scenario)
    scenario["faults"] = [f for f in scenario["faults"] if f["name"] != "noise"]
    r = run_scenario(scenario, "nominal")
    w = r.t >= 13.0
    # measured max errors after 13 s: Model 1 |e_F| 1.6e-6, |e_d| 6.9e-4 (d reaches the plant
    # held over each 5 ms control period, the DO models it continuous); Model 2 0.094, 0.013
    eF = np.abs(r.faults_est["fdo/F"][w] - r.faults_true["F"][w]).max()
    ed = np.abs(r.disturbances_est["fdo/d"][w] - r.disturbances_true["d"][w]).max()
    if name == "uav-model-1":
        assert eF < 1e-5 and ed < 1.5e-3
    else:
        # e_F = -F'/(s - L1 B1) of (3): |0.5 j / (j + 5.33)| = 0.092, the measured 0.094
        assert 0.085 < eF < 0.12 and ed < 0.02


# --- the numbers -----------------------------------------------------------------------
def test_nominal_targets(runs):
    """Fault NRMSE <= 0.10 over [12, 30] s, disturbance NRMSE <= 0.15 over [2, 30] s."""
    measured = {"uav-model-1": (0.0039, 0.077), "uav-model-2": (0.068, 0.028)}
    for name in SCENARIOS:
        _, m = runs[name, "nominal"]
        f, d = m["faults"]["fdo/F"], m["disturbances"]["fdo/d"]
        assert f["window"] == [12.0, 30.0] and d["window"] == [2.0, 30.0]
        assert f["nrmse"] <= 0.10 and d["nrmse"] <= 0.15
        assert f["nrmse"] == pytest.approx(measured[name][0], rel=0.3)
        assert d["nrmse"] == pytest.approx(measured[name][1], rel=0.3)


def test_mujoco_numbers_beside_them(runs):
    """Reported, not targets: measured F / d NRMSE 0.019 / 0.21 (Model 1), 0.14 / 0.41 (Model 2).
    Model 2's gap is the gust acting through alpha (the physics), not through B2 (doc)."""
    measured = {"uav-model-1": (0.019, 0.206), "uav-model-2": (0.143, 0.412)}
    for name in SCENARIOS:
        _, m = runs[name, "mujoco"]
        f, d = m["faults"]["fdo/F"], m["disturbances"]["fdo/d"]
        assert f["nrmse"] == pytest.approx(measured[name][0], rel=0.3)
        assert d["nrmse"] == pytest.approx(measured[name][1], rel=0.3)


def test_states_bounded_and_sliding_variable_in_its_boundary_layer(runs):
    """|sigma| <= phi = 0.05 deg away from the fault onset transient ([2, 10) and [12, 30] s), largest
    over seeds 0-4 (this test runs seed 0):
    nominal measured 0.0032 / 0.0021 (Model 1), 0.0032 / 0.035 (Model 2); MuJoCo Model 1
    0.015 / 0.013; MuJoCo Model 2 leaves it (0.062 after 12 s, reported in the doc)."""
    x_trim = trim().x_paper
    for (name, kind), (r, _) in runs.items():
        sigma = r.controller_signals["sigma"]
        settled = ((r.t >= 2.0) & (r.t < 10.0)) | (r.t >= 12.0)
        # bounded: measured largest |x - x_trim| over all six runs (V m/s, alpha deg, q deg/s,
        # theta deg) 0.494, 1.118 (nominal Model 2), 3.004 (MuJoCo Model 2 at the fault onset),
        # 2.361 (nominal Model 2); + 25 %
        assert (np.abs(r.y_clean - x_trim).max(axis=0) < [0.62, 1.4, 3.76, 2.95]).all(), (name, kind)
        if (name, kind) == ("uav-model-2", "mujoco"):
            assert np.abs(sigma[settled]).max() < 0.077
        else:
            assert np.abs(sigma[settled]).max() <= 0.05, (name, kind)


def test_fault_tolerance_beats_the_smc_alone():
    """ftc = none (the same SMC with F^ = d^ = 0): the fault pulls the pitch away by 19 deg RMS
    over [12, 30] s on the nominal plant (measured 19.08 vs 0.67 deg with the estimates, the
    envelope's pitch bound lifted to see it whole); with the envelope, the SMC alone loses control
    (past 10 deg nose down: an upset) on both plants and the fault-tolerant SMC does not."""
    x_trim = trim().x_paper
    rms = {}
    for ftc in ("fault-disturbance", "none"):
        r = run_scenario(load_scenario("uav-model-1", [f"ftc={ftc}", "envelope.outputs.pitch=[-90.0, 90.0]"]),
                         "nominal")
        w = r.t >= 12.0
        rms[ftc] = float(np.sqrt(np.mean((r.y_clean[w, 3] - x_trim[3]) ** 2)))
    assert rms["fault-disturbance"] < 0.85 < 15.0 < rms["none"]
    for kind in ("nominal", "mujoco"):
        assert run_scenario(load_scenario("uav-model-1"), kind).status == "ok"
        with pytest.raises(LostControl, match="output pitch"):
            run_scenario(load_scenario("uav-model-1", ["ftc=none"]), kind)


@pytest.mark.parametrize("kind", ["nominal", "mujoco"])
@pytest.mark.parametrize("name", ["uav-healthy", "uav-model-2"])
def test_false_alarm_rate_on_held_out_healthy_seeds(kind, name):
    """Thresholds: 0.152 = 1.25 x the largest |F^| over [2, 30] s of uav-healthy, seeds 0-4, both
    plants (0.0192 nominal, 0.121 MuJoCo); Model 2's 0.27 = 1.25 x its largest over the
    fault-free [2, 10) s of uav-model-2, seeds 0-4 (0.0364, 0.215). Seeds 5 and 6 are held out."""
    for seed in (5, 6):
        m = metrics_for(run_scenario(load_scenario(name), kind, seed=seed))
        det = m["detection"]["fdo/F"]
        assert det["fault_free_samples"] > 1500 and det["false_alarm_rate"] <= 0.01


def test_fault_is_detected(runs):
    for name in SCENARIOS:
        for kind in ("nominal", "mujoco"):
            det = runs[name, kind][1]["detection"]["fdo/F"]
            assert det["detected_episodes"] == 1 and det["detection_delay_s"] < 0.1  # measured <= 0.03 s


# --- configuration errors ----------------------------------------------------------------------
def test_controller_and_observer_errors():
    with pytest.raises(ConfigError, match="ftc = 'sensor'.*uav_smc"):
        Session(load_scenario("uav-model-1", ["ftc=sensor"]), "nominal")
    with pytest.raises(ConfigError, match="observer = 'nope'"):
        Session(load_scenario("uav-model-1", ["controller.observer=nope"]), "nominal")
    with pytest.raises(ConfigError, match="'model' = 3"):
        Session(load_scenario("uav-model-1", ["observers.0.model=3"]), "nominal")
    with pytest.raises(ConfigError, match="acts_on.mujoco.gust"):
        Session(load_scenario("uav-model-1", ["disturbances.0.acts_on.mujoco={gust = 1.0}"]), "mujoco")
    with pytest.raises(ConfigError, match="exosystem shapes"):
        load_scenario("uav-model-1", ["disturbances.0.V=[[1.0]]"])
