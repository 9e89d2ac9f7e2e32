"""Metrics on small synthetic arrays whose answers are computed by hand."""

import json
import math

import numpy as np
import pytest

from mjfault.errors import ConfigError
from mjfault.metrics import compute_metrics, metrics_for
from mjfault.sim.result import SimResult

DT = 0.1


def grid(n):
    return np.arange(n) * DT


def run(t, ftrue, factive, fest, res=None, alarms=None, config=None, **kw):
    res = res or {}
    alarms = alarms or {}
    return compute_metrics(t, ftrue, factive, fest, res, alarms, config or {}, **kw)


def test_rmse_nrmse_peak_hand_computed():
    t = grid(5)
    f = np.array([0.0, 0.0, 2.0, 2.0, 2.0])
    fh = np.array([0.0, 1.0, 1.0, 2.0, 2.5])
    m = run(t, {"fa": f}, {"fa": f > 0}, {"obs/fa": fh})["faults"]["obs/fa"]
    # errors 0, 1, -1, 0, 0.5: sum of squares 2.25 over 5 samples
    assert m["rmse"] == pytest.approx(math.sqrt(2.25 / 5), rel=1e-15)
    assert m["nrmse"] == pytest.approx(math.sqrt(2.25 / 5) / 2.0, rel=1e-15)
    assert m["peak_abs_error"] == 1.0
    assert m["true_fault"] == "fa"
    assert m["window"] == [0.0, pytest.approx(0.4)]
    assert m["nan_samples"] == 0
    assert m["samples"] == 5


def test_window_and_nan_samples():
    t = grid(6)  # 0 .. 0.5
    f = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    fh = f + np.array([9.0, 0.3, np.nan, -0.4, 0.0, 9.0])
    cfg = {"window": [0.1, 0.4]}  # samples 1..4, both ends included
    m = run(t, {"fa": f}, {"fa": f > 0}, {"obs/fa": fh}, config=cfg)["faults"]["obs/fa"]
    assert m["samples"] == 4
    assert m["nan_samples"] == 1
    # finite errors 0.3, -0.4, 0.0
    assert m["rmse"] == pytest.approx(math.sqrt((0.09 + 0.16) / 3), rel=1e-14)
    assert m["nrmse"] == pytest.approx(math.sqrt((0.09 + 0.16) / 3) / 3.0, rel=1e-14)
    assert m["peak_abs_error"] == pytest.approx(0.4, rel=1e-14)


def test_convergence_time_into_band():
    t = grid(11)  # 0 .. 1.0
    f = np.linspace(0.0, 10.0, 11)  # range 10, band 0.1 -> |e| <= 1
    e = np.array([5.0, 3.0, 0.5, 2.0, 1.0, 0.9, -0.5, 0.2, -1.0, 0.0, 0.1])
    m = run(t, {"fa": f}, {"fa": f > 0}, {"obs/fa": f + e})["faults"]["obs/fa"]
    assert m["band_abs"] == pytest.approx(1.0)
    # last outside sample is k=3 (|e| = 2): converged from k=4, boundary 1.0 counts inside
    assert m["convergence_time_s"] == pytest.approx(0.4, abs=1e-12)
    # measured from the window start, not from t = 0
    m = run(t, {"fa": f}, {"fa": f > 0}, {"obs/fa": f + e},
            config={"window": [0.2, 1.0]})["faults"]["obs/fa"]
    assert m["band_abs"] == pytest.approx(0.1 * 8.0)  # range over samples 2..10
    # band 0.8: k=8 (|e| = 1) is outside -> converged from k=9, 0.9 - 0.2
    assert m["convergence_time_s"] == pytest.approx(0.7, abs=1e-12)
    # custom band
    m = run(t, {"fa": f}, {"fa": f > 0}, {"obs/fa": f + e}, config={"band": 0.35})
    # band 3.5: only k=0 (5.0) outside -> 0.1
    assert m["faults"]["obs/fa"]["convergence_time_s"] == pytest.approx(0.1, abs=1e-12)


