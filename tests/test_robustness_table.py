"""The committed robustness tables (docs/robustness/) regenerate (issue 12).

`make robustness` reruns every cell (about twenty minutes on two cores); here two cells of each
committed table, the first and one from the middle, are run again from their sweep files and
every value of their rows compared with the committed one.

On this machine the tables come back byte for byte (a fresh clone's `make robustness` rewrote
every file unchanged). Another machine's solver path is not this one, and the issue's 1e-9 does
not survive it: under the design-portability test's perturbation of the design data (1e-9
relative, two seeds, the first and middle cells of every sweep) the committed numbers moved by
up to 1.5e-3 relative (the ill-conditioned 4WS design's output RMSE, the flexible link's SMO
NRMSE) and by at most 1.3e-8 elsewhere; counts, rates, statuses and set values did not move.
So numbers are held to 1e-2 relative (seven times that), everything else exactly, and the
design hashes not at all: they fingerprint the design's float inputs, which for an identified
design come from MuJoCo's linearization on that machine.
"""

import math
from pathlib import Path

import pytest

from mjfault.sweep import load_sweep, read_table, run_cell, sweep_cells

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = sorted(p for p in (ROOT / "benchmarks" / "robustness").glob("*.toml") if not p.name.endswith(".calibrate.toml"))
CALIBRATIONS = sorted((ROOT / "benchmarks" / "robustness").glob("*.calibrate.toml"))
REL = 1e-2  # measured worst 1.5e-3 under the portability perturbation (module docstring)


def test_every_sweep_file_has_its_committed_table():
    assert SWEEPS, "benchmarks/robustness/ holds the shipped sweeps"
    for path in SWEEPS:
        table = ROOT / "docs" / "robustness" / path.stem / "results.parquet"
        assert table.is_file(), f"{path.name}: run make robustness and commit docs/robustness/{path.stem}/"
        cells = sweep_cells(load_sweep(path))
        assert read_table(table).num_rows == len(cells) >= 64


@pytest.mark.parametrize("path", SWEEPS, ids=[p.stem for p in SWEEPS])
def test_committed_rows_regenerate(path):
    sweep = load_sweep(path)
    cells = sweep_cells(sweep)
    rows = read_table(ROOT / "docs" / "robustness" / path.stem / "results.parquet").to_pylist()
    for index in (0, len(cells) // 2 + 3):
        fresh, _ = run_cell(sweep, cells[index], None)
        committed = rows[index]
        # the table's columns are the union over its cells: another case's set.* is empty here
        assert committed["cell"] == index and set(fresh) <= set(committed)
        assert all(committed[k] is None for k in set(committed) - set(fresh))
        for key, value in fresh.items():
            old = committed[key]
            if key.startswith("design."):
                continue
            if isinstance(value, float) and isinstance(old, float) and not (math.isnan(value) and math.isnan(old)):
                assert math.isclose(value, old, rel_tol=REL, abs_tol=1e-12), (key, value, old)
            elif isinstance(value, float) and math.isnan(value):
                assert math.isnan(old), key
            else:
                assert value == old, (key, value, old)


@pytest.mark.parametrize("path", CALIBRATIONS, ids=[p.name.split(".")[0] for p in CALIBRATIONS])
def test_shipped_thresholds_regenerate(path):
    """Each shipped threshold is one healthy run's statistic (the k-th of K): that run, rerun from
    the calibration file, gives it again (the default level, every residual, the MuJoCo plant)."""
    from mjfault.calibration import calibration_sweep
    from mjfault.sweep import cell_scenario
    from mjfault.thresholds import load_thresholds, shipped_thresholds

    sweep = calibration_sweep(path)
    cells = sweep_cells(sweep)
    doc = load_thresholds(shipped_thresholds(cell_scenario(sweep, cells[0])["name"]))
    assert doc["calibration"]["sweep"] == f"benchmarks/robustness/{path.name}"
    rule, far = doc["default"]["rule"], doc["default"]["far"]
    entries = doc["kinds"]["mujoco"][rule][far]
    assert entries and all(e["K"] == sum(c.plant == "mujoco" for c in cells) for e in entries.values())
    fresh = {}
    for key, entry in entries.items():
        index = entry["from"]["cell"]
        if index not in fresh:
            fresh[index], _ = run_cell(sweep, cells[index], None)
        assert fresh[index]["seed"] == entry["from"]["seed"] and cells[index].plant == "mujoco"
        column = (f"residual_stats.{key}.max" if rule == "run" else f"residual_stats.{key}.quantiles.{far}")
        assert math.isclose(fresh[index][column], entry["threshold"], rel_tol=REL), (key, fresh[index][column])
