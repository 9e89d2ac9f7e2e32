"""Faults that start and stop on conditions (mjfault/faults/triggers.py): the conditions'
semantics, the checks of the file, the ground truth following the firing, and batches."""

import copy
import math

import numpy as np
import pytest

import mjfault
from mjfault.config import load_scenario
from mjfault.errors import ConfigError
from mjfault.faults.triggers import Condition
from mjfault.sim.batch import BatchSession
from mjfault.sim.runner import Session

TRIGGERED = ("hydraulic-slider-triggered", "car-lane-keeping-triggered", "uav-triggered",
             "flexible-link-triggered")


def comparison_run(spec, xs, dt=0.1):
    """What a condition says at each instant k when the signal read at k is xs[k]."""
    cond = Condition(spec, "test")
    for part in cond.parts:
        part.bind(lambda k: xs[k], dt)
    out = []
    for k in range(len(xs)):
        cond.update(k)
        out.append(cond.holds)
    return out


def test_a_comparison_with_a_dwell_holds_once_it_has_been_on_that_long():
    xs = [0, 1, 1, 1, 0, 1, 1, 1, 1]
    # for = 0.2 s at dt = 0.1 s: on at three consecutive instants
    assert comparison_run({"signal": "state.x", "above": 0.5, "for": 0.2}, xs) == [
        False, False, False, True, False, False, False, True, True]
    assert comparison_run({"signal": "state.x", "above": 0.5}, xs) == [x > 0.5 for x in xs]


def test_hysteresis_keeps_a_comparison_on_until_the_release_level():
    xs = [0.0, 0.3, 0.15, 0.12, 0.05, 0.15, 0.3]
    plain = comparison_run({"signal": "state.x", "above": 0.2}, xs)
    held = comparison_run({"signal": "state.x", "above": 0.2, "release": 0.1}, xs)
    assert plain == [False, True, False, False, False, False, True]
    assert held == [False, True, True, True, False, False, True]
    below = comparison_run({"signal": "state.x", "below": 0.1, "release": 0.2}, [0.3, 0.05, 0.15, 0.25, 0.15])
    assert below == [False, True, True, False, False]


def test_a_band_a_flag_and_a_list_of_conditions():
    assert comparison_run({"signal": "time", "between": [1.0, 3.0]}, [0.0, 1.0, 2.0, 3.0]) == [
        False, True, True, False]
    assert comparison_run({"signal": "alarm.o/r"}, [False, True, False]) == [False, True, False]
    both = [{"signal": "state.x", "above": 0.0}, {"signal": "state.y", "above": 0.0}]
    cond = Condition(both, "test")
    xs, ys = [1, 1, -1], [-1, 1, 1]
    cond.parts[0].bind(lambda k: xs[k], 0.1)
    cond.parts[1].bind(lambda k: ys[k], 0.1)
    got = []
    for k in range(3):
        cond.update(k)
        got.append(cond.holds)
    assert got == [False, True, False]


def hydraulic(trigger, profile=None, duration=6.0, **fault):
    """hydraulic-slider-actuator-fault with its fault triggered (nominal: fast and noise-driven)."""
    d = copy.deepcopy(load_scenario("hydraulic-slider-actuator-fault", duration=duration))
    f = d["faults"][0]
    for key in ("start", "end"):
        f.pop(key)
    f["profile"] = profile or {"kind": "step", "value": 1.5e4}
    f["trigger"] = trigger
    f.update(fault)
    return d


def windows(active, t):
    """[onset, stop) of each run of True in ``active`` (stop None at the end)."""
    a = np.r_[False, active, False].astype(int)
    starts, stops = np.flatnonzero(np.diff(a) == 1), np.flatnonzero(np.diff(a) == -1)
    return [(t[s], t[e] if e < len(t) else None) for s, e in zip(starts, stops)]


def test_a_time_band_with_delay_and_duration_acts_on_exactly_those_instants():
    d = hydraulic({"start": {"signal": "time", "between": [1.0, 5.0]}, "delay": 0.5, "duration": 1.0})
    s = Session(d, "nominal")
    r = s.run()
    dt = d["control_dt"]
    k = np.arange(len(r.t))
    expected = (k >= round(1.5 / dt)) & (k < round(2.5 / dt))
    np.testing.assert_array_equal(r.faults_active["fa"], expected)
    assert s.triggers() == {"fa": [{"fired_s": r.t[round(1.0 / dt)], "onset_s": r.t[round(1.5 / dt)],
                                    "stop_s": r.t[round(2.5 / dt)]}]}
    # the fault acts exactly then: the applied pressure is the command plus 15 kPa
    diff = r.u_applied[:, 0] - r.u_cmd[:, 0]
    np.testing.assert_array_equal(diff != 0, expected)
    assert np.allclose(diff[expected], 1.5e4, rtol=1e-9)


