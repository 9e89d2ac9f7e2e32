"""The recording's blueprint (issue 15): fixed colours, thresholds as series of their own, alarms
and fault episodes on their own axis with a max aggregation, units in the view titles, noise
under the sensors, the summary tab first."""

import numpy as np
import pytest

import mjfault
from mjfault import record
from mjfault.record.blueprint import make_blueprint
from mjfault.record.layout import channels_of, colour_of


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run = mjfault.run("hydraulic-slider-combined", plant="nominal")
    return run, run.write(tmp_path_factory.mktemp("rec"))


def _views(container):
    out = []
    for c in container.contents:
        out += _views(c) if hasattr(c, "contents") and not hasattr(c, "origin") else [c]
    return out


def test_tabs_start_with_the_summary_and_views_name_their_units(run):
    r, _ = run
    meta = record.run_meta(r.result)
    bp = make_blueprint(channels_of(meta), meta)
    tabs = bp.root_container.contents
    assert [t.name for t in tabs] == ["summary", "faults", "residuals", "states", "disturbances", "sensors",
                                      "control"]
    # issue 30: a row per detected fault (its one fault view with every observer's estimate),
    # the residuals, and below them a 0/1 lane per alarm and one for the fault's episodes
    rows = tabs[0].contents
    faults = list(dict.fromkeys(d["fault"] for d in r.metrics_config["detection"]))
    assert len(rows) == len(faults)
    first_view, stack = rows[0].contents
    assert first_view.name == "fa [Pa]: true (black), smo (blue)"
    assert [v.name for v in stack.contents] == ["smo/fa [Pa]: smo/fa (blue), threshold (red)", "smo/fa alarm (0/1)",
                                                "fa episodes (0/1)"]
    assert sum(len(row.contents[1].contents) for row in rows) == (
        2 * len(r.metrics_config["detection"]) + len(faults))
    faults = [v.name.split(":")[0] for v in tabs[1].contents]
    assert faults == ["fa [Pa]", "fp [m]", "fv [m/s]"]  # the sensor noise is not a fault
    sensors = [v.name for v in tabs[5].contents]
    assert "position [m]: clean (black), measured (cyan)" in sensors
    assert any(n.startswith("noise (sensor noise)") for n in sensors)
    assert "load_pressure [Pa]: commanded (blue), applied (red)" in [v.name for v in tabs[6].contents]
    residuals = [v.name for v in tabs[2].contents if hasattr(v, "origin")]
    # every residual names its unit, a norm over outputs too; a threshold only where there is one
    assert "smo/output [norm: m, m/s]: smo/output (blue)" in residuals
    assert "uio/fp [m]: uio/fp (orange), threshold (red)" in residuals
    assert all("[" in n for n in residuals)


def _all_views(container):
    out = []
    for c in getattr(container, "contents", None) or []:
        out += [c] if hasattr(c, "origin") else _all_views(c)
    return out


def test_legends_are_off_the_data_and_lanes_are_fixed_0_1(run):
    """rerun draws a legend over the plot: every view hides it (the title names the series and
    their colours); the 0/1 lanes have a locked range just wider than [0, 1]."""
    r, _ = run
    meta = record.run_meta(r.result)
    bp = make_blueprint(channels_of(meta), meta)
    views = [v for tab in bp.root_container.contents for v in _all_views(tab)]
    series = [v for v in views if type(v).__name__ == "TimeSeriesView"]
    assert series and all(_legend_hidden(v) for v in series)
    lanes = [v for v in series if v.name.endswith("(0/1)")]
    assert lanes and all(_lane_range(v) == (-0.15, 1.15) for v in lanes)
    assert bp.collapse_panels  # the side panels closed: the plots get the width


def _props(view):
    return {type(p).__name__: p for p in view.properties.values()} if hasattr(view, "properties") else {}


def _legend_hidden(view):
    legend = _props(view).get("PlotLegend")
    return legend is not None and not bool(legend.visible.as_arrow_array()[0].as_py())


