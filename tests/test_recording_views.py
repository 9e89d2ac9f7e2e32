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
    summary = [v.name for v in tabs[0].contents]
    assert summary[:3] == ["fa [Pa]", "smo/fa [Pa] and threshold", "smo/fa: alarm, fa episode (0/1)"]
    assert len(summary) == 3 * len(r.metrics_config["detection"])
    faults = [v.name for v in tabs[1].contents]
    assert faults == ["fa [Pa]", "fp [m]", "fv [m/s]"]  # the sensor noise is not a fault
    sensors = [v.name for v in tabs[5].contents]
    assert "position [m]" in sensors and any(n.startswith("noise (sensor noise)") for n in sensors)
    assert "load_pressure [Pa]" in [v.name for v in tabs[6].contents]
    residuals = [v.name for v in tabs[2].contents]
    # every residual names its unit, a norm over outputs too; "and threshold" only with one
    assert "smo/output [norm: m, m/s]" in residuals and "uio/fp [m] and threshold" in residuals
    assert all("[" in n for n in residuals if ": alarm" not in n)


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