def test_a_profile_runs_from_each_episodes_onset():
    ramp = {"kind": "ramp", "slope": 1e4}
    d = hydraulic({"start": {"signal": "time", "between": [2.0, 3.0]}, "stop": "release"}, ramp)
    r = Session(d, "nominal").run()
    on = r.faults_active["fa"]
    onset = r.t[np.flatnonzero(on)[0]]
    assert onset == r.t[round(2.0 / d["control_dt"])]
    np.testing.assert_allclose(r.faults_true["fa"][on], 1e4 * (r.t[on] - onset), rtol=0, atol=1e-6)
    assert r.faults_true["fa"][on][0] == 0.0


def test_the_signals_are_those_of_the_previous_instant():
    """A trigger at t_k reads what was recorded at t_{k-1}: it fires one instant after the
    measured position first crossed its level (and that instant is the fault's onset)."""
    d = hydraulic({"start": {"signal": "output_measured.position", "above": 0.02}})
    s = Session(d, "nominal")
    r = s.run()
    first = np.flatnonzero(r.y_meas[:, 0] > 0.02)[0]
    assert s.triggers()["fa"][0]["fired_s"] == r.t[first + 1]
    assert np.flatnonzero(r.faults_active["fa"])[0] == first + 1


def test_a_rearmed_trigger_starts_a_new_episode_with_its_own_onset_value():
    """A lock holds the command at each episode's own onset; the ground truth has one episode
    per firing, and the detection metrics count them."""
    d = hydraulic({"start": {"signal": "output_measured.position", "above": 0.025, "release": 0.02,
                             "for": 0.1}, "duration": 1.0, "rearm": True}, duration=15.0)
    f = d["faults"][0]
    f.update(kind="lock")
    f.pop("profile")
    d.pop("envelope")  # (a locked pressure overshoots the end stops: the nominal ODE has none)
    s = Session(d, "nominal")
    r = s.run()
    firings = s.triggers()["fa"]
    assert len(firings) == 3
    got = windows(r.faults_active["fa"], r.t)
    assert got == [(e["onset_s"], e["stop_s"]) for e in firings]
    held = [r.u_applied[np.flatnonzero(r.t == e["onset_s"])[0], 0] for e in firings]
    assert len(set(held)) == 3  # each episode locked the command at its own onset
    for e, value in zip(firings, held):
        on = (r.t >= e["onset_s"]) & (r.t < e["stop_s"])
        assert np.all(r.u_applied[on, 0] == value)
    from mjfault.metrics import metrics_for

    t0 = d["metrics"]["window"][0]  # (the metrics count the episodes with an onset in their window)
    assert metrics_for(r)["detection"]["smo/fa"]["episodes"] == sum(e["onset_s"] >= t0 for e in firings) == 2


def test_a_triggered_parameter_fault_changes_its_field_in_every_episode_and_restores_it():
    healthy_scenario = load_scenario("hydraulic-slider-healthy", duration=15.0)
    d = copy.deepcopy(healthy_scenario)
    d["faults"].append({"name": "stiction", "port": "parameter", "kind": "set", "element": "nominal",
                        "target": "coulomb_friction", "field": "value", "value": 2000.0,
                        "trigger": {"start": {"signal": "output_clean.position", "above": 0.02},
                                    "duration": 0.5, "rearm": True}})
    s = Session(d, "nominal")
    original = s.plant.get_parameter("nominal", "coulomb_friction", "value").copy()
    healthy = Session(healthy_scenario, "nominal").run()
    seen = []
    s.reset()
    while s.step():  # the field as each instant's physics saw it
        seen.append(s.plant.get_parameter("nominal", "coulomb_friction", "value")[0])
    r = s.result()
    firings = s.triggers()["stiction"]
    assert len(firings) >= 2
    assert s.injection()["stiction"]["acted"]
    changed = np.array(seen) == 2000.0
    np.testing.assert_array_equal(changed, r.faults_active["stiction"][:len(seen)])
    first = np.flatnonzero(changed)[0]
    np.testing.assert_array_equal(r.state[:first + 1], healthy.state[:first + 1])
    assert not np.array_equal(r.state, healthy.state)
    assert np.array_equal(s.plant.get_parameter("nominal", "coulomb_friction", "value"), original)


