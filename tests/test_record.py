"""Recording round trips: .rrd (read back with rerun's reader), .npz, .json."""

import json

import numpy as np
import pytest

import mjfault.record as record
from mjfault.record import writer
from mjfault.errors import ConfigError
from mjfault.metrics import compute_metrics, metrics_for
from mjfault.sim.result import SimResult

CONTROL_DT = 0.01


def synthetic_result(n=500, nx=3, ny=2, nu=1, extra_states=0, seed=0):
    rng = np.random.default_rng(seed)
    nx += extra_states
    t = np.arange(n) * CONTROL_DT
    state_names = tuple(f"x{i}" for i in range(nx))
    state = np.cumsum(rng.normal(size=(n, nx)), axis=0) * 0.01
    y_clean = state[:, :ny] + 0.0
    y_meas = y_clean + rng.normal(scale=0.01, size=(n, ny))
    y_meas[100:140, 1] = np.nan  # dropout of sensor y1
    u_cmd = np.sin(t)[:, None] * np.ones((1, nu))
    fa_active = (t >= 1.0) & (t < 2.5)
    fs_active = (t >= 3.0) & (t < 3.5)
    fa = np.where(fa_active, 0.5 * (t - 1.0), 0.0)
    fs = np.where(fs_active, 0.2, 0.0)
    u_applied = u_cmd + fa[:, None]
    faults_est = {
        "sto/fa": fa + rng.normal(scale=0.02, size=n),
        "smo/fa": fa + rng.normal(scale=0.05, size=n),
        "smo/fs": fs + rng.normal(scale=0.01, size=n),
    }
    faults_est["sto/fa"][:5] = np.nan  # observer not started yet
    residuals = {"sto/r": np.abs(faults_est["smo/fa"]), "smo/r_s": np.abs(rng.normal(size=n))}
    alarms = {"sto/r": residuals["sto/r"] > 0.1, "smo/r_s": residuals["smo/r_s"] > 2.0}
    return SimResult(
        scenario="synthetic", plant="mujoco", seed=seed, physics_dt=1e-4, control_dt=CONTROL_DT,
        t=t, state_names=state_names, state=state,
        output_names=tuple(f"y{i}" for i in range(ny)), y_clean=y_clean, y_meas=y_meas,
        input_names=tuple(f"u{i}" for i in range(nu)), u_cmd=u_cmd, u_applied=u_applied,
        faults_true={"fa": fa, "fs": fs}, faults_active={"fa": fa_active, "fs": fs_active},
        disturbances_true={"xi": np.cos(t)},
        faults_est=faults_est,
        disturbances_est={"smo/xi": np.cos(t) + 0.01},
        state_est={"sto": state + 0.01, "smo": state - 0.02},
        residuals=residuals, alarms=alarms,
        physics_steps=n * 100, control_steps=n, wall_time_s=1.25, status="ok",
        metrics_config={
            "window": [0.5, 4.5], "band": 0.1, "fault_windows": {"fa": [1.0, 2.5]},
            "detection": [
                {"residual": "sto/r", "fault": "fa", "threshold": 0.1},
                {"residual": "smo/r_s", "fault": "fs", "threshold": 2.0},
            ],
        },
    )


def expected_paths(r: SimResult):
    p = {"/meta"}
    p |= {f"/plant/state/{s}" for s in r.state_names}
    p |= {f"/sensors/clean/{s}" for s in r.output_names}
    p |= {f"/sensors/measured/{s}" for s in r.output_names}
    p |= {f"/control/commanded/{s}" for s in r.input_names}
    p |= {f"/control/applied/{s}" for s in r.input_names}
    p |= {f"/faults/true/{f}" for f in r.faults_true}
    p |= {f"/faults/active/{f}" for f in r.faults_active}
    p |= {f"/faults/estimated/{k}" for k in r.faults_est}
    p |= {f"/disturbances/true/{k}" for k in r.disturbances_true}
    p |= {f"/disturbances/estimated/{k}" for k in r.disturbances_est}
    p |= {f"/estimates/state/{o}/{s}" for o in r.state_est for s in r.state_names}
    p |= {f"/residuals/{k}" for k in r.residuals}
    p |= {f"/alarms/{k}" for k in r.alarms}
    p |= {f"/control/internal/{k}" for k in r.controller_signals}
    # each detection threshold as a series of its own (issue 15)
    p |= {f"/thresholds/{d['residual']}" for d in r.metrics_config.get("detection", [])
          if d["residual"] in r.residuals}
    return p


