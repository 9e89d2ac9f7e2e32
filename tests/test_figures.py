"""The run figures (mjfault.plotting), checked from the matplotlib objects: units on the axes,
fault episodes shaded and transients clipped on the residual panels, sizes and layouts."""

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PolyCollection

import mjfault

# one scenario per plant (the nominal plant: fast; the car on MuJoCo: its 23 control panels)
RUNS = [("hydraulic-slider-combined", "nominal"), ("flexible-link-paper", "nominal"),
        ("car-4ws-faults-apart-dry", "mujoco"), ("car-lane-keeping-sensor-faults", "nominal"),
        ("uav-model-1", "nominal")]


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


@pytest.fixture(scope="module", params=RUNS, ids=[f"{s}-{p}" for s, p in RUNS])
def run(request):
    scenario, plant = request.param
    return mjfault.run(scenario, plant=plant)


def _axes(fig):
    return [ax for ax in fig.axes if ax.get_visible()]


def test_no_figure_is_taller_than_twice_its_width(run):
    figures = run.figures()
    assert {"summary", "faults", "states", "control"} <= set(figures)
    for name, fig in figures.items():
        width, height = fig.get_size_inches()
        assert height <= 2 * width, (name, width, height)
        assert fig.get_suptitle().startswith(f"{run.result.scenario} [{run.plant}]")
        plt.close(fig)


def test_every_plant_channel_axis_names_its_unit(run):
    figures = run.figures()
    units = run.units
    for group in ("state", "output", "input"):
        assert all(units[group][n] for n in units[group]), (group, units[group])
    labels = [ax.get_ylabel() for ax in _axes(figures["control"])]
    for j, name in enumerate(run.output_names):
        assert f"output {name} [{units['output'][name]}]" in labels
    for name in run.input_names:
        assert f"input {name} [{units['input'][name]}]" in labels
    state_labels = [ax.get_ylabel() for ax in _axes(figures["states"])]
    for name in run.state_names:
        assert f"{name} [{units['state'][name]}]" in state_labels
    for fig in figures.values():
        bottoms = [ax.get_xlabel() for ax in _axes(fig) if ax.get_xlabel()]
        assert bottoms and all(label.endswith("]") for label in bottoms)
        plt.close(fig)


def test_injected_faults_have_the_unit_of_their_channel(run):
    for name, unit in run.units["fault"].items():
        if name == "noise":
            continue
        assert unit, name
        assert run.units["estimate"].get(next((k for k in run.faults_est if k.endswith(f"/{name}")), ""), unit) == unit


def test_estimates_of_faults_a_healthy_run_does_not_inject_name_their_unit():
    run = mjfault.run("car-4ws-healthy", plant="nominal")
    assert not [k for k in run.faults_true if k != "noise"]
    labels = [ax.get_ylabel() for ax in _axes(run.figures()["faults"])]
    assert "fault f_front (not injected) [rad]" in labels and "fault f_rear (not injected) [rad]" in labels


def test_residual_panels_shade_the_fault_episodes_and_clip_the_transient(run):
    fig = run.figures().get("residuals")
    if fig is None:
        pytest.skip("no residuals")
    detection = {d["residual"]: d for d in run.metrics_config["detection"]}
    panels = {ax.get_ylabel().split(" [")[0]: ax for ax in _axes(fig)}
    assert set(panels) == set(run.residuals)
    assert all(ax.get_ylabel().endswith("]") for ax in _axes(fig))  # norms over outputs too
    for key, d in detection.items():
        ax = panels[key]
        episodes = run.faults_active.get(d["fault"], np.zeros(run.n, bool))
        shaded = [c for c in ax.collections if isinstance(c, PolyCollection)]
        if episodes.any():
            assert shaded, key  # the detected fault's episodes (and the alarms) are drawn
        assert any(np.allclose(line.get_ydata(), d["threshold"]) for line in ax.get_lines()), key
        lo, hi = ax.get_ylim()
        assert lo <= 0 < d["threshold"] < hi  # the threshold is inside the panel
        after = run.residuals[key][run.t >= run.metrics_config["window"][0]]
        assert hi >= np.nanmax(after)  # the scored part is whole; only the start-up is clipped
    plt.close(fig)


