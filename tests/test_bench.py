"""The speed benchmarks' contract: their JSON documents and the scipy peer's closed loop.

No timing is asserted here (the speed goals live in benchmarks/, measured on
a quiet machine); what is asserted is that each document holds what the
READMEs quote, computed from its own numbers, and that the peer is the same
closed loop as the pipeline. The package's benchmark (``mjfault.bench``)
times only what the package owns; the peer and its side-by-side comparison
live in benchmarks/, which is not installed and is imported here by path.
"""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from mjfault import bench
from mjfault.config import load_scenario
from mjfault.errors import ConfigError
from mjfault.pipeline import run_and_write

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
if str(BENCHMARKS) not in sys.path:
    sys.path.insert(0, str(BENCHMARKS))
import flexible_link_peer as peer_bench  # noqa: E402
from peers import flexible_link_solve_ivp as peer_mod  # noqa: E402

SHORT = 0.3  # s: 3000 physics steps, 301 control instants
PIPELINE_MEASUREMENTS = ("bare_mj_step", "pipeline_mujoco", "pipeline_nominal")


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    doc, path = bench.run_benchmark("flexible-link-paper", out, duration=SHORT, repeats=1)
    return doc, path, out


@pytest.fixture(scope="module")
def short_peer_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench-peer")
    doc, path = peer_bench.run_peer_benchmark("flexible-link-paper", out, duration=SHORT, repeats=1)
    return doc, path, out


@pytest.mark.parametrize("fixture, file_name", [
    ("short_run", "flexible-link-paper.json"),
    ("short_peer_run", "flexible-link-paper.solve_ivp.json"),
])
def test_document_is_written_atomically_and_matches_the_return_value(fixture, file_name, request):
    doc, path, out = request.getfixturevalue(fixture)
    assert path == out / file_name
    assert json.loads(path.read_text()) == json.loads(json.dumps(doc))
    assert sorted(p.name for p in out.iterdir()) == [file_name]  # no temp left


def _check_structure(doc, measurements):
    assert doc["scenario"] == "flexible-link-paper"
    assert math.isclose(doc["duration"], SHORT, rel_tol=1e-12)
    assert doc["physics_dt"] == 1e-4 and doc["control_dt"] == 1e-3 and doc["repeats"] == 1
    assert "observers.1.enabled=false" in doc["overrides"]  # the Kalman baseline is off
    assert {"platform", "cpu_count", "python"} <= set(doc["machine"])
    assert {"mjfault", "mujoco", "numpy", "rerun_sdk", "python", "scipy"} <= set(doc["versions"])
    assert set(doc["measurements"]) == set(measurements)
    for name, m in doc["measurements"].items():
        assert len(m["times_s"]) == 1 and m["times_s"][0] > 0, name
        assert m["median_s"] == m["best_s"] and math.isclose(m["median_s"], m["times_s"][0], abs_tol=1e-6)
        assert math.isclose(m["realtime_factor"]["median"], SHORT / m["median_s"], rel_tol=1e-9)
    for name in PIPELINE_MEASUREMENTS:
        m = doc["measurements"][name]
        assert m["physics_steps"] == 3000
        assert math.isclose(m["steps_per_s"]["median"], 3000 / m["median_s"], rel_tol=1e-12)
    assert doc["measurements"]["pipeline_mujoco"]["control_steps"] == 301


def test_document_structure(short_run):
    doc, _, _ = short_run
    # The package measures only what it owns: no peer in its document.
    assert bench.MEASUREMENTS == PIPELINE_MEASUREMENTS
    _check_structure(doc, bench.MEASUREMENTS)
    assert "agreement" not in doc and "peer_constants" not in doc


def test_peer_document_structure(short_peer_run):
    doc, _, _ = short_peer_run
    assert peer_bench.MEASUREMENTS == PIPELINE_MEASUREMENTS + ("peer_solve_ivp",)
    _check_structure(doc, peer_bench.MEASUREMENTS)
    # RK45 with max_step = 1 ms makes at least 300 steps of 6 evaluations each.
    assert doc["measurements"]["peer_solve_ivp"]["rhs_evaluations"] >= 6 * 300


def test_ratios_and_targets_follow_from_the_medians(short_run):
    doc, _, _ = short_run
    m, r = doc["measurements"], doc["ratios"]
    assert math.isclose(r["pipeline_over_bare_step_rate"],
                        m["bare_mj_step"]["median_s"] / m["pipeline_mujoco"]["median_s"], rel_tol=1e-9)
    assert set(r) == {"pipeline_over_bare_step_rate"}
    assert doc["targets"] == {"pipeline_over_bare_step_rate": 0.25}
    assert doc["pass"] == {k: r[k] >= v for k, v in doc["targets"].items()}


def test_peer_ratios_and_targets_follow_from_the_medians(short_peer_run):
    doc, _, _ = short_peer_run
    m, r = doc["measurements"], doc["ratios"]
    assert math.isclose(r["pipeline_over_bare_step_rate"],
                        m["bare_mj_step"]["median_s"] / m["pipeline_mujoco"]["median_s"], rel_tol=1e-9)
    assert math.isclose(r["pipeline_mujoco_over_peer_realtime"],
                        m["peer_solve_ivp"]["median_s"] / m["pipeline_mujoco"]["median_s"], rel_tol=1e-9)
    assert math.isclose(r["pipeline_nominal_over_peer_realtime"],
                        m["peer_solve_ivp"]["median_s"] / m["pipeline_nominal"]["median_s"], rel_tol=1e-9)
    assert doc["targets"] == {"pipeline_over_bare_step_rate": 0.25, "pipeline_mujoco_over_peer_realtime": 1.0}
    assert doc["pass"] == {k: r[k] >= v for k, v in doc["targets"].items()}


