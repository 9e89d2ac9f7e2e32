"""Sweep folders, resumes, tables and the API are input too (issue 25): a test per class.

Each class a held-out corpus found on a fresh clone is here: what was an internal error, a
silent mix of two sweeps or a file written outside its folder is now a one-line refusal naming
the file and what was wrong, or the right behaviour (and which of the two is said).
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import mjfault
from mjfault.cli import main
from mjfault.config import scenario_path
from mjfault.errors import ConfigError
from mjfault.sweep import read_table, run_sweep

SWEEP = ('scenario = "hydraulic-slider-healthy"\nplants = ["nominal"]\nseeds = [0, 1]\nduration = 0.5\n'
         '[grid]\n"mismatch.load_mass" = [1.0, 1.2]\n')


def _one_line_error(capsys, argv, *needles):
    status = main(argv)
    err = capsys.readouterr().err
    assert status == 2, err
    assert err.count("\n") == 1 and err.startswith("mjfault") and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def _sweep(tmp_path, text=SWEEP, name="s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_report_never_writes_outside_its_folder(tmp_path, capsys):
    for bad in ("../escape", "/tmp/abs", "a/b", "x\0y", ""):
        table = pa.table({"scenario": [bad], "plant": ["mujoco"], "seed": [0], "status": ["ok"],
                          "faults.o/f.nrmse": [0.1]})
        folder = tmp_path / f"t{abs(hash(bad))}"
        folder.mkdir()
        pq.write_table(table, folder / "results.parquet")
        _one_line_error(capsys, ["report", str(folder)], "scenario")
        assert sorted(p.name for p in folder.iterdir()) == ["results.parquet"]
    assert not (tmp_path.parent / "escape.mujoco.png").exists()


@pytest.mark.parametrize("value", [float("nan"), float("inf"), "text", 10**30, "\0", True, None])
def test_report_of_a_table_with_odd_values_is_a_result_not_an_internal_error(tmp_path, value):
    if isinstance(value, int) and not isinstance(value, bool):
        value = str(value)  # (a parquet column holds no integer past int64: such a value is text)
    other = {str: str, bool: lambda x: x > 0.5}.get(type(value), lambda x: x)
    table = pa.table({"scenario": ["hydraulic-slider-healthy"] * 3, "plant": ["nominal"] * 3, "seed": [0, 1, 2],
                      "status": ["ok"] * 3, "set.mismatch.load_mass": [value, value, other(1.0)],
                      "faults.smo/fa.nrmse": [value, other(0.2), other(0.3)]})
    folder = tmp_path / "t"
    folder.mkdir()
    pq.write_table(table, folder / "results.parquet")
    assert main(["report", str(folder)]) == 0
    summary = json.loads((folder / "report.json").read_text())["headline"]
    assert summary and all(s["median"] is None or np.isfinite(s["median"]) for s in summary)


def test_another_sweeps_folder_is_refused_and_a_changed_scenario_file_reruns(tmp_path, capsys):
    first = _sweep(tmp_path)
    run_sweep(first, tmp_path / "out", executor="serial", progress=False)
    other = _sweep(tmp_path, SWEEP.replace("hydraulic-slider-healthy", "flexible-link-healthy")
                   .replace("mismatch.load_mass", "mismatch.link_mass"), "other.toml")
    _one_line_error(capsys, ["sweep", str(other), "--out", str(tmp_path / "out"), "--executor", "serial"],
                    "holds sweep 's'")
    # a folder with cells but no manifest (an earlier mjfault, another tool) is refused too
    (tmp_path / "out" / "sweep.json").unlink()
    _one_line_error(capsys, ["sweep", str(first), "--out", str(tmp_path / "out"), "--executor", "serial"],
                    "sweep.json")
    # a scenario file of one's own, edited between a run and its resume: its cells run again
    scenario = tmp_path / "mine.toml"
    scenario.write_text(scenario_path("hydraulic-slider-healthy").read_text())
    mine = _sweep(tmp_path, SWEEP.replace('"hydraulic-slider-healthy"', '"mine.toml"'), "mine-sweep.toml")
    uninterrupted = tmp_path / "fresh"
    run_sweep(mine, tmp_path / "resumed", executor="serial", progress=False)
    scenario.write_text(scenario.read_text().replace('description = "', 'description = "edited: '))
    run_sweep(mine, tmp_path / "resumed", executor="serial", progress=False)
    assert "changed since this sweep began" in capsys.readouterr().err
    run_sweep(mine, uninterrupted, executor="serial", progress=False)
    assert (tmp_path / "resumed" / "results.csv").read_bytes() == (uninterrupted / "results.csv").read_bytes()


def test_a_resume_with_another_record_option_is_refused(tmp_path, capsys):
    path = _sweep(tmp_path)
    run_sweep(path, tmp_path / "out", executor="serial", progress=False)
    _sweep(tmp_path, SWEEP.replace("duration = 0.5\n", "duration = 0.5\nrecord = true\n"))
    _one_line_error(capsys, ["sweep", str(path), "--out", str(tmp_path / "out"), "--executor", "serial"],
                    "record = true", "record = false")


def test_the_same_sweep_with_more_seeds_reuses_its_runs(tmp_path):
    path = _sweep(tmp_path)
    run_sweep(path, tmp_path / "out", executor="serial", progress=False)
    before = {r["key"]: r for r in read_table(tmp_path / "out").to_pylist()}
    _sweep(tmp_path, SWEEP.replace("seeds = [0, 1]", "seeds = [0, 1, 2]"))
    rows = read_table(run_sweep(path, tmp_path / "out", executor="serial", progress=False)).to_pylist()
    assert len(rows) == 6 and sum(r["key"] in before for r in rows) == 4
    assert [r["cell"] for r in rows] == list(range(6))


@pytest.mark.parametrize("damage", ["no timing", "timing is a list", "a timing entry missing",
                                    "a row value is an object", "not json"])
def test_a_tampered_cell_file_runs_again(tmp_path, damage):
    path = _sweep(tmp_path)
    out = tmp_path / "out"
    run_sweep(path, out, executor="serial", progress=False)
    expected = (out / "results.csv").read_bytes()
    cell = sorted((out / "cells").glob("*.json"))[0]
    doc = json.loads(cell.read_text())
    if damage == "no timing":
        doc.pop("timing")
    elif damage == "timing is a list":
        doc["timing"] = [1, 2]
    elif damage == "a timing entry missing":
        doc["timing"].pop("wall_time_s")
    elif damage == "a row value is an object":
        doc["row"]["status"] = {"x": [1]}
    cell.write_text("{" if damage == "not json" else json.dumps(doc))
    run_sweep(path, out, executor="serial", progress=False)
    assert (out / "results.csv").read_bytes() == expected


@pytest.mark.parametrize("values", ['[[1.0, 2.0], [3.0]]', '[{a = 1}, {a = 2}]'])
def test_grid_values_that_are_lists_or_tables_are_input_not_an_internal_error(tmp_path, capsys, values):
    path = _sweep(tmp_path, SWEEP.replace('"mismatch.load_mass" = [1.0, 1.2]', f'"metrics.window" = {values}'))
    status = main(["sweep", str(path), "--out", str(tmp_path / "out"), "--executor", "serial"])
    err = capsys.readouterr().err
    assert status == 2 and "internal error" not in err and err.count("\n") == 1, err


@pytest.mark.parametrize("source", ["/dev/zero", "fifo"])
def test_a_sweep_file_that_is_no_regular_file_is_refused(tmp_path, capsys, source):
    if source == "fifo":
        source = str(tmp_path / "s.toml")
        os.mkfifo(source)
    _one_line_error(capsys, ["sweep", source, "--out", str(tmp_path / "out")], "not a regular file")


@pytest.mark.parametrize("item", ["duration=1" + "0" * 400, "faults.0.start=1" + "0" * 400,
                                  "faults.0.profile={kind='expression', expr='1" + "0" * 400 + "*t'}",
                                  "mismatch.load_mass=1" + "0" * 400, "seed=1" + "0" * 400])
def test_huge_integers_are_one_line_errors(tmp_path, capsys, item):
    _one_line_error(capsys, ["run", "hydraulic-slider-actuator-fault", "--plant", "nominal", "--set", item,
                             "--out", str(tmp_path)])
    assert not any(tmp_path.iterdir())


def test_huge_integers_from_python_are_one_line_errors():
    for kwargs in ({"duration": 10**400}, {"mismatch": {"load_mass": 10**400}}, {"faults.0.start": -10**30}):
        with pytest.raises(ConfigError, match="64-bit range"):
            mjfault.load("hydraulic-slider-actuator-fault", **kwargs)


def test_a_sensor_delay_of_a_billion_samples_is_refused_before_it_is_allocated(tmp_path, capsys):
    fault = "faults.0={name='d', port='sensor', kind='delay', channels=['position'], samples=1000000000}"
    started = time.monotonic()
    _one_line_error(capsys, ["run", "hydraulic-slider-actuator-fault", "--plant", "nominal", "--set", fault,
                             "--out", str(tmp_path)], "samples")
    assert time.monotonic() - started < 30  # (it used to allocate for 3 s, then die of MemoryError)


def test_plot_of_a_run_whose_estimates_are_all_nan(tmp_path):
    r = mjfault.run(mjfault.load("uav-model-1", duration=1.0), "nominal")
    for group in (r.faults_est, r.residuals, r.disturbances_est, r.state_est):
        for key in group:
            group[key][:] = np.nan
    path = r.write(tmp_path)["npz"]
    assert main(["plot", str(path), "--out", str(tmp_path / "plots")]) == 0
    assert list((tmp_path / "plots").glob("*.png"))


def test_a_killed_sweep_resumed_leaves_no_temporaries(tmp_path):
    path = _sweep(tmp_path)
    out = tmp_path / "out"
    run_sweep(path, out, executor="serial", progress=False)
    dead = 2**22 + 12345  # a pid beyond any live one here
    for leftover in (out / f".results.parquet.{dead}.tmp", out / "cells" / f".abc.json.{dead}.tmp"):
        leftover.write_text("half")
    mine = out / ".results.csv.1.tmp"  # a live writer's is left alone (pid 1 lives)
    mine.write_text("busy")
    run_sweep(path, out, executor="serial", progress=False)
    assert sorted(p.name for p in out.rglob("*.tmp")) == [mine.name]


def test_a_pool_worker_ends_with_its_driver(tmp_path):
    """The sweep's driver alone is killed (SIGKILL): its pool workers must not run on."""
    path = _sweep(tmp_path, SWEEP.replace("seeds = [0, 1]", "seeds = { start = 0, count = 40 }")
                  .replace("duration = 0.5", "duration = 5.0"))
    driver = subprocess.Popen([sys.executable, "-m", "mjfault.cli", "sweep", str(path), "--out",
                               str(tmp_path / "out"), "--executor", "process", "--workers", "2"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    workers: list[int] = []
    while time.monotonic() < deadline and not workers:
        time.sleep(0.5)
        workers = _children(driver.pid)
    assert workers, "the pool's workers never started"
    time.sleep(2.0)
    os.kill(driver.pid, signal.SIGKILL)
    driver.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.2)
    left = [p for p in workers if _alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, f"workers {left} outlived their driver"


def _children(pid: int) -> list[int]:
    out = []
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            text = status.read_text()
        except OSError:
            continue
        ppid = next((line.split()[1] for line in text.splitlines() if line.startswith("PPid:")), None)
        if ppid == str(pid):
            out.append(int(status.parent.name))
    # the pool's workers are python processes started by the driver (the resource tracker too)
    return out


def _alive(pid: int) -> bool:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "State:\tZ" not in text