def test_the_slider_start_up_spike_does_not_flatten_a_small_threshold():
    """The issue's case: uio/fv's 0.00052 threshold under a start-up spike on MuJoCo."""
    run = mjfault.run("hydraulic-slider-combined", plant="mujoco")
    fig = mjfault.plotting.residuals_figure(run.result)
    ax = next(a for a in _axes(fig) if a.get_ylabel().startswith("uio/fv"))
    spike = np.nanmax(run.residuals["uio/fv"])
    _, hi = ax.get_ylim()
    assert hi < spike and 0.00052 / hi > 0.05  # the threshold is visible, the spike clipped
    plt.close(fig)


def test_units_travel_with_the_recording(tmp_path):
    run = mjfault.run("uav-model-1", plant="nominal", seed=1)
    paths = run.write(tmp_path)
    assert mjfault.read_npz(paths["npz"]).units == run.units
    assert mjfault.read_rrd(paths["rrd"]).result.units == run.units
    assert run.units["output"]["pitch"] == "deg" and run.units["fault"]["F"] == "deg"
    import json
    import subprocess
    import sys

    assert json.loads(paths["json"].read_text())["units"] == run.units  # the metrics JSON too
    out = subprocess.run([sys.executable, "-m", "mjfault.cli", "inspect", str(paths["rrd"])], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0 and "/faults/true/F" in out.stdout
    line = next(ln for ln in out.stdout.splitlines() if "/sensors/measured/pitch " in ln)
    assert line.rstrip().endswith("[deg]")


def test_plot_writes_the_summary_page(tmp_path):
    run = mjfault.run("car-4ws-faults-apart-dry", plant="nominal")
    paths = run.write(tmp_path)
    written = mjfault.plotting.plot_runs([paths["npz"]], tmp_path / "plots")
    assert [p.name.split(".")[-2] for p in written] == ["summary", "faults", "states", "residuals", "control",
                                                         "path"]


def test_the_docs_figures_exist_and_the_readme_links_them():
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    assert "docs/figures/README.md" in (root / "README.md").read_text()
    page = (root / "docs" / "figures" / "README.md").read_text()
    images = re.findall(r"\]\(([^)]+\.png)\)", page)
    here = [image for image in images if "/" not in image]
    assert len(here) == 4 * 3 + 1  # per plant two figures and the viewer's summary tab; one overlay
    assert len(images) > len(here)  # and the sweep reports' figures, under docs/robustness
    for image in images:
        assert (root / "docs" / "figures" / image).stat().st_size > 10_000, image


def test_each_observer_has_its_recording_colour_on_every_figure(run):
    """The hydraulic slider's fp and fv are estimated by the UIO alone: it keeps the UIO's
    colour (the second observer's), not the first free one."""
    from matplotlib.colors import to_hex

    from mjfault import record

    meta = record.run_meta(run.result)
    observers = record.observer_order(meta["channels"])
    want = {o: to_hex([c / 255 for c in record.observer_colour(observers, o)]) for o in observers}
    seen = {}
    for name, fig in run.figures().items():
        for ax in _axes(fig):
            for line in ax.get_lines():
                label = line.get_label().removesuffix(" estimate").split("/")[0]
                if label in want:
                    seen.setdefault(label, set()).add(to_hex(line.get_color()))
        plt.close(fig)
    assert seen and all(seen[o] == {want[o]} for o in seen), (seen, want)


def test_every_relative_link_of_the_docs_resolves():
    """Issue 30: the docs' links to the paper texts pointed outside the repository. Every
    relative link of the markdown files (README, docs/, models/, benchmarks/) names a file of
    the repository (the papers are cited by DOI in docs/glossary.md)."""
    import re
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    pages = [root / "README.md", *root.glob("docs/**/*.md"), *root.glob("models/*/README.md"),
             *root.glob("benchmarks/**/*.md")]
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            if not (page.parent / target.split("#", 1)[0]).exists():
                broken.append(f"{page.relative_to(root)}: {target}")
    assert len(pages) > 10 and not broken, broken


def _drawn(ax) -> bool:
    """Whether an axes shows data: a line with a finite point, a filled band, or a text."""
    return (any(np.isfinite(np.asarray(line.get_ydata(), float)).any() for line in ax.get_lines())
            or bool(ax.collections) or bool(ax.texts))


def test_no_empty_axes_no_gaps_and_legends_off_the_data(run):
    """Issue 30: every figure of each kind, per plant. Each visible axes shows data; a hidden
    one only ends the last column of a grid (no empty quadrant); every legend lies outside
    every axes' data area (it cannot cover the alarm band or a curve)."""
    for name, fig in run.figures().items():
        fig.canvas.draw()
        shown = _axes(fig)
        assert shown and all(_drawn(ax) for ax in shown), name
        hidden = [ax for ax in fig.axes if not ax.get_visible()]
        if name == "summary":  # a row per fault: a cell is left only where a row has fewer residuals
            assert len(hidden) < len(shown) / 2, name
        for ax in hidden:  # a hidden cell has nothing shown below it or to its right
            spec = ax.get_subplotspec()
            row, col = spec.rowspan.start, spec.colspan.start
            for other in shown:
                o = other.get_subplotspec()
                if name != "summary":  # (grids fill column by column; the summary row by row)
                    assert not (o.colspan.start == col and o.rowspan.start > row), (name, row, col)
                assert not (o.rowspan.start == row and o.colspan.start > col), (name, row, col)
        renderer = fig.canvas.get_renderer()
        legends = [ax.get_legend() for ax in shown if ax.get_legend()] + list(fig.legends)
        assert legends, name
        for legend in legends:
            box = legend.get_window_extent(renderer)
            for ax in shown:
                data = ax.get_window_extent(renderer)
                overlap = min(box.x1, data.x1) - max(box.x0, data.x0), min(box.y1, data.y1) - max(box.y0, data.y0)
                assert min(overlap) <= 1.0, (name, ax.get_ylabel(), [t.get_text() for t in legend.get_texts()])
        plt.close(fig)


def test_estimation_error_ranges_come_from_the_metrics_window(run):
    """The states figure's error panels: their range holds every error the metrics score
    (t >= the window's start) and is not widened by the start-up transient before it."""
    fig = run.figures()["states"]
    t0 = run.metrics_config["window"][0]
    keep = run.t >= t0
    errors = {ax.get_ylabel(): ax for ax in _axes(fig) if ax.get_ylabel().startswith("error ")}
    assert len(errors) == len(run.state_names) if run.state_est else not errors
    for i, name in enumerate(run.state_names):
        if not run.state_est:
            break
        ax = errors[f"error {name} [{run.units['state'][name]}]"]
        scored = np.concatenate([(x[:, i] - run.state[:, i])[keep] for x in run.state_est.values()])
        scored = scored[np.isfinite(scored)]
        if not scored.size:  # a state of the true plant that no observer estimates
            assert any("no observer estimates" in t.get_text() for t in ax.texts), name
            continue
        lo, hi = ax.get_ylim()
        assert lo <= scored.min() and scored.max() <= hi, name
        span = max(scored.max() - scored.min(), 1e-12)
        assert hi - lo <= 1.2 * span + 2e-12, name  # 8 % of room each side, no more
    plt.close(fig)


def test_the_truth_is_drawn_over_its_estimates(run):
    """A one-observer summary once hid the true fault under a good estimate: the truth is the
    top line of every fault panel."""
    fig = run.figures()["summary"]
    panels = [ax for ax in _axes(fig) if ax.get_ylabel().startswith("fault ")]
    assert panels
    for ax in panels:
        lines = ax.get_lines()
        truth = [line for line in lines if line.get_label().startswith("true")]
        assert len(truth) == 1 and truth[0].get_zorder() > max(
            (line.get_zorder() for line in lines if line not in truth), default=-1.0)
    plt.close(fig)