def test_peer_uses_the_pipelines_faults_and_agrees_with_its_estimates(short_peer_run):
    doc, _, _ = short_peer_run
    a = doc["agreement"]
    assert a["window_s"] == [0.0, SHORT]  # [1, T] of the scenario is empty at 0.3 s
    assert a["peer_faults_max_abs_difference"] == {"fa": 0.0, "fs": 0.0}
    # The pipeline's noise recovered from y_meas - y_clean - D fs: std 1e-3 (900 draws, +-15 %).
    assert 0.85e-3 < a["noise_std_realised"] < 1.15e-3
    # fa starts at 2 s: no range to normalise by in 0.3 s (its estimates are compared sample by
    # sample in the next test)
    assert set(a["fa"].values()) == {None}
    row = a["fs"]
    assert all(math.isfinite(v) for v in row.values()), row
    # Measured at 0.3 s: fs 0.45 vs 175 (the initial transient dominates).
    assert row["peer_minus_pipeline_nrmse"] < 0.01 * row["pipeline_nrmse"], row
    assert math.isclose(row["peer_nrmse"], row["pipeline_nrmse"], rel_tol=0.02), row


def test_peer_time_series_match_the_pipeline_on_the_nominal_plant():
    scenario = load_scenario("flexible-link-paper", ["observers.1.enabled=false"], duration=SHORT)
    design = peer_mod.paper_design(0.5)
    constants = peer_mod.observer_constants(design, scenario["control_dt"])
    result, _doc, _paths, error = run_and_write(scenario, "nominal", Path("."), record=False)
    assert error is None
    noise = peer_mod.realised_noise(result)
    assert np.array_equal(noise[:, 0], result.y_meas[:, 0] - result.y_clean[:, 0])  # fs-free channel
    peer = peer_mod.peer_closed_loop(design, constants, SHORT, noise, scenario["control_dt"],
                                     scenario["initial_state"])
    assert peer.status == 0
    np.testing.assert_allclose(peer.t, result.t, rtol=0, atol=1e-12)
    for arr in (peer.fa_hat, peer.fs_hat, peer.beta, peer.k1):
        assert arr.shape == (301,) and np.isfinite(arr).all()
    assert peer.x.shape == (301, 4) and np.isfinite(peer.x).all()
    # Same plant ODE; the pipeline holds u and fa over each 1 ms, the peer does not.
    # Measured max |dx|: 1.6e-3 (omega_m).
    assert np.abs(peer.x - result.state).max() < 5e-3
    # Measured: fa 1.25e-4 (estimate up to 2.5), fs 0.17 (estimate up to 67 in the transient).
    assert np.abs(peer.fa_hat - result.faults_est["smo/fa"]).max() < 1e-3
    fs_ours = result.faults_est["smo/fs"]
    assert np.abs(peer.fs_hat - fs_ours).max() < 0.01 * np.abs(fs_ours).max()
    # The injection gain stays in [gamma, beta_max] = [1e-4, 5] as the discrete observer's does.
    assert peer.beta.min() >= constants["gamma"] and peer.beta.max() <= constants["beta_max"]


def test_paper_faults_exact_values():
    assert peer_mod.paper_fa(1.9) == 0.0  # the scenario starts fa at 2 s
    assert peer_mod.paper_fa(2.1) == 0.5 * math.sin(21.0)
    assert peer_mod.paper_fa(10.0) == -0.25  # the second piece starts at 10 s: -0.25 + 2 sin 0
    assert peer_mod.paper_fa(16.3) == 0.0 and peer_mod.paper_fa(19.0) == 0.0
    assert peer_mod.paper_fs(4.9) == 0.1 * math.sin(98.0)
    assert peer_mod.paper_fs(6.0) == 0.1 * math.sin(120.0) + math.sin(5.0)


def test_the_package_does_not_depend_on_benchmarks():
    # benchmarks/ is not installed: a package module importing from it would fail after
    # `pip install`.
    import ast

    forbidden = {"benchmarks", "peers", "flexible_link_peer"}
    package = Path(bench.__file__).resolve().parent
    for source in package.rglob("*.py"):
        for node in ast.walk(ast.parse(source.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module or ""]
            else:
                continue
            assert not {n.split(".")[0] for n in names} & forbidden, (source, names)
    assert not hasattr(bench, "peer_closed_loop")


BAD_ARGUMENTS = [
    ({"repeats": 0}, "repeats = 0; allowed: int >= 1"),
    ({"repeats": 1.5}, "repeats = 1.5; allowed: int >= 1"),
    ({"duration": 1e-4}, "must be a positive integer multiple of control_dt"),
]


@pytest.mark.parametrize("run, kwargs, needle", [
    (bench.run_benchmark, {"name": "flexible-link-healthy"},
     "no benchmark for scenario 'flexible-link-healthy'"),
    *[(bench.run_benchmark, kwargs, needle) for kwargs, needle in BAD_ARGUMENTS],
    (peer_bench.run_peer_benchmark, {"name": "flexible-link-healthy"},
     "no solve_ivp peer for scenario 'flexible-link-healthy'"),
    *[(peer_bench.run_peer_benchmark, kwargs, needle) for kwargs, needle in BAD_ARGUMENTS],
])
def test_bad_arguments_raise_config_error(run, kwargs, needle, tmp_path):
    args = {"name": "flexible-link-paper", "out_dir": tmp_path, "duration": SHORT, **kwargs}
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(".", r"\.")):
        run(**args)
    assert not any(tmp_path.iterdir())
