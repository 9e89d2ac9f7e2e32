"""The command-line contract later issues and users script against."""

import json
import math
import subprocess
import sys

import pytest

REQUIRED_JSON_KEYS = {"scenario", "plant", "seed", "sim_time_s", "wall_time_s", "physics_steps",
                      "control_steps", "versions", "faults", "detection"}


def mjfault(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "mjfault.cli", *args], capture_output=True,
                          text=True, timeout=600, cwd=cwd)


def close(a, b, rel=1e-9):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            close(a[key], b[key], rel)
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            close(x, y, rel)
    elif isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=rel, abs_tol=1e-300), (a, b)
    else:
        assert a == b


def test_list_names_and_descriptions():
    proc = mjfault("list")
    assert proc.returncode == 0, proc.stderr
    lines = dict(line.split("  ", 1) for line in proc.stdout.strip().splitlines())
    assert {"flexible-link-paper", "flexible-link-healthy"} <= set(lines)
    assert all(desc.strip() for desc in lines.values())
    from mjfault.config import load_scenario

    assert all(lines[name] == load_scenario(name)["description"] for name in lines)  # the validated text


@pytest.mark.parametrize("args", [("list",), ("--help",), ("run", "--help")])
def test_listing_and_help_import_no_heavy_library(args):
    """Issue 31's start-up: these paths need none of MuJoCo, numba, rerun, scipy, cvxpy,
    matplotlib or pyarrow (each costs 0.2-0.8 s to import)."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "mjfault.cli", *args], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    imported = {line.rsplit("|", 1)[1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    heavy = {"mujoco", "numba", "rerun", "scipy", "cvxpy", "matplotlib", "pyarrow"}
    assert not heavy & imported, sorted(heavy & imported)


@pytest.mark.parametrize("args, needle", [
    (("run", "no-such-scenario"), "unknown scenario 'no-such-scenario'"),
    (("run", "flexible-link-paper", "--plant", "real"), "invalid choice: 'real'"),
    (("run", "flexible-link-paper", "--set", "durration=2"), "unknown key 'durration'"),
    (("run", "flexible-link-paper", "--set", "duration=-1"), "'duration' = -1.0: must be > 0"),
    (("run", "flexible-link-paper", "--set", "faults.9.start=1"), "array index must be 0..4"),
    (("run", "flexible-link-paper", "--seed", "x"), "invalid int value"),
    (("inspect", "missing.rrd"), "no such recording"),
    (("frobnicate",), "invalid choice"),
])
def test_bad_arguments_exit_nonzero_with_one_line(args, needle, tmp_path):
    proc = mjfault(*args, "--out", str(tmp_path)) if args[0] == "run" else mjfault(*args)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert needle in proc.stderr


def test_run_both_plants_then_inspect_recomputes_the_metrics(tmp_path):
    proc = mjfault("run", "flexible-link-paper", "--plant", "both", "--seed", "3", "--out",
                   str(tmp_path), "--set", "duration=6.0", "--set", "metrics.window=[1.0, 6.0]")
    assert proc.returncode == 0, proc.stderr
    for plant in ("mujoco", "nominal"):
        for ext in ("rrd", "npz", "json"):
            assert (tmp_path / f"flexible-link-paper.{plant}.seed3.{ext}").is_file()
        doc = json.loads((tmp_path / f"flexible-link-paper.{plant}.seed3.json").read_text())
        assert REQUIRED_JSON_KEYS <= doc.keys()
        assert doc["plant"] == plant and doc["seed"] == 3 and doc["sim_time_s"] == 6.0
        assert doc["physics_steps"] == 60000 and doc["control_steps"] == 6001
        # the fs episode starts at 5 s: the EKF detects it, so the comparison below is of numbers
        assert doc["detection"]["kf/fs"]["detection_delay_s"] > 0
        # every numerical dependency (issue 9) and the hash of the run's design
        assert set(doc["versions"]) >= {"mjfault", "python", "mujoco", "numpy", "scipy", "cvxpy",
                                        "clarabel", "scs", "osqp", "rerun_sdk"}
        assert all(v[0].isdigit() for k, v in doc["versions"].items())
        smo = doc["designs"]["smo"]
        assert len(smo["design_hash"]) == 16 and smo["solves"][0]["solver"] == "CLARABEL"
        assert "kf" not in doc["designs"]  # the EKF has no LMI design
        assert set(doc["faults"]) >= {"smo/fa", "smo/fs", "kf/fa", "kf/fs"}
        for entry in doc["detection"].values():
            assert {"threshold", "detection_delay_s", "false_alarm_rate", "missed_episodes",
                    "episodes"} <= entry.keys()

        inspected = mjfault("inspect", str(tmp_path / f"flexible-link-paper.{plant}.seed3.rrd"), "--json")
        assert inspected.returncode == 0, inspected.stderr
        report = json.loads(inspected.stdout)
        close(report["faults"], doc["faults"])
        close(report["detection"], doc["detection"])
        assert report["time_range_s"] == [0.0, 6.0]
        assert report["entities"]["/faults/true/fa"] == 6001
        text = mjfault("inspect", str(tmp_path / f"flexible-link-paper.{plant}.seed3.rrd"))
        assert text.returncode == 0 and "/faults/estimated/smo/fa" in text.stdout


@pytest.mark.parametrize("name, plant, lmis", [
    ("flexible-link-paper", "nominal", {"smo"}),
    ("hydraulic-slider-combined", "mujoco", {"smo", "uio"}),
])
def test_design_prints_every_lmi_certificate_as_strict_json(name, plant, lmis):
    proc = mjfault("design", name, "--plant", plant, "--json")
    assert proc.returncode == 0, proc.stderr
    summaries = json.loads(proc.stdout)  # strict: no NaN/Infinity tokens
    for observer in lmis:
        entry = summaries[observer]
        assert entry["solver_status"] == "optimal" and entry["margin"] > 0
        assert entry["gains"] and entry["certificate"]
        # issue 9: how the design was obtained, and every rechecked margin with its room
        assert len(entry["design_hash"]) == 16 and entry["fallback"] is None
        for solve in entry["solves"]:
            assert solve["solver"] == "CLARABEL" and solve["solver_version"][0].isdigit()
            assert solve["status"] == "optimal" and solve["stage"]
        assert entry["checks"] and all(c["value"] >= c["required"] for c in entry["checks"].values())


def test_design_prints_a_readable_table_by_default():
    proc = mjfault("design", "hydraulic-slider-combined", "--plant", "nominal")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == "hydraulic-slider-combined [nominal]: 2 observer design(s)"
    assert any(line.startswith("smo (hydraulic_smo") and "optimal" in line for line in lines)
    checks = [line for line in lines if line.rstrip().endswith((" yes", " NO"))]
    assert checks and all(line.rstrip().endswith(" yes") for line in checks)
    assert len(lines) < 40  # (the JSON was 274 lines, one number per line)


def test_version_and_help_on_every_option():
    import argparse

    from mjfault import __version__
    from mjfault.cli import build_parser

    proc = mjfault("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"mjfault {__version__}"
    parser = build_parser()
    missing = []
    for action in parser._actions:
        for name, sub in getattr(action, "choices", None).items() if isinstance(action, argparse._SubParsersAction) else ():
            missing += [(name, a.dest) for a in sub._actions if not a.help and not isinstance(a, argparse._HelpAction)]
    assert missing == []


def test_progress_lines_in_a_log_once_a_run_takes_two_seconds(monkeypatch):
    import io

    from mjfault import cli

    clock = [0.0]
    monkeypatch.setattr(cli.time, "monotonic", lambda: clock[0])
    stream = io.StringIO()  # not a terminal
    bar = cli._ProgressBar(stream)
    n = 1000
    for k in range(0, n + 1, 10):
        clock[0] = 0.05 * k  # 50 s for the whole run
        bar.update("mujoco", k, n)
    lines = stream.getvalue().splitlines()
    # one line per 10 % (and none in the first 2 s: below 4 %): 10 %, 20 %, ..., 90 %
    assert [line.split(": ")[2].split()[0] for line in lines] == [f"{p}%" for p in range(10, 100, 10)]
    stream = io.StringIO()
    bar = cli._ProgressBar(stream)
    for k in range(0, n + 1, 10):
        clock[0] = 0.001 * k  # a 1 s run: quiet
        bar.update("nominal", k, n)
    assert stream.getvalue() == ""


def test_inspect_prints_no_undefined_wall_time(tmp_path):
    assert mjfault("run", "hydraulic-slider-healthy", "--plant", "nominal", "--set", "duration=2",
                   "--set", "metrics.window=[1.0, 2.0]", "--out", str(tmp_path)).returncode == 0
    text = mjfault("inspect", str(tmp_path / "hydraulic-slider-healthy.nominal.rrd"))
    assert text.returncode == 0 and "nan" not in text.stdout.replace(str(tmp_path), "").lower()


def test_run_says_when_a_trigger_never_fired(tmp_path):
    # hydraulic-slider-triggered fires at 0.84 s on the nominal plant: not within 0.5 s
    proc = mjfault("run", "hydraulic-slider-triggered", "--plant", "nominal", "--set", "duration=0.5",
                   "--set", "metrics.window=[0.1, 0.5]", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    assert "nominal: fault 'fa': its trigger never fired, so the fault never acted" in proc.stderr
    proc = mjfault("run", "hydraulic-slider-triggered", "--plant", "nominal", "--set", "duration=2",
                   "--out", str(tmp_path))
    assert proc.returncode == 0 and "never fired" not in proc.stderr