def _lane_range(view):
    axis = _props(view).get("ScalarAxis")
    return tuple(axis.range.as_arrow_array()[0].as_py()) if axis is not None else None


def test_colours_are_fixed_and_distinct_where_they_must_be(run):
    r, _ = run
    meta = record.run_meta(r.result)
    channels = {c.path: c for c in channels_of(meta)}
    observers = record.observer_order(meta["channels"])
    assert observers == ["smo", "uio"]
    colour = {p: colour_of(c, observers) for p, c in channels.items()}
    assert colour["/faults/true/fa"] == record.TRUTH != colour["/faults/estimated/smo/fa"]
    assert colour["/faults/estimated/smo/fa"] != colour["/faults/estimated/uio/fp"]  # one per observer
    assert colour["/control/commanded/load_pressure"] != colour["/control/applied/load_pressure"]
    assert colour["/sensors/clean/position"] != colour["/sensors/measured/position"]
    assert colour["/alarms/smo/fa"] != colour["/faults/active/fa"]


def test_thresholds_are_series_and_read_back(run):
    r, paths = run
    rec = mjfault.read_rrd(paths["rrd"])
    for d in r.metrics_config["detection"]:
        series = rec.series[f"/thresholds/{d['residual']}"]
        assert series.shape == (r.n,) and np.all(series == d["threshold"])
    assert rec.result.units == r.units and rec.result.fault_kinds["noise"] == "sensor noise"


@pytest.fixture(scope="module")
def overlay(tmp_path_factory):
    """The car on both plant kinds (MuJoCo's plant has states the nominal one has not)."""
    out = tmp_path_factory.mktemp("overlay")
    runs = [mjfault.run("car-4ws-faults-apart-dry", plant=kind) for kind in ("nominal", "mujoco")]
    paths = [run.write(out)["rrd"] for run in runs]
    from mjfault.record.viewer import overlay_recording

    overlay_recording(paths, out / "overlay.rrd")
    return runs, paths, out / "overlay.rrd"


def test_an_overlay_holds_each_run_under_its_label_value_for_value(overlay):
    from mjfault.record.decoder import DECODER

    runs, _, path = overlay
    decoded = DECODER.decode(path)

    def series(entity, n):
        a = np.full(n, np.nan)
        for k, v in decoded["parts"][entity]:
            a[k] = v
        return a

    for run in runs:
        label = run.plant  # the plant kinds differ: they name the runs
        assert np.array_equal(series(f"/runs/{label}/faults/estimated/hinf/f_front", run.n),
                              run.faults_est["hinf/f_front"])
        for j, name in enumerate(run.state_names):
            assert np.array_equal(series(f"/runs/{label}/plant/state/{name}", run.n), run.state[:, j])
        assert np.all(series(f"/runs/{label}/thresholds/hinf/f_front", run.n) == next(
            d["threshold"] for d in run.metrics_config["detection"] if d["residual"] == "hinf/f_front"))
    assert "/overlay" in decoded["entities"]


def test_an_overlay_view_holds_every_runs_copy_and_a_lane_per_run(overlay):
    from mjfault.record.writer import overlay_blueprint

    runs, _, _ = overlay
    bp = overlay_blueprint([r.result for r in runs], ["nominal", "mujoco"])
    tabs = {t.name: t for t in bp.root_container.contents}
    assert "status" not in tabs and list(tabs)[0] == "summary"
    views = {v.name: v for v in _all_views(tabs["summary"])}
    fault_view = next(v for n, v in views.items() if n.startswith("f_front [rad]"))
    contents = str(fault_view.contents)
    assert "/runs/nominal/faults/true/f_front" in contents and "/runs/mujoco/faults/true/f_front" in contents
    assert {n for n in views if n.endswith("(0/1)")} >= {"hinf/f_front alarm, nominal (0/1)",
                                                         "hinf/f_front alarm, mujoco (0/1)",
                                                         "f_front episodes, nominal (0/1)",
                                                         "f_front episodes, mujoco (0/1)"}
    # a state only the MuJoCo plant has: its view holds the MuJoCo run's alone
    only = [n for n in runs[1].state_names if n not in runs[0].state_names]
    assert only
    state_views = {v.name.split(" [")[0].split(":")[0]: v for v in _all_views(tabs["states"])}
    assert "/runs/mujoco/" in str(state_views[only[0]].contents)
    assert "/runs/nominal/" not in str(state_views[only[0]].contents)