def test_never_converges_and_nan_at_end():
    t = grid(4)
    f = np.array([0.0, 1.0, 1.0, 1.0])
    m = run(t, {"fa": f}, {"fa": f > 0}, {"obs/fa": f + [0, 0, 0, 0.5]})["faults"]["obs/fa"]
    assert m["convergence_time_s"] is None
    m = run(t, {"fa": f}, {"fa": f > 0}, {"obs/fa": f + [0, 0, 0, np.nan]})["faults"]["obs/fa"]
    assert m["convergence_time_s"] is None
    assert m["nan_samples"] == 1
    # already inside at the first sample -> 0
    m = run(t, {"fa": f}, {"fa": f > 0}, {"obs/fa": f.copy()})["faults"]["obs/fa"]
    assert m["convergence_time_s"] == 0.0
    assert m["rmse"] == 0.0


def test_constant_true_fault_and_healthy_run():
    t = grid(5)
    f = np.full(5, 2.0)
    fh = np.array([0.0, 1.0, 1.9, 2.1, 2.0])
    m = run(t, {"fa": f}, {"fa": np.ones(5, bool)}, {"obs/fa": fh})["faults"]["obs/fa"]
    assert m["true_range"] == 0.0
    # range 0: NRMSE and band fall back to max|f| = 2 (band * 2 = 0.2)
    assert m["nrmse_reference"] == "max_abs"
    assert m["nrmse"] == pytest.approx(m["rmse"] / 2.0, rel=1e-15)
    assert m["band_abs"] == pytest.approx(0.2)
    assert m["convergence_time_s"] == pytest.approx(0.2, abs=1e-12)
    assert m["rmse"] == pytest.approx(math.sqrt((4 + 1 + 0.01 + 0.01) / 5), rel=1e-14)

    # estimate of a fault the scenario does not have: true value 0
    m = run(t, {}, {}, {"obs/fb": np.array([0.0, 0.3, -0.4, 0.0, 0.0])})["faults"]["obs/fb"]
    assert m["true_fault"] is None
    assert m["rmse"] == pytest.approx(math.sqrt(0.25 / 5), rel=1e-14)
    assert m["nrmse"] is None and m["band_abs"] is None and m["convergence_time_s"] is None


def test_fault_window_override():
    t = grid(6)
    f = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    fh = np.array([3.0, 0.0, 0.0, 1.5, 1.0, 1.0])
    cfg = {"window": [0.0, 0.5], "fault_windows": {"fa": [0.3, 0.5]}}
    m = run(t, {"fa": f}, {"fa": f > 0}, {"obs/fa": fh}, config=cfg)
    fa = m["faults"]["obs/fa"]
    assert fa["window"] == [0.3, 0.5]
    assert fa["samples"] == 3
    assert fa["rmse"] == pytest.approx(math.sqrt(0.25 / 3), rel=1e-14)
    assert m["window"] == [0.0, 0.5]


def detection_case():
    # n = 20, dt = 0.1; episodes of fa at k = 3..6 and k = 12..14, fb active at 17..19
    n = 20
    t = grid(n)
    fa = np.zeros(n, bool)
    fa[3:7] = True
    fa[12:15] = True
    fb = np.zeros(n, bool)
    fb[17:] = True
    alarm = np.zeros(n, bool)
    alarm[1] = True  # false alarm before the first episode
    alarm[5:8] = True  # detects episode 1 at k=5 (delay 0.2), stays on one fault-free sample
    alarm[16] = True  # after episode 2 ended: late, episode 2 is missed
    alarm[18] = True  # during fb (not a fault-free sample)
    res = {"o/r": alarm.astype(float)}
    cfg = {"detection": [{"residual": "o/r", "fault": "fa", "threshold": 0.5}]}
    return t, fa, fb, alarm, res, cfg