def test_a_trigger_on_another_faults_onset_and_on_an_alarm():
    d = hydraulic({"start": {"signal": "time", "between": [1.0, 3.0]}, "stop": "release"})
    d["faults"].append({"name": "fp", "port": "sensor", "kind": "bias", "channels": ["position"],
                        "profile": {"kind": "step", "value": 0.005},
                        "trigger": {"start": {"signal": "fault_active.fa"}, "delay": 0.2, "duration": 0.5}})
    d["faults"].append({"name": "fv", "port": "sensor", "kind": "bias", "channels": ["velocity"],
                        "profile": {"kind": "step", "value": 0.005},
                        "trigger": {"start": {"signal": "alarm.smo/fa"}, "duration": 0.5}})
    s = Session(d, "nominal")
    r = s.run()
    got = s.triggers()
    dt = d["control_dt"]
    # fa acts from t_k = 1.0; fp reads fa's episode one instant late, then waits 0.2 s
    assert got["fp"][0]["fired_s"] == r.t[round(1.0 / dt) + 1]
    assert got["fp"][0]["onset_s"] == r.t[round(1.2 / dt) + 1]
    alarm = r.alarms["smo/fa"]
    first_alarm = np.flatnonzero(alarm)[0]
    assert got["fv"][0]["fired_s"] == r.t[first_alarm + 1]


@pytest.mark.parametrize("trigger, needle", [
    ({"start": {"signal": "state.position", "above": 1.0}, "then": 1}, "unknown key 'then'"),
    ({}, "missing key 'start'"),
    ({"start": {"signal": "sensors.position", "above": 1.0}}, "unknown group 'sensors'"),
    ({"start": {"signal": "state.position"}}, "needs exactly one of 'above', 'below', 'between'"),
    ({"start": {"signal": "alarm.smo/fa", "above": 1.0}}, "is a 0/1 flag"),
    ({"start": {"signal": "state.position", "above": 1.0, "release": 2.0}}, "key 'release' = 2.0 must be <= 1"),
    ({"start": {"signal": "time", "between": [3.0, 1.0]}}, "between[1]"),
    ({"start": {"signal": "time", "above": 1.0}, "stop": "later"}, "allowed: \"release\" or a condition"),
    ({"start": {"signal": "time", "above": 1.0}, "stop": "release", "duration": 1.0}, "at most one of them"),
    ({"start": {"signal": "time", "above": 1.0}, "delay": -1.0}, "key 'delay' = -1.0 must be >= 0"),
    ({"start": {"signal": "time", "above": 1.0}, "rearm": "yes"}, "key 'rearm' = 'yes'"),
    ({"start": {"signal": "fault_active.fa"}}, "is this fault's own"),
    ({"start": {"signal": "state.altitude", "above": 1.0}}, "no state 'altitude' on the nominal plant"),
    ({"start": {"signal": "alarm.uio/fp"}}, "no alarm 'uio/fp'"),
])
def test_a_bad_trigger_is_a_one_line_error_naming_its_key(trigger, needle):
    d = hydraulic(trigger)
    d["metrics"]["detection"] = [x for x in d["metrics"]["detection"] if x["residual"] == "smo/fa"]
    with pytest.raises(ConfigError) as info:
        Session(d, "nominal")
    message = str(info.value)
    assert needle in message and "\n" not in message
    assert "faults[0]" in message


def test_a_trigger_does_not_go_with_start_end_episode_or_shift():
    for key, value in (("start", 1.0), ("end", 2.0), ("episode", [1.0, 2.0]), ("shift", 0.5)):
        d = hydraulic({"start": {"signal": "time", "above": 1.0}}, **{key: value})
        with pytest.raises(ConfigError, match=f"key '{key}' = .* with a 'trigger'"):
            Session(d, "nominal")


def test_load_checks_a_trigger_as_deeply_as_a_run(tmp_path):
    with pytest.raises(ConfigError, match="no output_measured 'y_Z'"):
        mjfault.load("car-lane-keeping-triggered", **{"faults.0.trigger.start.signal": "output_measured.y_Z"})
    scenario = mjfault.load("hydraulic-slider-triggered", **{"faults.0.trigger.delay": 0.25})
    assert scenario.resolved()["faults"][0]["trigger"]["delay"] == 0.25


@pytest.mark.parametrize("name", TRIGGERED)
def test_each_shipped_triggered_scenario_fires_and_its_truth_follows(name):
    for kind in ("nominal", "mujoco"):
        run = mjfault.run(name, plant=kind)
        assert run.status == "ok", (kind, run.status_message)
        fired = run.metrics["triggers"]
        assert fired and all(fired.values()), (kind, fired)
        for fault, firings in fired.items():
            got = windows(run.faults_active[fault], run.t)
            assert got == [(e["onset_s"], e["stop_s"]) for e in firings], (kind, fault)
            assert run.metrics["injection"][fault]["acted"]


# cells long enough for every trigger of the scenario to fire (the firing times of each run)
BATCH_CASES = {"hydraulic-slider-triggered": 9.0, "car-lane-keeping-triggered": 8.0, "uav-triggered": 17.0,
               "flexible-link-triggered": 9.0}


