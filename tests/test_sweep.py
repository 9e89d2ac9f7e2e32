"""Sweeps (issue 12): cells, one tidy table, resume after a kill, and the same table bit for
bit whatever the executor (serial, a process pool, a local Ray cluster)."""

import json

import numpy as np
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mjfault.cli import main
from mjfault.errors import ConfigError
from mjfault.sweep import load_sweep, read_table, run_sweep, sweep_cells

SWEEP = """
name = "t"
scenario = "hydraulic-slider-actuator-fault"
plants = ["nominal"]
seeds = [0, 1]
duration = 3.0

[grid]
"mismatch.load_mass" = [1.0, 1.5]
"""


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("sweep") / "t.toml"
    path.write_text(SWEEP)
    return path


@pytest.fixture(scope="module")
def serial(sweep_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    run_sweep(sweep_file, out, executor="serial", progress=False)
    return out


def _bytes(out: Path) -> tuple[bytes, bytes]:
    return (out / "results.parquet").read_bytes(), (out / "results.csv").read_bytes()


def test_cells_are_the_grid_times_plants_times_seeds(sweep_file):
    cells = sweep_cells(load_sweep(sweep_file))
    assert [(dict(c.values)["mismatch.load_mass"], c.plant, c.seed) for c in cells] == [
        (1.0, "nominal", 0), (1.0, "nominal", 1), (1.5, "nominal", 0), (1.5, "nominal", 1)]


def test_the_table_has_a_row_per_cell_with_the_runs_metrics(serial):
    table = read_table(serial)
    rows = table.to_pylist()
    assert [r["cell"] for r in rows] == [0, 1, 2, 3]
    assert [r["set.mismatch.load_mass"] for r in rows] == [1.0, 1.0, 1.5, 1.5]
    assert [r["seed"] for r in rows] == [0, 1, 0, 1] and {r["status"] for r in rows} == {"ok"}
    assert len({r["key"] for r in rows}) == 4
    # the row holds the run's own metrics: recompute one cell as a single run
    from mjfault.config import load_scenario
    from mjfault.pipeline import run_and_write

    scenario = load_scenario("hydraulic-slider-actuator-fault", duration=3.0,
                             values={"mismatch.load_mass": 1.5})
    _, doc, _, _ = run_and_write(scenario, "nominal", serial, 1, record=False)
    assert rows[3]["faults.smo/fa.nrmse"] == doc["faults"]["smo/fa"]["nrmse"]
    assert rows[3]["detection.smo/fa.false_alarm_rate"] == doc["detection"]["smo/fa"]["false_alarm_rate"]
    assert rows[3]["design.smo"] == doc["designs"]["smo"]["design_hash"]
    # the seed matters (noise), and so does the mismatch
    assert rows[0]["faults.smo/fa.rmse"] != rows[1]["faults.smo/fa.rmse"]
    assert rows[0]["faults.smo/fa.rmse"] != rows[2]["faults.smo/fa.rmse"]
    timings = (serial / "timings.csv").read_text().splitlines()
    assert timings[0].startswith("cell,key,wall_time_s") and len(timings) == 5


def test_process_pool_gives_the_same_table_bit_for_bit(sweep_file, serial, tmp_path):
    run_sweep(sweep_file, tmp_path, executor="process", workers=2, progress=False)
    assert _bytes(tmp_path) == _bytes(serial)


def test_a_finished_sweep_reruns_nothing(sweep_file, serial, monkeypatch):
    import mjfault.sweep as sweep_module

    before = {p.name: p.stat().st_mtime_ns for p in (serial / "cells").iterdir()}

    def no_run(*args, **kwargs):
        raise AssertionError("a finished cell was run again")

    monkeypatch.setattr(sweep_module, "run_cell", no_run)
    monkeypatch.setattr(sweep_module, "run_batch", no_run)
    run_sweep(sweep_file, serial, executor="serial", progress=False)
    assert {p.name: p.stat().st_mtime_ns for p in (serial / "cells").iterdir()} == before


def test_a_killed_sweep_restarted_ends_with_the_same_table(sweep_file, serial, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "mjfault.cli", "sweep", str(sweep_file), "--out",
                             str(tmp_path), "--executor", "serial"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cells = tmp_path / "cells"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not (cells.is_dir() and any(cells.glob("*.json"))):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(cells.glob("*.json")))
    assert 1 <= done < 4, done  # killed mid-way
    (cells / "damaged.json").write_text("{not json")  # a stray file is ignored
    run_sweep(sweep_file, tmp_path, executor="serial", progress=False)
    assert _bytes(tmp_path) == _bytes(serial)


def test_a_restart_after_a_code_change_runs_the_cells_again(sweep_file, serial, tmp_path, monkeypatch, capsys):
    """A finished cell keeps the fingerprint of the code that computed it: the cell key names the
    versions, not an edit within one, so a restart under other code must not reuse it."""
    import shutil

    import mjfault.pipeline as pipeline

    shutil.copytree(serial, tmp_path, dirs_exist_ok=True)
    cell = sorted((tmp_path / "cells").glob("*.json"))[0]
    doc = json.loads(cell.read_text())
    assert doc["code"] == pipeline.code_fingerprint()
    doc["row"]["faults.smo/fa.nrmse"] = -1.0  # what other code computed
    doc["code"] = "0" * 16
    cell.write_text(json.dumps(doc))
    run_sweep(sweep_file, tmp_path, executor="serial", progress=False)
    assert "1 finished cell(s)" in capsys.readouterr().err
    assert _bytes(tmp_path) == _bytes(serial)  # run again, not reused
    assert json.loads(cell.read_text())["code"] == pipeline.code_fingerprint()
    # the same code: nothing runs again
    monkeypatch.setattr("mjfault.sweep.run_cell", lambda *a: pytest.fail("a finished cell ran again"))
    run_sweep(sweep_file, tmp_path, executor="serial", progress=False)
    assert _bytes(tmp_path) == _bytes(serial)


def test_a_worker_with_other_code_is_refused(sweep_file, tmp_path, monkeypatch):
    """A cluster's worker running another checkout would put other code's numbers in the table."""
    import mjfault.sweep as sweep_module

    real = sweep_module._run_job
    monkeypatch.setattr(sweep_module, "_run_job", lambda job: [(r, t, "f" * 16) for r, t, _ in real(job)])
    with pytest.raises(ConfigError, match=r"cell 0 ran on a worker with other mjfault code \(f{16}, here "):
        run_sweep(sweep_file, tmp_path, executor="serial", progress=False)


def test_the_code_fingerprint_follows_the_code_not_the_docs(tmp_path, monkeypatch):
    import mjfault
    import mjfault.pipeline as pipeline

    (tmp_path / "sub").mkdir()
    (tmp_path / "__init__.py").write_text("")
    (tmp_path / "sub" / "law.py").write_text("GAIN = 1.0\n")
    (tmp_path / "NOTES.md").write_text("a note")
    monkeypatch.setattr(mjfault, "__file__", str(tmp_path / "__init__.py"))

    first = pipeline.code_fingerprint()
    assert pipeline.code_fingerprint() == first and len(first) == 16
    (tmp_path / "NOTES.md").write_text("another note")
    assert pipeline.code_fingerprint() == first  # documentation cannot change a number
    (tmp_path / "sub" / "law.py").write_text("GAIN = 1.5\n")
    assert pipeline.code_fingerprint() != first  # read again: an edit in a running process counts


def test_a_local_ray_cluster_gives_the_same_table(sweep_file, serial, tmp_path):
    """In a network namespace of its own (only loopback), because Ray 2.61's servers listen on
    every interface whatever the node address (README, "Sweeps")."""
    pytest.importorskip("ray")
    probe = subprocess.run(["unshare", "--net", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"no network namespace here (unshare: {probe.stderr.decode().strip()[:100]})")
    code = (f"import sys; from mjfault.cli import main; "
            f"sys.exit(main(['sweep', {str(sweep_file)!r}, '--out', {str(tmp_path)!r}, "
            f"'--executor', 'ray', '--workers', '2']))")
    proc = subprocess.run(["unshare", "--net", "sh", "-c", f"ip link set lo up && {sys.executable} -c \"{code}\""],
                          capture_output=True, text=True, timeout=600, env=os.environ)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _bytes(tmp_path) == _bytes(serial)


@pytest.mark.parametrize("text, message", [
    ('scenario = "x"\nbogus = 1', "t.toml: key 'bogus' = 1; allowed: the keys"),
    ('plants = ["real"]', "t.toml: key 'plants' = ['real']; allowed: a list of distinct plant kinds"),
    ('seeds = [1, 1]', "key 'seeds' = [1, 1]; allowed: a list of distinct integers"),
    ('seeds = {start = 0}', "key 'seeds'"),
    ('[grid]\nmismatch.load_mass = [1.0]', "key 'grid.mismatch' = {'load_mass': [1.0]}; allowed: a non-empty list"),
    ('[grid]\n"mismatch.load_mass" = []', "key 'grid.mismatch.load_mass' = []"),
    ('set = "duration=1"', "key 'set'"),
    ('duration = -1', "key 'duration' = -1"),
])
def test_bad_sweep_files_are_one_line_errors(tmp_path, text, message):
    body = text if text.startswith("scenario") else f'scenario = "hydraulic-slider-healthy"\n{text}'
    path = tmp_path / "t.toml"
    path.write_text(body)
    with pytest.raises(ConfigError) as err:
        load_sweep(path)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_bad_cell_is_refused_before_any_run(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text('scenario = "hydraulic-slider-healthy"\nplants = ["mujoco"]\n'
                    '[grid]\n"mismatch.load_mass" = [1.0, -2.0]\n')
    with pytest.raises(ConfigError, match=r"cell 1 \(mismatch.load_mass = -2.0; mujoco\): .*mismatch.load_mass"):
        run_sweep(path, tmp_path / "out", executor="serial", progress=False)
    assert not (tmp_path / "out" / "cells").exists()


def test_cells_that_are_one_run_are_refused(tmp_path):
    path = tmp_path / "t.toml"
    # one value written twice (10 and 10.0: issue 25, where the key keeps an int as an int)
    for values in ("[1.0, 1]", "[10, 10.0]"):
        path.write_text('scenario = "hydraulic-slider-healthy"\nplants = ["nominal"]\nduration = 1.0\n'
                        f'[grid]\n"mismatch.load_mass" = {values}\n')
        with pytest.raises(ConfigError, match="distinct values"):
            run_sweep(path, tmp_path / "out", executor="serial", progress=False)
    # two keys that set one thing
    path.write_text('scenario = "hydraulic-slider-healthy"\nplants = ["nominal"]\nduration = 1.0\n'
                    '[grid]\n"mismatch.load_mass" = [1.0]\n"mismatch" = [{load_mass = 1.0}]\n'
                    '[[cases]]\n"seed" = 1\n[[cases]]\n"seed" = 1.0\n')
    with pytest.raises(ConfigError):
        run_sweep(path, tmp_path / "out2", executor="serial", progress=False)


def test_cli_sweep_reports_and_exits(sweep_file, serial, capsys):
    assert main(["sweep", str(sweep_file), "--out", str(serial), "--executor", "serial"]) == 0
    assert "4 cells (all ok)" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", str(sweep_file), "--out", str(serial), "--executor", "thread"])
    assert exit_.value.code == 2 and "invalid choice: 'thread'" in capsys.readouterr().err


def test_run_never_overwrites_another_seeds_files(tmp_path, capsys):
    for seed in (None, 3, 4):
        argv = ["run", "uav-healthy", "--plant", "nominal", "--out", str(tmp_path), "--set", "duration=0.5",
                "--set", "metrics={}"]
        assert main(argv + ([] if seed is None else ["--seed", str(seed)])) == 0
    names = sorted(p.name for p in tmp_path.glob("*.json"))
    assert names == ["uav-healthy.nominal.json", "uav-healthy.nominal.seed3.json", "uav-healthy.nominal.seed4.json"]
    seeds = [json.loads((tmp_path / n).read_text())["seed"] for n in names]
    assert seeds == [0, 3, 4]


# --- the report ---------------------------------------------------------------------------------

def test_report_summarises_the_table_over_seeds(serial, tmp_path, capsys):
    from mjfault.report import summarise

    assert main(["report", str(serial / "results.parquet"), "--out", str(tmp_path)]) == 0
    written = capsys.readouterr().out
    assert "report.md" in written and "hydraulic-slider-actuator-fault.nominal.png" in written
    md = (tmp_path / "report.md").read_text()
    assert "## hydraulic-slider-actuator-fault [nominal]" in md
    assert ("| mismatch.load_mass | runs | lost control | diverged | n | sampled | nrmse smo/fa | nrmse uio/fp |"
            in md)
    summary = json.loads((tmp_path / "report.json").read_text())["headline"]
    rows = read_table(serial).to_pylist()
    entry = next(s for s in summary if s["column"] == "faults.smo/fa.nrmse" and s["set"]["mismatch.load_mass"] == 1.5)
    values = sorted(r["faults.smo/fa.nrmse"] for r in rows if r["set.mismatch.load_mass"] == 1.5)
    assert entry["seeds"] == 2 and entry["median"] == float(np.median(values))
    # two values: [min, max] is the only interval, and it covers the median with 50 %, said so
    assert (entry["low"], entry["high"], entry["level"]) == (values[0], values[1], 0.5)
    assert entry["sampled"] == "noise only"
    assert "0.5; 50.0%]" in md or "50.0%]" in md
    assert summarise(rows) == summary  # the same every time
    assert main(["report", str(tmp_path / "nothing.parquet")]) == 2


MUJOCO_SWEEP = SWEEP.replace('plants = ["nominal"]', 'plants = ["mujoco"]').replace("duration = 3.0", "duration = 1.0")


def test_mujoco_cells_in_batches_give_the_table_of_cells_one_by_one(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text(MUJOCO_SWEEP)
    run_sweep(path, tmp_path / "alone", executor="serial", progress=False, batch=1)
    run_sweep(path, tmp_path / "batched", executor="serial", progress=False)  # one batch of 4
    run_sweep(path, tmp_path / "pool", executor="process", workers=2, progress=False, batch=2)
    assert _bytes(tmp_path / "batched") == _bytes(tmp_path / "alone")
    assert _bytes(tmp_path / "pool") == _bytes(tmp_path / "alone")
    assert read_table(tmp_path / "alone" / "results.parquet").num_rows == 4


def test_a_bad_batch_size_is_refused(sweep_file, tmp_path):
    with pytest.raises(ConfigError, match=r"batch = 0; allowed: an integer 1\.\.4096"):
        run_sweep(sweep_file, tmp_path, executor="serial", progress=False, batch=0)


def test_report_figures_name_units_and_colour_each_observer_as_the_run_figures_do():
    """Issue 15: the committed flexible-link table (smo and kf over three knobs). The table
    sorts kf first; the colours follow the scenario's order (smo first, kf second), as in the
    run figures and recordings."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_hex

    from mjfault.report import METRIC_LABELS, figures, summarise

    rows = read_table(Path(__file__).parents[1] / "docs/robustness/flexible-link/results.parquet").to_pylist()
    (key, fig), = figures(summarise(rows)).items()
    assert key == ("flexible-link-paper", "mujoco")
    width, height = fig.get_size_inches()
    assert height <= 2 * width and fig.get_layout_engine() is not None
    axes = [ax for ax in fig.axes if ax.get_visible()]
    # issue 30: the families in words (no "false_alarm_rate [1]"), each row labelled once
    assert {ax.get_ylabel() for ax in axes} - {""} == {v for m, v in METRIC_LABELS.items() if m != "eta_percent"}
    assert {ax.get_xlabel() for ax in axes} - {""} == {
        "mismatch.link_mass (x the scenario's value)", "mismatch.joint_stiffness (x the scenario's value)",
        "mismatch.actuator_delay [s]"}
    assert len(fig.legends) == 1 and not any(ax.get_legend() for ax in axes)  # one legend, off the panels
    colours = {}
    for ax in axes:
        for line in ax.get_lines():
            if "/" in line.get_label():
                colours.setdefault(line.get_label().split("/")[0], set()).add(to_hex(line.get_color()))
    from mjfault.record import OBSERVER_COLOURS

    assert colours == {"smo": {to_hex([c / 255 for c in OBSERVER_COLOURS[0]])},
                       "kf": {to_hex([c / 255 for c in OBSERVER_COLOURS[1]])}}
    scale_axes = [ax for ax in axes if ax.get_xlabel().endswith("(x the scenario's value)")]
    assert scale_axes and all(any(np.allclose(line.get_xdata(), 1.0) for line in ax.get_lines()) for ax in scale_axes)
    plt.close(fig)


def test_a_report_of_one_knob_keeps_within_twice_its_width(serial):
    """Four metric families over one knob, in the run figures' panel sizes."""
    import matplotlib.pyplot as plt

    from mjfault.report import figures, summarise

    (fig,) = figures(summarise(read_table(serial).to_pylist())).values()
    width, height = fig.get_size_inches()
    assert height <= 2 * width
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert {ax.get_xlabel() for ax in visible} - {""} == {"mismatch.load_mass (x the scenario's value)"}
    plt.close(fig)


def test_the_long_form_of_the_table_is_the_wide_table_cell_by_cell(serial, tmp_path):
    """Issue 30: one row per cell and result (family, qualifier, subject, metric, value/text)."""
    from mjfault.sweep import long_form, split_result

    wide = read_table(serial)
    long = read_table(serial, form="long")
    ids = [c for c in long.column_names if c in wide.column_names]
    results = [c for c in wide.column_names if c not in ids]
    assert long.num_rows == wide.num_rows * len(results)
    rows = long.to_pylist()
    for i, cell in enumerate(wide.to_pylist()):
        for j, column in enumerate(results):
            row = rows[i * len(results) + j]
            assert (row["family"], row["qualifier"], row["subject"], row["metric"]) == split_result(column)
            value = cell[column]
            if isinstance(value, str):
                assert row["text"] == value and row["value"] is None
            elif value is None or (isinstance(value, float) and np.isnan(value)):
                assert row["value"] is None or np.isnan(row["value"])
            else:
                assert row["value"] == float(value) and row["text"] is None
            assert all(row[c] == cell[c] for c in ids if not (isinstance(cell[c], float) and np.isnan(cell[c])))
    assert split_result("matched.run.0.05.hinf/f_front.detected_within.0.1") == (
        "matched", "run.0.05", "hinf/f_front", "detected_within.0.1")
    assert split_result("states.smo.rmse") == ("states", "", "smo", "rmse")
    assert long_form(wide.slice(0, 0)).num_rows == 0
    with pytest.raises(ConfigError, match="form = 'tall'"):
        read_table(serial, form="tall")
    assert main(["report", str(serial / "results.parquet"), "--out", str(tmp_path), "--long"]) == 0
    import pyarrow.parquet as pq

    assert pq.read_table(tmp_path / "results.long.parquet").num_rows == long.num_rows
