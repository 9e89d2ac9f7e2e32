"""The public Python API (mjfault.load / run / Scenario / Run) and the README's example."""

import json
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure

import mjfault
from mjfault.config import load_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_exports():
    for name in ("load", "run", "replace", "Scenario", "Run", "Session", "Observation", "SimResult", "BatchSession",
                 "read_npz", "read_rrd", "figures", "save_figure", "tidy_table", "ConfigError",
                 "SimulationDiverged", "scenario_names"):
        assert name in mjfault.__all__ and getattr(mjfault, name) is not None
    assert "hydraulic-slider-combined" in mjfault.scenario_names()
    # an export named like a submodule would be shadowed by it once that is imported
    import pkgutil

    assert not {m.name for m in pkgutil.iter_modules(mjfault.__path__)} & set(mjfault.__all__)
    with pytest.raises(AttributeError):
        mjfault.no_such_name  # noqa: B018


def test_overrides_by_keyword_mapping_and_dotted_path_are_the_set_overrides():
    api = mjfault.load("hydraulic-slider-combined", {"faults": {0: {"start": 2.0}}, "metrics.band": 0.2},
                       ftc="none", mismatch={"mass": 1.1})
    cli = load_scenario("hydraulic-slider-combined", ["faults.0.start=2.0", "metrics.band=0.2", "ftc=none",
                                                      "mismatch.mass=1.1"])
    assert api.to_dict() == {k: v for k, v in cli.items() if k != "_where"}
    # a nested mapping merges into its table, mjfault.replace replaces it; a list replaces the list
    merged = api.override(mismatch={"friction": 1.2})
    assert dict(merged["mismatch"]) == {"mass": 1.1, "friction": 1.2}
    assert dict(api.override(mismatch=mjfault.replace({"friction": 1.2}))["mismatch"]) == {"friction": 1.2}
    assert len(api.override(faults=[]).resolved()["faults"]) == 0
    assert api.override(seed=4)["seed"] == 4 and api["seed"] == 0


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"duration": 7.005}, "key 'duration' = 7.005: must be a positive integer multiple of control_dt"),
    ({"no_such_key": 1}, "unknown key 'no_such_key'"),
    ({"metrics": {"band": -1.0}}, "band"),
    ({"faults": {9: {"start": 1.0}}}, "array index must be 0..3"),
])
def test_overrides_are_validated_like_the_file(kwargs, needle):
    with pytest.raises(mjfault.ConfigError, match=re.escape(needle)):
        mjfault.load("hydraulic-slider-combined", **kwargs)


def test_a_scenario_is_read_only():
    scenario = mjfault.load("car-4ws-faults-apart-dry")
    with pytest.raises(TypeError):
        scenario["metrics"]["window"] = [0, 1]  # edits would skip the validation
    with pytest.raises(TypeError):
        scenario["faults"][0]["start"] = 2.0
    copy = scenario.to_dict()
    copy["duration"] = 1.0
    assert scenario["duration"] == 10.0


def test_run_result_metrics_tables_files_and_figures(tmp_path):
    scenario = mjfault.load("hydraulic-slider-combined", duration=5.0,
                            metrics={"window": [1.0, 5.0], "fault_windows": mjfault.replace({"fa": [2.0, 5.0]}),
                                     "tracking": {"periods": [[1.0, 5.0]]}})
    assert dict(scenario["metrics"]["fault_windows"]) == {"fa": (2.0, 5.0)}
    run = mjfault.run(scenario, plant="nominal", seed=3, tracking=True)
    assert run.ok and run.status == "ok" and run.seed == 3 and run.n == 2501
    assert run.state.shape == (2501, 2) and set(run.faults_est) >= {"smo/fa", "uio/fp"}
    assert set(run.metrics["tracking"]) >= {"max_error", "eta_percent"}
    assert "tracking" not in mjfault.run(scenario, plant="nominal", seed=3).metrics
    paths = run.write(tmp_path)
    assert sorted(p.name for p in paths.values()) == [f"hydraulic-slider-combined.nominal.seed3.{e}"
                                                      for e in ("json", "npz", "rrd")]
    doc = json.loads(paths["json"].read_text())
    assert doc["faults"] == json.loads(json.dumps(run.metrics["faults"]))
    back = mjfault.read_npz(paths["npz"])
    assert back.state.tobytes() == run.state.tobytes()
    table = run.to_arrow()
    assert table.column_names == ["t", "signal", "source", "name", "unit", "value"]
    signal = table["signal"].to_pylist()
    name = table["name"].to_pylist()
    value = table["value"].to_numpy()
    picked = [v for s, n, v in zip(signal, name, value) if s == "state" and n == "position"]
    assert np.array_equal(np.array(picked), run.state[:, 0])
    df = run.to_pandas()
    assert len(df) == table.num_rows
    est = df[(df.signal == "fault_estimate") & (df.source == "smo") & (df.name == "fa")]["value"].to_numpy()
    assert np.array_equal(est, run.faults_est["smo/fa"])
    figures = run.figures()
    assert set(figures) == {"summary", "faults", "states", "residuals", "control"}
    assert all(isinstance(f, Figure) for f in figures.values())
    mjfault.save_figure(figures.pop("faults"), tmp_path / "faults.png")
    assert (tmp_path / "faults.png").stat().st_size > 1000
    for f in figures.values():
        plt.close(f)


