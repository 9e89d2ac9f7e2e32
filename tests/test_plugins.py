"""A researcher's own observer, controller and fault kind as plugins (issue 28): the README's
recipe run as written from a folder outside the repository, the same plugin in a sweep's
workers, entry points, and the one-line refusals at registration and at t0."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _readme_blocks() -> tuple[str, str]:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Your own code as a plugin"):]
    section = section[:section.index("\n## ", 5)]
    (python, shell), = re.findall(r"```python\n(.*?)```.*?```sh\n(.*?)```", section, re.S)
    return python, shell


def _env() -> dict:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = str(ROOT)  # this checkout's mjfault (the plugin file itself lies elsewhere)
    return env


@pytest.fixture(scope="module")
def recipe(tmp_path_factory):
    """The README's plugin file and command, in an empty folder outside the repository."""
    folder = tmp_path_factory.mktemp("outside")
    assert ROOT not in folder.parents
    python, shell = _readme_blocks()
    (folder / "my_plugin.py").write_text(python)
    proc = subprocess.run(["bash", "-c", shell], cwd=folder, env=_env(), capture_output=True, text=True,
                          timeout=600)
    return folder, proc


def test_the_readme_recipe_runs_as_written_outside_the_repository(recipe):
    folder, proc = recipe
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads((folder / "runs" / "hydraulic-slider-healthy.nominal.json").read_text())
    assert doc["status"] == "ok"
    assert "mine/position" in doc["units"]["estimate"]  # the plugin's observer ran beside the paper's
    assert doc["injection"]["clamp"]["acted"] and doc["injection"]["clamp"]["acting_instants"] > 0
    assert "never changed its port" not in proc.stderr


