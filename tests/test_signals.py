"""One schema of a run's signal groups (mjfault.signals) that the result, the runner, the
recorder, the readers, the tidy table and the envs all read; and the Session's read-only view."""

import ast
from pathlib import Path

import numpy as np
import pytest

import mjfault
from mjfault import signals, tidy
from mjfault.record import read_npz, read_rrd
from mjfault.sim.result import SimResult
from mjfault.sim.runner import Session

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    run = mjfault.run(mjfault.load("hydraulic-slider-combined", duration=2.0), "nominal")
    return run.result, run.write(tmp_path_factory.mktemp("signals"))


def test_every_array_of_a_result_is_a_group_of_the_schema(written):
    result, _ = written
    arrays = {name for name, value in vars(result).items() if name != "t" and (
        isinstance(value, np.ndarray) or (isinstance(value, dict) and value
                                          and all(isinstance(v, np.ndarray) for v in value.values())))}
    assert arrays <= {g.field for g in signals.GROUPS}
    assert {g.field for g in signals.GROUPS} <= set(SimResult.__dataclass_fields__)
    assert sorted(signals.TIDY_ORDER) == sorted(g.field for g in signals.GROUPS)


def test_the_npz_holds_exactly_the_schema_groups(written):
    result, files = written
    with np.load(files["npz"], allow_pickle=False) as z:
        members = set(z.files)
    expected = {"meta", "t", *signals.NAME_LISTS}
    for g in signals.GROUPS:
        value = getattr(result, g.field)
        expected |= {g.field} if g.kind == "matrix" else {f"{g.field}/{k}" for k in value}
    # and each thresholded residual's threshold (a 0-d array)
    expected |= {f"thresholds/{d['residual']}" for d in result.metrics_config.get("detection", [])
                 if d["residual"] in result.residuals}
    assert members == expected
    back = read_npz(files["npz"])
    for g in signals.GROUPS:
        a, b = getattr(result, g.field), getattr(back, g.field)
        if g.kind == "matrix":
            np.testing.assert_array_equal(a, b)
        else:
            assert list(a) == list(b)
            for k in a:
                np.testing.assert_array_equal(a[k], b[k])
                assert (b[k].dtype == bool) == g.boolean


def test_recording_entities_sit_under_their_groups_prefixes(written):
    result, files = written
    run = read_rrd(files["rrd"])
    prefixes = ["/" + "/".join(g.entity) + "/" for g in signals.GROUPS]
    series = [p for p in run.series if not p.startswith(("/thresholds/", "/envelope/"))]
    assert series and all(any(p.startswith(pre) for pre in prefixes) for p in series)
    for g in signals.GROUPS:
        if g.kind == "dict":
            for key in getattr(result, g.field):
                assert "/" + "/".join((*g.entity, key)) in run.series


def test_the_tidy_table_names_its_signals_from_the_schema(written):
    result, _ = written
    table = tidy.tidy_table(result)
    assert set(table.column("signal").to_pylist()) <= {g.tidy for g in signals.GROUPS} | {"threshold"}
    for g in signals.GROUPS:
        assert f"``{g.tidy}``" in tidy.__doc__, g.tidy  # the docstring's table lists it


def test_the_tidy_table_and_the_npz_carry_units_and_thresholds(written, tmp_path):
    """Issue 30: the run's arrays and the tidy table carried no thresholds, the table no units."""
    import pyarrow.compute as pc

    from mjfault.record import write_npz

    result, _ = written
    table = tidy.tidy_table(result)
    rows = table.to_pylist()
    for row in rows[:: max(1, len(rows) // 500)]:  # a sample of every kind of row
        group = next((g for g in signals.GROUPS if g.tidy == row["signal"]), None)
        if group is not None and group.boolean:
            assert row["unit"] == ""
    state = table.filter(pc.equal(table["signal"], "state"))
    names_units = {(r["name"], r["unit"]) for r in state.select(["name", "unit"]).to_pylist()}
    assert names_units == {(n, result.unit("state", n)) for n in result.state_names}
    detection = {d["residual"]: d["threshold"] for d in result.metrics_config["detection"]}
    assert detection
    thresholds = table.filter(pc.equal(table["signal"], "threshold"))
    got = {f"{r['source']}/{r['name']}": r["value"] for r in thresholds.to_pylist()}
    assert got == {k: v for k, v in detection.items() if k in result.residuals}
    path = write_npz(result, tmp_path / "run.npz")
    with np.load(path) as z:
        for key, value in got.items():
            assert float(z[f"thresholds/{key}"]) == value


def test_a_sessions_view_is_read_only_and_follows_the_run():
    s = Session(mjfault.load("hydraulic-slider-combined", duration=0.5).resolved(), "nominal")
    s.reset()
    view = s.view
    for _ in range(10):
        s.step()
    k = s.k
    np.testing.assert_array_equal(view.state[:k], s.state[:k])
    assert view.times[k - 1] == s.t[k - 1]
    with pytest.raises(ValueError, match="read-only"):
        view.state[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        view.residual_rows[0, 0] = 1.0
    key = next(iter(view.faults_est))
    with pytest.raises(TypeError):
        view.faults_est[key] = np.zeros(3)  # the mapping itself is read-only too
    assert view.scalar_columns and all(len(c) == 3 for c in view.scalar_columns)


def test_the_envs_read_no_private_session_attribute():
    """envs/ reads a run through Session.view and Session's public API, never ``s._name``."""
    offenders = []
    for path in sorted((ROOT / "mjfault" / "envs").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                    and isinstance(node.value, ast.Name) and node.value.id in ("s", "s0", "session")):
                offenders.append(f"{path.name}:{node.lineno} {node.value.id}.{node.attr}")
    assert offenders == []