def test_an_overlay_takes_its_length_and_detections_from_every_run():
    """Runs that differ in length and in their detection tables, labelled by seed: the time axis
    spans the longest run, the summary has the detections of any run, lane titles read the
    labels as written (not their escaped entity paths)."""
    from mjfault.record.writer import overlay_blueprint, overlay_labels

    first = mjfault.run(mjfault.load("hydraulic-slider-combined", duration=5.0, **{"metrics.detection": []}),
                        plant="nominal")
    second = mjfault.run("hydraulic-slider-combined", plant="nominal", seed=3)
    results = [first.result, second.result]
    labels = overlay_labels(results, ["a", "b"])
    assert labels == ["seed 0", "seed 3"]
    bp = overlay_blueprint(results, labels)
    tabs = {t.name: t for t in bp.root_container.contents}
    assert "summary" in tabs
    views = _all_views(tabs["summary"])
    lanes = [v.name for v in views if v.name.endswith("(0/1)")]
    assert "smo/fa alarm, seed 3 (0/1)" in lanes and not any("\\" in n for n in lanes)
    assert "smo/fa alarm, seed 0 (0/1)" not in lanes  # the first run has no alarms
    axis = _props(views[1]).get("TimeAxis")
    end_ns = axis.view_range.as_arrow_array()[0].as_py()["end"]  # [ns]
    assert end_ns >= (second.n - 1) * second.result.control_dt * 1e9


def test_overlaid_runs_are_told_apart_by_shade_and_label():
    from mjfault.record.writer import overlay_labels
    from mjfault.style import TRUTH, run_shade

    assert run_shade(TRUTH, 0, 2) == TRUTH and run_shade(TRUTH, 1, 2)[0] > 150  # black, then grey
    shades = [run_shade(record.OBSERVER_COLOURS[0], i, 4) for i in range(4)]
    assert len(set(shades)) == 4 and all(b[0] > a[0] for a, b in zip(shades, shades[1:]))

    class R:  # (the fields the labels read)
        def __init__(self, plant, seed):
            self.plant, self.seed = plant, seed

    assert overlay_labels([R("nominal", 0), R("mujoco", 0)], ["a", "b"]) == ["nominal", "mujoco"]
    assert overlay_labels([R("mujoco", 0), R("mujoco", 3)], ["a", "b"]) == ["seed 0", "seed 3"]
    assert overlay_labels([R("mujoco", 0), R("mujoco", 0)], ["mass-1.0", "mass-1.2"]) == ["mass-1.0", "mass-1.2"]
    assert overlay_labels([R("mujoco", 0), R("mujoco", 0)], ["x", "x"]) == ["1: x", "2: x"]


def test_an_overlay_refuses_other_scenarios_and_too_many_runs_in_one_line(overlay, tmp_path):
    import subprocess
    import sys

    import os

    _, paths, _ = overlay
    other = mjfault.run("hydraulic-slider-healthy", plant="nominal").write(tmp_path)["rrd"]
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    for files, needle in (([*paths, other], "view: an overlay needs runs of one scenario;"),
                          ([paths[0]] * 5, "view: 5 recordings; an overlay takes 2..4")):
        out = subprocess.run([sys.executable, "-m", "mjfault.cli", "view", *map(str, files), "--web", "--seconds", "1"],
                             capture_output=True, text=True, timeout=300, env={**os.environ, "TMPDIR": str(scratch)})
        assert out.returncode == 2 and needle in out.stderr and len(out.stderr.strip().splitlines()) == 1, out
    assert not list(scratch.iterdir())  # the half-made overlay was removed