def assert_close_nested(a, b, rel):
    """Equal structure; floats equal to ``rel`` (None only where None)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            assert_close_nested(a[k], b[k], rel)
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_close_nested(x, y, rel)
    elif isinstance(a, float):
        assert isinstance(b, float) and b == pytest.approx(a, rel=rel, abs=0.0)
    else:
        assert a == b


@pytest.fixture
def written(tmp_path):
    r = synthetic_result()
    m = metrics_for(r)
    paths = record.write_run(r, m, tmp_path / "out", "run1")
    return r, m, paths, tmp_path / "out"


def test_write_run_files_and_no_temporaries(written):
    r, m, paths, out = written
    assert set(paths) == {"rrd", "npz", "json"}
    assert sorted(p.name for p in out.iterdir()) == ["run1.json", "run1.npz", "run1.rrd"]
    assert json.loads(paths["json"].read_text()) == json.loads(json.dumps(m))


def test_npz_round_trip_exact(written):
    r, _, paths, _ = written
    with np.load(paths["npz"], allow_pickle=False) as z:
        assert "faults_est/sto/fa" in z.files and "state_names" in z.files
        assert z["state_names"].dtype.kind == "U"
    back = record.read_npz(paths["npz"])
    for name in ("t", "state", "y_clean", "y_meas", "u_cmd", "u_applied"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    for group in ("faults_true", "faults_active", "disturbances_true", "faults_est",
                  "disturbances_est", "state_est", "residuals", "alarms"):
        a, b = getattr(r, group), getattr(back, group)
        assert a.keys() == b.keys()
        for k in a:
            assert b[k].dtype == a[k].dtype
            np.testing.assert_array_equal(b[k], a[k])  # NaN == NaN here
    assert back.state_names == r.state_names and back.output_names == r.output_names
    assert (back.scenario, back.plant, back.seed, back.physics_dt, back.control_dt) == (
        r.scenario, r.plant, r.seed, r.physics_dt, r.control_dt)
    assert back.metrics_config == r.metrics_config
    assert (back.physics_steps, back.control_steps, back.status) == (50000, 500, "ok")


def test_rrd_entities_counts_meta_and_metrics(written):
    r, m, paths, _ = written
    rec = record.read_rrd(paths["rrd"])
    assert rec.application_id == "mjfault"
    assert rec.recording_name == "run1"
    assert rec.has_blueprint
    assert set(rec.entity_paths) == expected_paths(r)
    scalar_paths = expected_paths(r) - {"/meta"}
    # states 3, sensors 2x2, inputs 2, faults 2+2+3, disturbances 2, estimates 6, res+alarms 4,
    # thresholds 2
    assert len(scalar_paths) == 3 + 4 + 2 + 7 + 2 + 6 + 4 + 2
    assert rec.sample_counts == {p: 500 for p in scalar_paths}
    assert rec.time_range["step"] == (0.0, 499.0)
    assert rec.time_range["sim_time"] == pytest.approx((0.0, 4.99), abs=1e-9)
    assert rec.meta["control_dt"] == CONTROL_DT and rec.meta["n"] == 500
    assert rec.meta["metrics_config"] == r.metrics_config
    np.testing.assert_array_equal(rec.result.t, np.arange(500) * CONTROL_DT)

    # float64 values survive exactly, NaN dropout included
    ym = rec.series["/sensors/measured/y1"]
    assert np.isnan(ym[100:140]).all() and np.isfinite(ym[:100]).all()
    np.testing.assert_array_equal(rec.result.y_meas, r.y_meas)
    np.testing.assert_array_equal(rec.result.faults_est["sto/fa"], r.faults_est["sto/fa"])
    np.testing.assert_array_equal(rec.result.state_est["smo"], r.state_est["smo"])
    np.testing.assert_array_equal(rec.result.alarms["sto/r"], r.alarms["sto/r"])
    assert rec.result.faults_active["fa"].dtype == bool

    # the arrays are also attributes of the recorded run itself
    assert rec.state_names == r.state_names and rec.meta["state_names"] == list(r.state_names)
    np.testing.assert_array_equal(rec.residuals["smo/r_s"], r.residuals["smo/r_s"])
    recomputed = rec.metrics()
    original = compute_metrics(
        r.t, r.faults_true, r.faults_active, r.faults_est, r.residuals, r.alarms,
        r.metrics_config, state=r.state, state_est=r.state_est, state_names=r.state_names,
        disturbances_true=r.disturbances_true, disturbances_est=r.disturbances_est)
    assert_close_nested(original, recomputed, rel=1e-9)
    assert recomputed["disturbances"]["smo/xi"]["rmse"] == pytest.approx(0.01, rel=1e-12)
    assert_close_nested(m, recomputed, rel=1e-9)
    # the synthetic run exercises the detection paths, not only None branches
    assert m["detection"]["sto/r"]["episodes"] == 1
    assert m["detection"]["sto/r"]["detection_delay_s"] is not None


def test_write_rrd_alone_and_json(tmp_path):
    r = synthetic_result(n=50)
    p = record.write_rrd(r, tmp_path / "a.rrd")
    rec = record.read_rrd(p)
    assert rec.recording_name == "a"
    assert all(c == 50 for c in rec.sample_counts.values())
    record.write_json({"x": 1.5, "y": None}, tmp_path / "m.json")
    assert json.loads((tmp_path / "m.json").read_text()) == {"x": 1.5, "y": None}
    with pytest.raises(ConfigError, match="NaN"):
        record.write_json({"x": float("nan")}, tmp_path / "bad.json")
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.rrd", "m.json"]


def test_failure_while_writing_leaves_no_final_file(tmp_path, monkeypatch):
    r = synthetic_result(n=100)
    out = tmp_path / "out"
    calls = {"n": 0}
    real = writer.rr.Scalars.columns

    def flaky(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 7:  # fail in the middle of the .rrd
            raise RuntimeError("disk on fire")
        return real(*a, **kw)

    monkeypatch.setattr(writer.rr.Scalars, "columns", flaky)
    with pytest.raises(RuntimeError, match="disk on fire"):
        record.write_run(r, metrics_for(r), out, "run")
    assert list(out.iterdir()) == []
    with pytest.raises(RuntimeError, match="disk on fire"):
        calls["n"] = 0
        record.write_rrd(r, out / "single.rrd")
    assert list(out.iterdir()) == []
    monkeypatch.undo()

    # the .npz fails after the .rrd temporary was complete: still nothing renamed
    def boom(*a, **kw):
        raise OSError("no space left")

    monkeypatch.setattr(writer.np, "savez", boom)
    with pytest.raises(OSError, match="no space"):
        record.write_run(r, metrics_for(r), out, "run")
    assert list(out.iterdir()) == []

    # an earlier complete file is kept intact when a rewrite fails
    monkeypatch.undo()
    record.write_npz(r, out / "keep.npz")
    before = (out / "keep.npz").read_bytes()
    monkeypatch.setattr(writer.np, "savez", boom)
    with pytest.raises(OSError):
        record.write_npz(r, out / "keep.npz")
    assert (out / "keep.npz").read_bytes() == before
    assert [q.name for q in out.iterdir()] == ["keep.npz"]


def test_bad_inputs(tmp_path):
    r = synthetic_result(n=20)
    with pytest.raises(ConfigError, match="stem"):
        record.write_run(r, {}, tmp_path, "a/b")
    r.residuals["noslash"] = np.zeros(20)
    with pytest.raises(ConfigError, match="noslash"):
        record.write_rrd(r, tmp_path / "x.rrd")
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "junk.rrd").write_bytes(b"not an rrd")
    with pytest.raises(ConfigError, match="junk.rrd: not a readable .rrd"):
        record.read_rrd(tmp_path / "junk.rrd")
    with pytest.raises(ConfigError, match="does not exist"):
        record.read_rrd(tmp_path / "missing.rrd")

    # a valid .rrd of another application is refused by name
    rec = writer.rr.RecordingStream("not_mjfault", recording_id="x")
    with rec:
        rec.save(tmp_path / "other.rrd")
        rec.log("/a", writer.rr.Scalars(1.0))
    rec.disconnect()
    with pytest.raises(ConfigError, match="'mjfault'; found \\['not_mjfault'\\]"):
        record.read_rrd(tmp_path / "other.rrd")


def test_a_long_run_records_every_sample(tmp_path):
    """20 000 instants of 33 scalar entities: every sample of every entity comes back (the
    write and read times are benchmarks/plant_io_speed.py's)."""
    # 33 scalar entities: 4 states (+8 estimates), the 19 other channels of the fixture and
    # its 2 detection thresholds
    r = synthetic_result(n=20000, extra_states=1)
    n_entities = len(expected_paths(r)) - 1
    assert n_entities == 33
    record.write_rrd(r, tmp_path / "big.rrd")
    rec = record.read_rrd(tmp_path / "big.rrd")
    assert all(c == 20000 for c in rec.sample_counts.values())
    np.testing.assert_array_equal(rec.state, r.state)


def test_runs_recorded_before_the_newer_groups_still_read(tmp_path):
    """A version-1 file from before controller signals and output estimates existed."""
    import json
    import zipfile

    r = synthetic_result(n=20)
    path = record.write_npz(r, tmp_path / "new.npz")
    old = tmp_path / "old.npz"
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"][()]))
    for group in ("controller_signals", "outputs_est"):
        del meta["channels"][group]
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(old, **arrays)
    assert zipfile.is_zipfile(old)
    back = record.read_npz(old)
    assert back.controller_signals == {} and back.outputs_est == {}
    np.testing.assert_array_equal(back.y_meas, r.y_meas)


def test_reading_a_recording_leaves_no_file_open(written, tmp_path):
    """The reader's worker process and its pipes and log are closed at exit (``-X dev`` shows
    any file left to the garbage collector as a ResourceWarning); a damaged file too."""
    import subprocess
    import sys

    _, _, files, _ = written
    broken = tmp_path / "broken.rrd"
    broken.write_bytes(files["rrd"].read_bytes()[:5000])
    # the worker killed between two reads (restarted), and during one (as if it died on the
    # file: poll() found it alive), then read again
    code = ("import sys, mjfault.record as r\n"
            "good, broken = sys.argv[1:]\n"
            "r.read_rrd(good)\n"
            "try:\n    r.read_rrd(broken)\nexcept r.ConfigError as e:\n    print('refused:', e)\n"
            "from mjfault.record.decoder import DECODER as d\n"
            "d._proc.kill(); d._proc.wait()\n"
            "r.read_rrd(good)\n"
            "d._proc.kill(); d._proc.wait(); d._proc.poll = lambda: None\n"
            "try:\n    r.read_rrd(good)\nexcept r.ConfigError as e:\n    print('died:', e)\n"
            "r.read_rrd(good)\n")
    out = subprocess.run([sys.executable, "-X", "dev", "-c", code, str(files["rrd"]), str(broken)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "refused: " in out.stdout and "died: " in out.stdout and "rerun's reader died" in out.stdout
    assert "ResourceWarning" not in out.stderr, out.stderr