def test_detection_delay_missed_far():
    t, fa, fb, alarm, res, cfg = detection_case()
    n = t.size
    m = run(t, {"fa": fa * 1.0, "fb": fb * 1.0}, {"fa": fa, "fb": fb}, {}, res,
            {"o/r": alarm}, cfg)["detection"]["o/r"]
    assert m["episodes"] == 2
    assert m["detected_episodes"] == 1
    assert m["missed_episodes"] == 1
    assert m["detection_delay_s"] == pytest.approx(0.2, abs=1e-12)
    # fault-free: fa (7 samples) inactive; fb is targeted by no residual, so
    # its samples count as fault-free -> 20 - 7 = 13
    assert m["fault_free_samples"] == 13
    # alarms on fault-free samples: k = 1, 7, 16, 18
    assert m["false_alarms"] == 4
    assert m["false_alarm_rate"] == pytest.approx(4 / 13, rel=1e-15)
    assert m["threshold"] == 0.5 and m["fault"] == "fa"
    assert n == 20


def test_detection_window_and_alarm_before_episode():
    t, fa, fb, alarm, res, cfg = detection_case()
    # an alarm raised before the episode and still on at its start is its own outcome: not a
    # detection with delay 0, not a miss (issue 25)
    alarm2 = alarm.copy()
    alarm2[10:13] = True
    cfg = dict(cfg, window=[1.0, 1.9])  # k = 10..19: only episode 2 starts inside
    m = run(t, {"fa": fa * 1.0}, {"fa": fa, "fb": fb}, {}, res, {"o/r": alarm2}, cfg)
    d = m["detection"]["o/r"]
    assert d["episodes"] == 1 and d["missed_episodes"] == 0 and d["detected_episodes"] == 0
    assert d["alarm_at_onset_episodes"] == 1
    assert d["detection_delay_s"] is None
    # fault-free samples in the window (fb is not targeted): k = 10, 11, 15..18
    # (t[19] = 19 * 0.1 lies just above 1.9) -> alarms at 10, 11, 16, 18
    assert d["fault_free_samples"] == 6
    assert d["false_alarm_rate"] == pytest.approx(4 / 6, rel=1e-15)
    # an alarm that rises at the episode's first sample is a detection with delay 0
    alarm3 = alarm.copy()
    alarm3[11], alarm3[12] = False, True
    d = run(t, {"fa": fa * 1.0}, {"fa": fa, "fb": fb}, {}, res, {"o/r": alarm3}, cfg)["detection"]["o/r"]
    assert (d["detected_episodes"], d["alarm_at_onset_episodes"], d["detection_delay_s"]) == (1, 0, 0.0)


def test_detection_no_fault_free_samples_and_absent_fault():
    n = 6
    t = grid(n)
    act = np.ones(n, bool)
    alarm = np.array([0, 0, 1, 1, 1, 1], bool)
    cfg = {"detection": [{"residual": "o/r", "fault": "fa", "threshold": 1.0}]}
    d = run(t, {"fa": act * 1.0}, {"fa": act}, {}, {"o/r": alarm * 2.0}, {"o/r": alarm},
            cfg)["detection"]["o/r"]
    assert d["fault_free_samples"] == 0 and d["false_alarm_rate"] is None
    # one episode covering the whole run, first alarm at k=2
    assert d["episodes"] == 1 and d["detection_delay_s"] == pytest.approx(0.2, abs=1e-12)
    # a healthy run: the fault does not exist -> no episodes, every sample fault-free
    d = run(t, {}, {}, {}, {"o/r": alarm * 2.0}, {"o/r": alarm}, cfg)["detection"]["o/r"]
    assert d["episodes"] == 0 and d["missed_episodes"] == 0
    assert d["detection_delay_s"] is None
    assert d["false_alarm_rate"] == pytest.approx(4 / 6, rel=1e-15)