def test_a_sweep_loads_the_plugin_in_its_workers_and_reruns_cells_of_another_version(tmp_path):
    python, _ = _readme_blocks()
    (tmp_path / "my_plugin.py").write_text(python)
    (tmp_path / "s.toml").write_text(
        'name = "mine"\nscenario = "hydraulic-slider-healthy"\nplants = ["nominal"]\nduration = 2.0\n'
        'seeds = [0, 1]\ntracking = false\n'
        "set = ['observers.2={name = \"mine\", kind = \"lowpass_position\", tau = 0.02}']\n")
    command = ["mjfault", "sweep", "s.toml", "--out", "out", "--executor", "process", "--workers", "2",
               "--plugin", "my_plugin.py"]
    first = subprocess.run(command, cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-2000:]
    header = (tmp_path / "out" / "results.csv").read_text().splitlines()[0]
    assert "states.mine.position" in header  # computed in the pool's workers, which loaded the plugin
    (tmp_path / "my_plugin.py").write_text(python.replace("tau + context.control_dt", "2 * tau + context.control_dt"))
    again = subprocess.run(command, cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    assert "computed by other code" in again.stderr  # the plugin's source is part of the code fingerprint


def test_an_installed_distributions_entry_point_is_a_plugin(tmp_path):
    site = tmp_path / "site"
    (site / "lab_plugin-0.1.dist-info").mkdir(parents=True)
    (site / "lab_plugin-0.1.dist-info" / "METADATA").write_text("Metadata-Version: 2.1\nName: lab-plugin\nVersion: 0.1\n")
    (site / "lab_plugin-0.1.dist-info" / "entry_points.txt").write_text("[mjfault.plugins]\nlab = lab_observers\n")
    (site / "lab_observers.py").write_text(_readme_blocks()[0])
    env = _env()
    env["PYTHONPATH"] = f"{site}{os.pathsep}{ROOT}"
    proc = subprocess.run(["mjfault", "run", "hydraulic-slider-healthy", "--plant", "nominal", "--out", "out",
                           "--set", "duration=1", "--set",
                           'observers.2={name = "mine", kind = "lowpass_position"}'],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]


BAD_PLUGINS = [
    ("from mjfault.faults import register_fault\nfrom mjfault.faults.actuator import ChannelFault\n"
     "@register_fault('actuator', 'nothing')\nclass Nothing(ChannelFault):\n    pass\n",
     "register_fault('actuator', 'nothing'): Nothing defines no _act"),
    ("from mjfault.faults import register_fault\nfrom mjfault.faults.actuator import ChannelFault\n"
     "@register_fault('actuator', 'bias')\nclass Again(ChannelFault):\n    def _act(self, s, t):\n        return 0.0\n",
     "actuator fault kind 'bias' is registered twice"),
    ("from mjfault.observers.base import register_observer\n"
     "register_observer('x', plant='hydraulic_slider', keys={'name'})(lambda s, w, c: None)\n",
     "keys ['name'] are every observer's own"),
    ("raise RuntimeError('my own bug')\n", "RuntimeError: my own bug"),
]


@pytest.mark.parametrize(("source", "message"), BAD_PLUGINS)
def test_a_plugin_that_registers_badly_is_one_line_naming_it(tmp_path, source, message):
    (tmp_path / "bad.py").write_text(source)
    proc = subprocess.run(["mjfault", "run", "hydraulic-slider-healthy", "--plant", "nominal", "--plugin", "bad.py",
                           "--out", "out"], cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "plugin 'bad.py'" in proc.stderr and message in proc.stderr, proc.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_missing_plugin_is_one_line():
    from mjfault import plugins
    from mjfault.errors import ConfigError

    with pytest.raises(ConfigError, match="plugin 'no_such_file.py': no such file"):
        plugins.load(["no_such_file.py"])
    with pytest.raises(ConfigError, match="plugin 'no_such_module_at_all': No module named"):
        plugins.load(["no_such_module_at_all"])


def test_an_observer_without_estimated_states_is_told_what_to_set_at_t0(tmp_path):
    python, _ = _readme_blocks()
    (tmp_path / "my_plugin.py").write_text(python.replace("        self.estimated_states = (j,)", "        pass"))
    proc = subprocess.run(["mjfault", "run", "hydraulic-slider-healthy", "--plant", "nominal", "--plugin",
                           "my_plugin.py", "--out", "out", "--set",
                           'observers.2={name = "mine", kind = "lowpass_position"}'],
                          cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "observer 'mine': its first state estimate is not finite on velocity" in proc.stderr
    assert "sets estimated_states" in proc.stderr and proc.stderr.count("\n") == 1


def test_injection_is_verified_on_every_port():
    """A fault that acts is 'acted' on its instants; one accepted with no effect (a zero bias, a
    parameter written to its own value) is flagged; a disabled fault is never active."""
    import mjfault

    run = mjfault.run(mjfault.load("hydraulic-slider-combined"), "nominal")
    checks = run.metrics["injection"]
    assert set(checks) == {"fa", "fp", "fv", "noise"}
    assert all(c["active_instants"] > 0 and c["acted"] for c in checks.values()), checks
    inert = mjfault.run(mjfault.load("hydraulic-slider-combined", duration=8.0,
                                     **{"faults.0.scale": 0.0}), "nominal")
    check = inert.metrics["injection"]["fa"]
    assert check["active_instants"] > 0 and not check["acted"]
    same = {"name": "same", "port": "parameter", "kind": "scale", "element": "body", "target": "load",
            "field": "mass", "factor": 1.0, "start": 1.0}
    moved = dict(same, name="moved", factor=1.5)
    r = mjfault.run(mjfault.load("hydraulic-slider-healthy", duration=3.0, **{"faults.1": same, "faults.2": moved}),
                    "mujoco")
    assert not r.metrics["injection"]["same"]["acted"] and r.metrics["injection"]["moved"]["acted"]


@pytest.mark.parametrize(("overrides", "needle"), [
    ({"faults.0.kind": "bogus"}, "key 'kind' = 'bogus' is not supported on port 'actuator'"),
    ({"faults.0.channels": ["nope"]}, "unknown actuator channel 'nope'"),
    ({"observers.0.rho_a": -1.0}, "rho_a"),
])
def test_load_refuses_what_a_run_would(overrides, needle):
    """mjfault.load builds every fault, observer and the controller on each plant kind (nothing
    run): a bad key is refused where it is written, not when the run starts."""
    import mjfault
    from mjfault.errors import ConfigError

    with pytest.raises(ConfigError, match=re.escape(needle)):
        mjfault.load("hydraulic-slider-combined", **overrides)


@pytest.fixture(scope="module")
def small_benchmark(tmp_path_factory):
    """A benchmark pair of the shipped shape, small: 20 healthy runs, 4 cells, on the nominal
    slider for 4 s."""
    folder = tmp_path_factory.mktemp("bench")
    common = ('scenario = "hydraulic-slider-combined"\nplants = ["nominal"]\nduration = 4.0\ntracking = false\n'
              "set = ['metrics.detection.3={residual = \"uio/sensor\", fault = \"fp\", threshold = 1.0}']\n")
    (folder / "tiny.calibrate.toml").write_text(
        'name = "tiny"\n' + common + '[sample]\nn = 20\nmethod = "random"\nseed = 11\nseeds_from = 1000\n'
        '[sample.axes]\n"initial_state.position" = { normal = [0.0, 0.001] }\n')
    (folder / "tiny.toml").write_text(
        'name = "tiny"\n' + common.replace("set = [", "set = [\n    'thresholds=\"calibrated\"',\n")
        + '[sample]\nn = 2\nmethod = "sobol"\nseed = 1\nseeds_from = 0\n[sample.axes]\n'
        '"faults.1.scale" = { uniform = [0.5, 1.5], signed = true }\n\n'
        '[[cases]]\n"mismatch.viscous_damping" = 1.0\n\n[[cases]]\n"mismatch.viscous_damping" = 1.5\n')
    return folder


def test_score_puts_a_plugins_observer_beside_the_papers(small_benchmark, tmp_path):
    """mjfault score: the observer calibrated with the shipped ones on the benchmark's healthy
    runs, scored at matched rates on its cells, paired with each shipped residual of its fault."""
    python, _ = _readme_blocks()
    (tmp_path / "my_plugin.py").write_text(python)
    proc = subprocess.run(["mjfault", "score", str(small_benchmark / "tiny.toml"), "--plugin", "my_plugin.py",
                           "--observer", '{name = "mine", kind = "lowpass_position", tau = 0.02}',
                           "--detect", "position=fp", "--out", "card", "--executor", "serial"],
                          cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    card = (tmp_path / "card" / "scorecard.md").read_text()
    thresholds = json.loads((tmp_path / "card" / "thresholds.json").read_text())
    assert {"mine", "smo", "uio"} <= set(thresholds["observers"])
    assert "mine/position" in thresholds["kinds"]["nominal"]["sample"]["0.01"]
    rows = [line for line in card.splitlines() if line.startswith("| mismatch.viscous_damping")]
    assert any("| mine/position |" in r for r in rows) and any("| uio/fp |" in r for r in rows)
    assert any("| mine/position | uio/fp |" in r for r in rows)  # a paired comparison on the same cells
    assert not any("smo/fa" in r for r in rows)  # another fault's residuals stay out


@pytest.mark.parametrize(("observer", "detect", "needle"), [
    ({"name": "smo", "kind": "lowpass_position"}, [("position", "fp")], "observer name 'smo' is taken"),
    ({"name": "mine", "kind": "lowpass_position"}, [("position", "nope")], "no fault 'nope'"),
    ({"name": "mine", "kind": "lowpass_position"}, [], "no --detect"),
    ({"kind": "lowpass_position"}, [("position", "fp")], "a table with name and kind"),
])
def test_score_refuses_bad_input_in_one_line_before_running(small_benchmark, tmp_path, observer, detect, needle):
    from mjfault.errors import ConfigError
    from mjfault.score import score

    with pytest.raises(ConfigError, match=re.escape(needle)):
        score(small_benchmark / "tiny.toml", observer, detect, tmp_path / "card")
    assert not (tmp_path / "card" / "calibration").exists()


def test_the_example_plugin_is_the_readmes():
    python, _ = _readme_blocks()
    example = (ROOT / "examples" / "plugins" / "my_plugin.py").read_text()
    assert example.endswith(python) and '"""' in example.split(python)[0]
