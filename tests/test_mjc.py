"""MuJoCo's C functions called from compiled code (mjfault.plants.mjc): the compiled period is
the Python loop bit for bit, for a single run and for a batch, and it calls the library the
bindings loaded, not a second copy."""

import sys

import pytest

from mjfault.config import load_scenario
from mjfault.plants import mjc
from mjfault.sim.batch import BatchSession
from mjfault.sim.runner import Session

from test_batch import assert_same_run, single_or_partial, with_gust

# every plant with per-step physics (a kernel); the flexible link has none
SCENARIOS = ["car-4ws-faults-apart-dry", "hydraulic-slider-combined", "uav-model-1"]

needs_functions = pytest.mark.skipif(mjc.FUNCTIONS is None, reason="MuJoCo's library is not reachable "
                                     "from compiled code on this platform (the plants keep the Python loop)")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/maps")
def test_the_functions_are_those_of_the_bindings_library():
    assert mjc.FUNCTIONS is not None and len(mjc.FUNCTIONS) == 6 and all(mjc.FUNCTIONS > 0)
    with open("/proc/self/maps") as f:
        paths = {line.split()[-1] for line in f if "libmujoco" in line}
    assert len(paths) == 1  # RTLD_NOLOAD found the loaded copy; nothing loaded a second one


@needs_functions
@pytest.mark.parametrize("name", SCENARIOS)
def test_a_compiled_period_is_the_python_loop(name, monkeypatch):
    scenario = load_scenario(name, duration=1.0)
    compiled = Session(scenario, "mujoco", seed=3)
    assert compiled.plant.advance_args()  # this run takes the compiled period
    compiled = compiled.run()
    monkeypatch.setattr(mjc, "FUNCTIONS", None)
    python = Session(scenario, "mujoco", seed=3)
    assert python.plant.advance_args() == ()  # and this one the Python loop
    assert_same_run(compiled, python.run())


@needs_functions
@pytest.mark.parametrize("name", SCENARIOS)
def test_the_compiled_batch_engine_is_the_mujoco_batch_engine(name, monkeypatch):
    cells = [(load_scenario(name, duration=0.5), seed) for seed in (0, 4, 9)]
    compiled = BatchSession(cells=cells, plant_kind="mujoco", threads=2)
    assert compiled.engine == "compiled"
    compiled = compiled.run()
    monkeypatch.setattr(mjc, "FUNCTIONS", None)
    other = BatchSession(cells=cells, plant_kind="mujoco", threads=2)
    assert other.engine == "mujoco.batch"
    for a, b in zip(compiled, other.run()):
        assert_same_run(a, b)


@needs_functions
def test_a_batch_with_run_by_run_control_runs_alone_and_stops_a_diverging_run_alone():
    base = load_scenario("car-4ws-faults-apart-dry", ["ftc=reallocation"], duration=0.5)
    cells = [(base, 0), (with_gust(base), 0), (base, 1)]
    batch = BatchSession(cells=cells, plant_kind="mujoco")
    assert batch.engine == "run by run: its control runs run by run" and batch.physics is None
    results = batch.run()
    for (scenario, seed), got in zip(cells, results):
        assert_same_run(got, single_or_partial(scenario, seed))
    assert "mjWARN_BADQACC" in results[1].status_message
    assert results[0].status == results[2].status == "ok"