def test_a_diverged_run_returns_what_it_simulated():
    scenario = mjfault.load("car-4ws-faults-apart-dry", faults={0: {"profile": {"value": 1e12}}})
    run = mjfault.run(scenario, plant="nominal")
    assert not run.ok and run.status == "diverged" and "diverged" in run.status_message and 0 < run.n < 1001
    assert run.metrics["status"] == run.status


def test_bad_run_arguments_are_one_line_errors():
    with pytest.raises(mjfault.ConfigError, match="plant = 'ode'"):
        mjfault.run("uav-model-1", plant="ode")
    with pytest.raises(mjfault.ConfigError, match="seed"):
        mjfault.run("uav-model-1", seed="3")
    with pytest.raises(mjfault.ConfigError, match="unknown scenario"):
        mjfault.load("no-such-scenario")


def _readme_blocks(title: str) -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split(f"## {title}", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_the_readme_api_example_runs(tmp_path):
    """Every Python block of the README's "Python API" and "Environments" sections, as a user
    would paste them."""
    blocks = _readme_blocks("Python API") + _readme_blocks("Environments")
    assert blocks
    script = "\n".join(blocks)
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]


@pytest.mark.parametrize("example", sorted(p.name for p in (ROOT / "examples").glob("*.py")))
def test_the_examples_run(example, tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "examples" / example), "--episodes", "2"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "return" in out.stdout


def test_an_outside_command_must_have_one_number_per_input():
    """No broadcasting: on the nominal slider a single number would also drive the paper's fault input."""
    session = mjfault.Session(mjfault.load("hydraulic-slider-combined"), plant_kind="nominal")
    session.reset()
    assert session.plant.input_names == ("load_pressure", "fault_input")
    with pytest.raises(mjfault.ConfigError, match=r"u of shape \(1,\); allowed: 2 numbers \(load_pressure, fault_input\)"):
        session.step([1.0])
    seen = session.observe()
    assert seen.k == 0 and seen.t == 0.0 and seen.y.shape == (2,) and set(seen.estimates) == {"smo", "uio"}
    assert session.step(np.zeros(2)) and session.k == 1
    # a refused command leaves the instant as it was: it is not sensed twice
    first = session.observe()
    before = session.faults_est["smo/fa"][1]
    with pytest.raises(mjfault.ConfigError):
        session.step(np.zeros(3))
    assert session.observe() is first and session.faults_est["smo/fa"][1] == before


def test_every_public_name_is_in_the_readme():
    """Issue 30: mjfault.replace and divergence_reward were undocumented. Every name of
    mjfault.__all__ and mjfault.envs.__all__, and every keyword of FaultEnv, is in the README."""
    import inspect
    import re
    from pathlib import Path

    import mjfault.envs
    from mjfault.envs.env import FaultEnv

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    names = [n for n in mjfault.__all__ if not n.startswith("_")] + list(mjfault.envs.__all__)
    section = readme.split("### Every public name", 1)[1].split("\n## ", 1)[0]
    keywords = [p for p in inspect.signature(FaultEnv.__init__).parameters if p != "self"]
    assert not [k for k in keywords if f"`{k}`" not in section], "FaultEnv's keywords, each named"
    # inside code: fenced blocks, then inline spans (a name in prose does not count)
    fenced = re.findall(r"```.*?```", readme, flags=re.S)
    spans = re.findall(r"`([^`\n]+)`", re.sub(r"```.*?```", "", readme, flags=re.S))
    code = "\n".join(fenced + spans)
    missing = [n for n in names if not re.search(rf"\b{re.escape(n)}\b", code)]
    assert len(spans) > 100 and not missing, missing
