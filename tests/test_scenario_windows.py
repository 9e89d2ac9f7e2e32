"""Every shipped fault scenario scores false alarms and detection delay.

The false-alarm rate needs fault-free samples inside the metrics window and the
detection delay needs an episode whose onset lies in it (``mjfault.metrics``: an
episode belongs to the window by its first sample). Both follow from the fault tables
alone, so this reads them through the injector the runner uses, on each plant kind,
without simulating; a scenario with triggered faults, whose episodes follow the run's own
signals, is simulated and read from its recorded ground truth.
"""

import numpy as np
import pytest

from mjfault.config import load_scenario, plant_options_for, scenario_names
from mjfault.faults.injector import FaultInjector
from mjfault.plants import make_plant

CASES = [(name, kind) for name in scenario_names() for kind in ("nominal", "mujoco")
         if load_scenario(name)["metrics"].get("detection")]


def _timeline(name, kind):
    scenario = load_scenario(name)
    plant = make_plant(scenario["plant"], kind, scenario["physics_dt"], **plant_options_for(scenario, kind))
    injector = FaultInjector(scenario["faults"], name, input_names=plant.input_names,
                             output_names=plant.output_names, plant=plant, plant_kind=kind)
    t = np.arange(int(round(scenario["duration"] / scenario["control_dt"])) + 1) * scenario["control_dt"]
    t0, t1 = scenario["metrics"].get("window", (t[0], t[-1]))
    episodes = {f.name: (f.episode[0] <= t) & (t < f.episode[1]) for f in injector.faults}
    if injector.triggered:
        from mjfault.sim.runner import Session

        episodes = dict(Session(scenario, kind).run().faults_active)
    return scenario, t, (t0 <= t) & (t <= t1), episodes


def test_the_fault_scenarios_are_all_checked():
    assert {name for name, _ in CASES} >= {
        "flexible-link-paper", "hydraulic-slider-combined", "car-4ws-faults-apart-dry",
        "car-lane-keeping-sensor-faults", "uav-model-1"}


@pytest.mark.parametrize("name, kind", CASES)
def test_window_has_fault_free_samples_and_every_onset(name, kind):
    scenario, t, in_window, episodes = _timeline(name, kind)
    targeted = sorted({d["fault"] for d in scenario["metrics"]["detection"]} & set(episodes))
    faulty = np.logical_or.reduce([episodes[f] for f in targeted]) if targeted else np.zeros_like(t, bool)
    # the thinnest today: lane keeping's 0.5 s before its sensor faults, 50 samples
    assert (in_window & ~faulty).sum() > 0, "no fault-free sample: false alarms are never scored"
    for fault in targeted:
        active = episodes[fault]
        onsets = np.flatnonzero(active & ~np.r_[False, active[:-1]])
        assert any(in_window[k] for k in onsets), f"no episode of {fault} starts inside the window"
