"""The committed robustness tables (docs/robustness/) regenerate on this machine (issue 12).

`make robustness` reruns every cell (about twenty minutes on two cores); here two cells of each
committed table, the first and one from the middle, are run again from their sweep files and
every value of their rows compared with the committed one: numbers to 1e-9 relative (the
issue's bar for another machine), everything else equal.
"""

import math
from pathlib import Path

import pytest

from mjfault.sweep import load_sweep, read_table, run_cell, sweep_cells

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = sorted((ROOT / "benchmarks" / "robustness").glob("*.toml"))


def test_every_sweep_file_has_its_committed_table():
    assert SWEEPS, "benchmarks/robustness/ holds the shipped sweeps"
    for path in SWEEPS:
        table = ROOT / "docs" / "robustness" / path.stem / "results.parquet"
        assert table.is_file(), f"{path.name}: run make robustness and commit docs/robustness/{path.stem}/"
        cells = sweep_cells(load_sweep(path))
        assert read_table(table).num_rows == len(cells) >= 150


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
            if isinstance(value, float) and isinstance(old, float) and not (math.isnan(value) and math.isnan(old)):
                assert abs(value - old) <= 1e-9 * max(abs(old), 1e-300) or value == old, (key, value, old)
            elif isinstance(value, float) and math.isnan(value):
                assert math.isnan(old), key
            else:
                assert value == old, (key, value, old)