@pytest.mark.parametrize("name", TRIGGERED)
def test_a_batch_of_triggered_runs_is_each_single_run_bit_for_bit(name):
    base = load_scenario(name, duration=BATCH_CASES[name])
    knob = {"hydraulic_slider": ("coulomb_friction", 5.0), "bicycle_car": ("mass", 1.2),
            "uav_longitudinal": ("mass", 1.1), "flexible_link": ("link_mass", 0.9)}[base["plant"]]
    other = load_scenario(name, duration=BATCH_CASES[name], values={f"mismatch.{knob[0]}": knob[1]})
    cells = [(base, 0), (base, 5), (other, 3)]
    batch = BatchSession(cells=cells, plant_kind="mujoco")
    assert batch.control.startswith("run by run: ") and "trigger" in batch.control
    results = batch.run()
    fired = []
    for (scenario, seed), got in zip(cells, results):
        s = Session(scenario, "mujoco", seed=seed)
        want = s.run()
        for group in ("state", "y_meas", "u_applied"):
            np.testing.assert_array_equal(getattr(got, group), getattr(want, group), strict=True)
        for fault in want.faults_active:
            np.testing.assert_array_equal(got.faults_active[fault], want.faults_active[fault])
            np.testing.assert_array_equal(got.faults_true[fault], want.faults_true[fault])
        fired.append(any(want.faults_active[f].any() for f in s.triggers()))
    assert fired[:2] == [True, True]  # (the cells are long enough for the scenario's firings)


def test_a_disabled_triggered_fault_never_fires():
    d = hydraulic({"start": {"signal": "time", "above": 1.0}}, enabled=False)
    s = Session(d, "nominal")
    r = s.run()
    assert not r.faults_active["fa"].any() and s.triggers() == {}
    assert math.isinf(s.injector.faults[0].start)


def test_the_readmes_trigger_is_the_shipped_lane_keeping_one():
    import re
    import tomllib
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = re.search(r"```toml\n\s*(\[faults\.trigger\].*?)```", text, re.S).group(1)
    block = re.sub(r"(?m)^\s+", "", block)
    readme = tomllib.loads(block)["faults"]["trigger"]
    assert readme == load_scenario("car-lane-keeping-triggered")["faults"][0]["trigger"]


def test_a_rearmed_band_fires_again_after_a_one_instant_dip_and_a_stop_dwell_counts_from_the_onset():
    """Review findings: stop = "release" with rearm missed the episode after a one-instant dip;
    a stop condition's dwell could be met before the onset."""
    from mjfault.faults.triggers import Trigger

    class Fault:
        start = end = math.inf
        episode = (math.inf, math.inf)

        def restart(self):
            pass

    def active(spec, signals, dt=0.1):
        trigger, fault = Trigger(spec, "test", "f"), Fault()
        trigger.bind(lambda c: (lambda k: signals[c.name][k]), tuple(k * dt for k in range(len(signals["a"]))), dt)
        trigger.reset(fault)
        out = []
        for k in range(len(signals["a"])):
            trigger.update(k, fault)
            out.append(int(fault.start <= k * dt < fault.end))
        return "".join(map(str, out))

    a = [int(c) for c in "011011111000"]
    spec = {"start": {"signal": "state.a", "above": 0.5}, "stop": "release", "rearm": True}
    assert active(spec, {"a": a}) == "011011111000"
    b = [1] * 12
    spec = {"start": {"signal": "state.a", "above": 0.5}, "delay": 0.5,
            "stop": {"signal": "state.b", "above": 0.5, "for": 0.3}}
    # onset at instant 6 (fired at 1, 5 instants of delay); the stop's 0.3 s dwell from there: 4 instants on
    assert active(spec, {"a": a, "b": b}) == "000000111100"


def test_a_batch_whose_first_run_has_no_trigger_still_runs_run_by_run():
    from mjfault.faults.injector import healthy_twin

    scenario = load_scenario("hydraulic-slider-triggered", duration=2.0)
    cells = [(healthy_twin(scenario), 0), (scenario, 0)]
    batch = BatchSession(cells=cells, plant_kind="mujoco")
    assert batch.control.startswith("run by run: run 1: fault 'fa' starts on a trigger")
    got = batch.run()[1]
    want = Session(scenario, "mujoco", seed=0).run()
    assert want.faults_active["fa"].any()
    np.testing.assert_array_equal(got.faults_active["fa"], want.faults_active["fa"])
    np.testing.assert_array_equal(got.state, want.state)


def test_a_disabled_triggered_faults_signals_are_checked_too():
    d = hydraulic({"start": {"signal": "state.altitude", "above": 1.0}}, enabled=False)
    with pytest.raises(ConfigError, match="no state 'altitude'"):
        Session(d, "nominal")


def test_a_dropped_sample_never_holds_a_latched_comparison_on():
    xs = [0.0, 0.3, float("nan"), 0.15]
    assert comparison_run({"signal": "output_measured.x", "above": 0.2, "release": 0.1}, xs) == [
        False, True, False, False]