def test_state_rmse():
    t = grid(4)
    x = np.array([[0.0, 1.0], [1.0, 1.0], [2.0, 1.0], [3.0, 1.0]])
    xh = x + np.array([[1.0, np.nan], [0.0, 0.5], [0.0, -0.5], [1.0, 0.0]])
    m = run(t, {}, {}, {}, state=x, state_est={"o": xh}, state_names=("p", "v"))
    assert m["states"]["o"]["p"] == pytest.approx(math.sqrt(2 / 4), rel=1e-15)
    assert m["states"]["o"]["v"] == pytest.approx(math.sqrt(0.5 / 3), rel=1e-15)


def test_result_is_strict_json_and_metrics_for():
    n = 10
    t = grid(n)
    f = np.zeros(n)
    res = SimResult(
        scenario="s", plant="mujoco", seed=1, physics_dt=0.01, control_dt=DT, t=t,
        state_names=("x",), state=np.zeros((n, 1)), output_names=(), y_clean=np.zeros((n, 0)),
        y_meas=np.zeros((n, 0)), input_names=(), u_cmd=np.zeros((n, 0)),
        u_applied=np.zeros((n, 0)), faults_true={"fa": f}, faults_active={"fa": f > 0},
        disturbances_true={}, faults_est={"o/fa": np.full(n, np.nan)},
        state_est={"o": np.full((n, 1), np.nan)}, residuals={"o/r": f},
        alarms={"o/r": f > 0},
        metrics_config={"detection": [{"residual": "o/r", "fault": "fa", "threshold": 1}]},
    )
    m = metrics_for(res)
    json.dumps(m, allow_nan=False)  # would raise on NaN
    assert m["faults"]["o/fa"]["rmse"] is None and m["faults"]["o/fa"]["nan_samples"] == n
    assert m["states"]["o"]["x"] is None
    assert m["detection"]["o/r"]["false_alarm_rate"] == 0.0


@pytest.mark.parametrize(
    "cfg, needle",
    [
        ({"windw": [0, 1]}, "windw"),
        ({"window": [1.0, 0.0]}, "t0 > t1"),
        ({"window": [0.0]}, "window"),
        ({"band": 0}, "band"),
        ({"band": "x"}, "band"),
        ({"fault_windows": {"fa": [0, "a"]}}, "fault_windows.fa"),
        ({"detection": [{"residual": "o/zz", "fault": "fa", "threshold": 1}]}, "o/zz"),
        ({"detection": [{"residual": "o/r", "fault": "fa"}]}, "threshold"),
        ({"detection": [{"residual": "o/r", "fault": "fa", "threshold": 1, "x": 2}]}, "'x'"),
        ({"detection": [{"residual": "o/r", "fault": "fa", "threshold": math.nan}]}, "threshold"),
    ],
)
def test_bad_config_raises(cfg, needle):
    t = grid(3)
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[")):
        run(t, {"fa": np.zeros(3)}, {"fa": np.zeros(3, bool)}, {"o/fa": np.zeros(3)},
            {"o/r": np.zeros(3)}, {"o/r": np.zeros(3, bool)}, cfg)


def test_bad_shapes_raise():
    t = grid(3)
    with pytest.raises(ConfigError, match="faults_est/o/fa"):
        run(t, {}, {}, {"o/fa": np.zeros(4)})
    with pytest.raises(ConfigError, match="'<observer>/<fault>'"):
        run(t, {}, {}, {"fa": np.zeros(3)})


def test_disturbance_and_output_estimates_hand_computed():
    t = grid(6)  # 0.0 .. 0.5
    d = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    y = np.column_stack([np.zeros(6), d])
    est_y = d + np.array([9.0, 0.0, 0.1, -0.2, 9.0, 0.3])
    m = run(t, {}, {}, {}, config={"disturbance_windows": {"d": [0.1, 0.35]},
                                   "output_windows": {"r": [[0.1, 0.15], [0.3, 0.5]]}},
            disturbances_true={"d": d}, disturbances_est={"o/d": d + 0.5, "o/xi": d},
            outputs_est={"o/r": est_y}, y_clean=y, output_names=("q", "r"))
    dist = m["disturbances"]["o/d"]
    assert dist["window"] == [0.1, 0.35] and dist["rmse"] == pytest.approx(0.5, rel=1e-14)
    assert dist["nrmse"] == pytest.approx(0.25, rel=1e-14)  # range 2 over the window
    assert "o/xi" not in m["disturbances"]  # no true xi: left out
    out = m["outputs"]["o/r"]
    # windows pick samples 1 and 3, 4, 5: errors 0, -0.2, 9, 0.3
    assert out["samples"] == 4 and out["max_abs_error"] == pytest.approx(9.0)
    assert out["rmse"] == pytest.approx(math.sqrt((0.04 + 81 + 0.09) / 4), rel=1e-14)
    with pytest.raises(ConfigError, match="no output 'v'"):
        run(t, {}, {}, {}, outputs_est={"o/v": est_y}, y_clean=y, output_names=("q", "r"))
    with pytest.raises(ConfigError, match="output_windows"):
        run(t, {}, {}, {}, config={"output_windows": {"r": "soon"}})


def test_tracking_on_an_output_with_boolean_modes():
    from mjfault.metrics_config import validate_config

    cfg = validate_config({"tracking": {"output": "lateral_deviation", "periods": [[0, 1]],
                                        "modes": [False, True]}})
    assert cfg["tracking"]["output"] == "lateral_deviation" and cfg["tracking"]["modes"] == [False, True]
    with pytest.raises(ConfigError, match="exactly one of state, output"):
        validate_config({"tracking": {"output": "a", "state": "b", "periods": [[0, 1]], "modes": ["none", "sensor"]}})
    with pytest.raises(ConfigError, match="distinct"):
        validate_config({"tracking": {"output": "a", "periods": [[0, 1]], "modes": [True, True]}})


def test_detection_threshold_per_plant_kind():
    from mjfault.kinds import per_plant_value
    from mjfault.metrics_config import validate_config

    cfg = validate_config({"detection": [{"residual": "o/r", "fault": "f",
                                          "threshold": {"nominal": 0.1, "mujoco": 0.4}}]})
    thr = cfg["detection"][0]["threshold"]
    assert per_plant_value(thr, "nominal") == 0.1 and per_plant_value(thr, "mujoco") == 0.4
    assert per_plant_value(0.2, "mujoco") == 0.2
    for bad in ({"nominal": 0.1}, {"nominal": 0.1, "mujoco": "x"}, {"nominal": 0.1, "mujoco": 1, "real": 2}):
        with pytest.raises(ConfigError, match="threshold"):
            validate_config({"detection": [{"residual": "o/r", "fault": "f", "threshold": bad}]})


def test_auc_counts_every_sample_of_an_episode_against_an_independent_rank_statistic():
    """Issue 25: each episode's last sample counts (it was dropped); checked against scipy's
    Mann-Whitney U on the same positives and negatives."""
    from scipy.stats import mannwhitneyu

    rng = np.random.default_rng(4)
    n = 400
    t = grid(n)
    active = np.zeros(n, bool)
    active[100:160] = True
    active[300:311] = True
    residual = rng.normal(size=n) + 1.5 * active
    residual[159] = residual[310] = 50.0  # the episodes' last samples: the largest values
    cfg = {"detection": [{"residual": "o/r", "fault": "fa", "threshold": 1.0}]}
    d = run(t, {"fa": active * 1.0}, {"fa": active}, {}, {"o/r": residual}, {"o/r": residual > 1.0},
            cfg)["detection"]["o/r"]
    u = mannwhitneyu(residual[active], residual[~active], alternative="two-sided").statistic
    assert d["auc"] == pytest.approx(u / (active.sum() * (~active).sum()), rel=1e-15)
