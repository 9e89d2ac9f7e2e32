"""PNG figures of finished runs, from their ``.npz`` arrays (``mjfault plot``).

Per run ``<stem>``: ``<stem>.summary.png`` (one page, a row per fault: its truth against
every estimate, then each residual that detects it against its threshold), ``<stem>.faults.png`` (each fault
and disturbance, true against every observer's estimate: seed 004 Fig. 3), ``<stem>.states.png``
(each state, true against estimates, and the estimation errors: Fig. 2),
``<stem>.residuals.png`` (residuals against their thresholds, the detected fault's episodes
shaded, alarms as a band along the top, start-up transients clipped),
``<stem>.control.png`` (each measured output, each input as commanded and as
applied, and the controller's own signals such as seed 003's sliding
variable: seed 003 Figs. 4-6, 9-15), and for a plant with ``x`` and ``y``
outputs ``<stem>.path.png`` (the path in the plane, seed 001 Fig. 7). Every axis names its
unit (``SimResult.units``); each observer has its recording's colour; many panels go into
columns, so no figure is taller than twice its width. Legends sit above their panel, never on
the data; the truth is drawn dashed over its estimates; ranges come from the metrics window
(``metrics_config["window"]``), so a start-up transient is clipped, not scored.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display on CI or servers
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from matplotlib.figure import Figure  # noqa: E402

from mjfault.errors import ConfigError  # noqa: E402
from mjfault.record import read_npz  # noqa: E402
from mjfault.style import observer_colour, observer_order  # noqa: E402


def _estimates_of(mapping: dict, name: str) -> dict[str, np.ndarray]:
    return {key.split("/", 1)[0]: v for key, v in mapping.items() if key.split("/", 1)[1] == name}


def _colours(result) -> dict[str, tuple[float, float, float]]:
    """Each observer's colour, the one its recording gives it (in the run's observer order)."""
    observers = observer_order({"state_est": list(result.state_est),
                                **{g: list(getattr(result, g)) for g in ("faults_est", "disturbances_est",
                                                                          "outputs_est", "residuals")}})
    return {o: tuple(c / 255 for c in observer_colour(observers, o)) for o in observers}


def axis_label(name: str, unit: str) -> str:
    """An axis label with its unit (units come from the run: ``SimResult.units``)."""
    return f"{name} [{unit}]" if unit else name


def legend_above(ax, fontsize: float = 6, max_columns: int = 4):
    """The axes' legend in a row (or rows) above its top edge, never on the data; the
    constrained layout makes room for it."""
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    return ax.legend(handles, labels, loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=fontsize,
                     ncols=min(len(handles), max_columns), frameon=False, borderaxespad=0.15,
                     handlelength=1.6, columnspacing=1.0)


def window_limits(t: np.ndarray, arrays, t0: float, always=()) -> tuple[float, float]:
    """Y range of a panel from what the metrics score: every array over ``t >= t0`` (the
    metrics window's start: the start-up transient is clipped), and ``always`` (e.g. the
    truth, or a threshold) whole."""
    keep = t >= t0
    values = [a[keep & np.isfinite(a)] for a in arrays] + [np.ravel(a)[np.isfinite(np.ravel(a))] for a in always]
    values = np.concatenate([np.empty(0), *values])
    if values.size == 0:
        return -1.0, 1.0
    lo, hi = float(values.min()), float(values.max())
    pad = 0.08 * (hi - lo) if hi > lo else max(0.1 * abs(hi), 1e-12 if hi else 1.0)
    return lo - pad, hi + pad


def _limits(true: np.ndarray, estimates) -> tuple[float, float]:
    """Y range of a panel: the true signal with room, so a start-up transient
    of an estimate does not flatten the part that matters (it is clipped)."""
    true = true[np.isfinite(true)]
    finite = [e[np.isfinite(e)] for e in estimates]
    values = true if true.size and np.ptp(true) > 0 else np.concatenate([np.empty(0), *finite])
    if values.size == 0:
        values = true
    if values.size == 0:  # nothing finite to draw (estimates all NaN): a unit range around 0
        return -1.0, 1.0
    lo, hi = float(np.min(values)), float(np.max(values))
    pad = 0.5 * (hi - lo) if hi > lo else max(abs(hi), 1.0)
    return lo - pad, hi + pad


# a panel's size [in]; a figure is never taller than twice its width (more panels: more columns)
PANEL_W, PANEL_H, MIN_W = 4.6, 1.9, 8.0


def panel_grid(panels: int, group: int = 1) -> tuple[int, int, tuple[float, float]]:
    """(rows, columns of panel groups, figsize) for ``panels`` groups of ``group`` panels side
    by side: the fewest columns that keep the height within twice the width."""
    for cols in range(1, max(panels, 1) + 1):
        rows = -(-max(panels, 1) // cols)
        width = max(MIN_W, PANEL_W * group * cols)
        height = PANEL_H * rows + 1.0
        if height <= 2 * width:
            return rows, cols, (width, height)
    return 1, panels, (PANEL_W * group * panels, PANEL_H + 1.0)  # pragma: no cover - cols = panels fits


def _figure(panels: int, group: int = 1, sharex: bool = True):
    rows, cols, size = panel_grid(panels, group)
    fig, axes = plt.subplots(rows, cols * group, figsize=size, sharex=sharex, squeeze=False,
                             layout="constrained")
    # panel i, part j: axes[i % rows, (i // rows) * group + j]; unused panels hidden
    cells = [[axes[i % rows, (i // rows) * group + j] for j in range(group)] for i in range(rows * cols)]
    for unused in cells[panels:]:
        for ax in unused:
            ax.set_visible(False)
    _time_labels(fig)
    return fig, cells[:panels]


def _time_labels(fig) -> None:
    """The time axis label and ticks on the lowest visible axis of each column (after panels
    were hidden)."""
    bottom_labels(fig, lambda column: "t [s]")


def bottom_labels(fig, label_of) -> None:
    """``label_of(column)`` as the x label, with tick labels, of the lowest visible axis of
    each grid column (shared x axes hide them on the others)."""
    lowest = {}
    for ax in fig.axes:
        if ax.get_visible():
            spec = ax.get_subplotspec()
            column, row = spec.colspan.start, spec.rowspan.start
            if column not in lowest or row > lowest[column][0]:
                lowest[column] = (row, ax)
    for column, (_, ax) in lowest.items():
        ax.set_xlabel(label_of(column))
        ax.xaxis.set_tick_params(labelbottom=True)


def _detection(result) -> tuple[dict, dict]:
    """residual key -> its threshold, and -> the fault it detects (the metrics' detection table)."""
    detection = result.metrics_config.get("detection", [])
    return ({d["residual"]: d["threshold"] for d in detection}, {d["residual"]: d["fault"] for d in detection})


def _title(fig, result, what: str) -> None:
    """The figure's title; a run that did not finish says how it ended, and when, in red."""
    stop = getattr(result, "stop", None)
    status = getattr(result, "status", "ok")
    if status != "ok" and stop:
        ended = f"{status.replace('_', ' ').upper()} at t = {stop['time_s']:.4g} s ({stop['channel'] or 'no channel'})"
        fig.suptitle(f"{result.scenario} [{result.plant}]: {what}\n{ended}", fontsize=10, color="C3")
        return
    fig.suptitle(f"{result.scenario} [{result.plant}]: {what}", fontsize=10)


def _shade_episodes(ax, t, active: np.ndarray, **kw) -> None:
    """A fault's episodes as full-height bands."""
    if active.any():
        ax.fill_between(t, 0, 1, where=active, transform=ax.get_xaxis_transform(), step="post", lw=0, **kw)


def _alarm_band(ax, t, alarm: np.ndarray) -> None:
    """Alarms as a band along the top of the axis: a detection and a false alarm both show,
    and they are told apart by the episode shading under them."""
    if alarm.any():
        ax.fill_between(t, 0.9, 1.0, where=alarm, transform=ax.get_xaxis_transform(), step="post",
                        color="C3", alpha=0.7, lw=0, label="alarm")


def _transient_end(result) -> float:
    """Where the start-up transients end: the metrics window's start (what the metrics score)."""
    window = result.metrics_config.get("window")
    return float(window[0]) if window else float(result.t[0])


def _residual_limits(t, residual, threshold, t0) -> tuple[float, float]:
    """Y range of a residual panel: the residual after the start-up transient and its
    threshold, so a 0.0005 threshold is not flattened by a 0.3 start-up spike."""
    values = residual[(t >= t0) & np.isfinite(residual)]
    if values.size == 0:
        values = residual[np.isfinite(residual)]
    hi = float(values.max()) if values.size else 0.0
    if threshold is not None:
        hi = max(hi, 1.5 * float(threshold))
    lo = min(0.0, float(values.min())) if values.size else 0.0
    return lo, (hi if hi > lo else lo + 1.0) * 1.08


def _truth(ax, t, true, label="true") -> None:
    """The true signal drawn over its estimates (dashed, on top), so a good estimate cannot
    hide it."""
    ax.plot(t, true, color="k", ls=(0, (4, 2)), lw=1.1, zorder=3, label=label)


def _fault_panel(ax, result, name: str, colours: dict) -> None:
    """One fault: every observer's estimate and the truth over them (zeros where it is not
    injected), the range the truth's (start-up transients of estimates clipped)."""
    true = result.faults_true.get(name, np.zeros(result.n))
    estimates = _estimates_of(result.faults_est, name)
    for observer, est in estimates.items():
        ax.plot(result.t, est, color=colours[observer], lw=0.8, label=observer)
    _truth(ax, result.t, true, "true" if name in result.faults_true else "true (not injected)")
    ax.set_ylim(*_limits(true, list(estimates.values())))
    unit = result.unit("fault", name) or (result.unit("estimate", f"{next(iter(estimates))}/{name}")
                                          if estimates else "")
    ax.set_ylabel(axis_label(f"fault {name}", unit), fontsize=8)
    legend_above(ax)
    ax.grid(alpha=0.3)


def faults_figure(result) -> Figure:
    panels = [(f"fault {name}", result.faults_true[name], _estimates_of(result.faults_est, name),
               result.unit("fault", name))
              for name in result.faults_true if _estimates_of(result.faults_est, name)]
    panels += [(f"disturbance {name}", result.disturbances_true[name],
                _estimates_of(result.disturbances_est, name), result.unit("disturbance", name))
               for name in result.disturbances_true if _estimates_of(result.disturbances_est, name)]
    # faults some observer estimates but the scenario does not inject (healthy runs)
    for key in result.faults_est:
        name = key.split("/", 1)[1]
        if name not in result.faults_true and all(p[0] != f"fault {name}" for p in panels):
            panels.append((f"fault {name} (not injected)", np.zeros(result.n),
                           _estimates_of(result.faults_est, name), result.unit("estimate", key)))
    observers = list(dict.fromkeys(o for _, _, est, _ in panels for o in est))  # scenario order
    colours = _colours(result)
    fig, cells = _figure(max(len(panels), 1), group=max(len(observers), 1))
    for cell, (title, true, estimates, unit) in zip(cells, panels):
        for c, observer in enumerate(observers):
            ax = cell[c]
            if observer in estimates:
                ax.plot(result.t, estimates[observer], color=colours[observer], lw=0.7,
                        label=f"{observer} estimate")
                ax.set_ylim(*_limits(true, [estimates[observer]]))
            else:
                ax.text(0.5, 0.5, f"{observer} does not estimate it", ha="center",
                        transform=ax.transAxes, color="0.5")
            _truth(ax, result.t, true)
            ax.set_ylabel(axis_label(title, unit), fontsize=8)
            legend_above(ax)
            ax.grid(alpha=0.3)
    _title(fig, result, "faults and their estimates (start-up transients clipped)")
    return fig


def states_figure(result) -> Figure:
    nx = len(result.state_names)
    colours, t0 = _colours(result), _transient_end(result)
    fig, cells = _figure(nx, group=2)
    for i, name in enumerate(result.state_names):
        value, error = cells[i]
        unit = result.unit("state", name)
        true = result.state[:, i]
        errors = []
        for observer, xhat in result.state_est.items():
            value.plot(result.t, xhat[:, i], color=colours[observer], lw=0.9, label=observer)
            errors.append(xhat[:, i] - true)
            error.plot(result.t, errors[-1], color=colours[observer], lw=0.9, label=observer)
        _truth(value, result.t, true)
        # the metrics window sets the ranges: the start-up transient of an estimate is clipped
        value.set_ylim(*window_limits(result.t, [xhat[:, i] for xhat in result.state_est.values()], t0,
                                      always=[true]))
        error.set_ylim(*window_limits(result.t, errors, t0))
        if not any(np.isfinite(e).any() for e in errors):  # (a state of the true plant alone)
            error.text(0.5, 0.5, f"no observer estimates {name}", ha="center", va="center",
                       transform=error.transAxes, color="0.5", fontsize=8)
        value.set_ylabel(axis_label(name, unit), fontsize=8)
        error.set_ylabel(axis_label(f"error {name}", unit), fontsize=8)
        for ax in cells[i]:
            ax.grid(alpha=0.3)
    legend_above(cells[0][0])
    if result.state_est:
        legend_above(cells[0][1])
    _title(fig, result, "states, estimates and estimation errors (start-up transients clipped)")
    return fig


def _is_noise(result, name: str) -> bool:
    """A fault that is measurement noise (by its kind; by name in a recording from before the
    kinds were kept)."""
    kind = result.fault_kinds.get(name)
    return kind.endswith(" noise") if kind is not None else name == "noise"


def _residual_panel(ax, result, key: str, thresholds: dict, targets: dict, t0: float, colours: dict) -> None:
    """One residual against its threshold, the episodes of the fault it detects shaded (of
    every fault where it detects none named), alarms as a band along the top."""
    residual = result.residuals[key]
    fault = targets.get(key)
    if fault is not None:
        episodes = result.faults_active.get(fault, np.zeros(result.n, dtype=bool))
    else:  # every fault's but the sensor noise's (which is present all along)
        faults = [a for n, a in result.faults_active.items() if not _is_noise(result, n)]
        episodes = np.any(faults, axis=0) if faults else np.zeros(result.n, dtype=bool)
    _shade_episodes(ax, result.t, episodes, color="0.6", alpha=0.25,
                    label=f"{fault} episode" if fault else "fault episodes")
    ax.plot(result.t, residual, color=colours[key.split("/", 1)[0]], lw=0.9, label=key)
    threshold = thresholds.get(key)
    if threshold is not None:
        ax.axhline(threshold, color="C3", ls="--", lw=1, label="threshold")
    if key in result.alarms:
        _alarm_band(ax, result.t, result.alarms[key])
    ax.set_ylim(*_residual_limits(result.t, residual, threshold, t0))
    ax.set_ylabel(axis_label(key, result.unit("estimate", key)), fontsize=8)
    legend_above(ax)
    ax.grid(alpha=0.3)


def residuals_figure(result) -> Figure | None:
    if not result.residuals:
        return None
    thresholds, targets = _detection(result)
    keys = list(result.residuals)
    fig, cells = _figure(len(keys))
    t0, colours = _transient_end(result), _colours(result)
    for (ax,), key in zip(cells, keys):
        _residual_panel(ax, result, key, thresholds, targets, t0, colours)
    _title(fig, result, "residuals; fault episodes shaded, alarms in the top band")
    return fig


def control_figure(result) -> Figure:
    panels = [(axis_label(f"output {name}", result.unit("output", name)),
               [("clean", result.y_clean[:, j], "k"), ("measured", result.y_meas[:, j], "C0")])
              for j, name in enumerate(result.output_names)]
    panels += [(axis_label(f"input {name}", result.unit("input", name)),
                [("commanded", result.u_cmd[:, j], "C0"), ("applied", result.u_applied[:, j], "C3")])
               for j, name in enumerate(result.input_names)]
    panels += [(f"controller {name}", [(name, v, "C2")]) for name, v in result.controller_signals.items()]
    fig, cells = _figure(len(panels))
    for (ax,), (title, lines) in zip(cells, panels):
        for label, values, color in lines:
            ax.plot(result.t, values, color, lw=0.8 if label != "clean" else 1.3, label=label)
        ax.set_ylabel(title, fontsize=8)
        legend_above(ax)
        ax.grid(alpha=0.3)
    _title(fig, result, "outputs, inputs and controller signals")
    return fig


def path_figure(result) -> Figure | None:
    names = result.output_names
    if "x" not in names or "y" not in names:
        return None
    x, y = result.y_clean[:, names.index("x")], result.y_clean[:, names.index("y")]
    fig, ax = plt.subplots(figsize=(9, 3), layout="constrained")
    ax.plot(x, y, "k", lw=1.2, label="path of the CG")
    ax.set_xlabel(axis_label("x", result.unit("output", "x")))
    ax.set_ylabel(axis_label("y", result.unit("output", "y")))
    ax.grid(alpha=0.3)
    legend_above(ax)
    _title(fig, result, "path in the plane")
    return fig


def summary_figure(result) -> Figure | None:
    """One page per run, the papers' style: a row per fault, its truth against every estimate
    (left), then each residual that detects it against its threshold, with the fault's
    episodes shaded and the alarms in the top band."""
    faults = [name for name in result.faults_true if _estimates_of(result.faults_est, name)]
    faults += [key.split("/", 1)[1] for key in result.faults_est
               if key.split("/", 1)[1] not in result.faults_true]
    thresholds, targets = _detection(result)
    residuals = [key for key in thresholds if key in result.residuals]
    faults = list(dict.fromkeys(faults + [targets[key] for key in residuals]))
    if not faults:
        return None
    rows = [[key for key in residuals if targets[key] == fault] for fault in faults]
    cols = 1 + max(len(r) for r in rows)
    height = PANEL_H * len(rows) + 1.2
    fig, axes = plt.subplots(len(rows), cols, figsize=(max(MIN_W, PANEL_W * cols, height / 2), height),
                             sharex=True, squeeze=False, layout="constrained")
    t0, colours = _transient_end(result), _colours(result)
    for r, (fault, keys) in enumerate(zip(faults, rows)):
        _fault_panel(axes[r, 0], result, fault, colours)
        for c in range(1, cols):
            if c - 1 < len(keys):
                _residual_panel(axes[r, c], result, keys[c - 1], thresholds, targets, t0, colours)
            else:  # (a fault with fewer residuals than another: its row ends early)
                axes[r, c].set_visible(False)
    _time_labels(fig)
    _title(fig, result, "faults and estimates; residuals and thresholds")
    return fig


FIGURES = ("summary", "faults", "states", "residuals", "control", "path")


def figures(result) -> dict[str, Figure]:
    """Every figure a run has, by name (``FIGURES`` order; ``residuals`` and ``path`` only where
    the run has residuals / planar outputs): matplotlib Figures, not yet saved. Close them
    (``matplotlib.pyplot.close(fig)``) when done, or save them with :func:`save_figure`."""
    makers = {"summary": summary_figure, "faults": faults_figure, "states": states_figure,
              "residuals": residuals_figure, "control": control_figure, "path": path_figure}
    out = {}
    for name in FIGURES:
        fig = makers[name](result)
        if fig is not None:
            out[name] = fig
    return out


def save_figure(fig: Figure, path: Path, dpi: int = 110, **options) -> Path:
    """Write ``fig`` as PNG to ``path`` (a temporary name, then renamed) and close it;
    ``options`` go to ``Figure.savefig``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    if fig.get_layout_engine() is None:  # (the package's figures lay themselves out)
        fig.tight_layout()
    fig.savefig(tmp, dpi=dpi, **options)
    plt.close(fig)
    tmp.replace(path)
    return path


def plot_runs(npz_files, out_dir: Path) -> list[Path]:
    """Write the figures of every run; return the paths written."""
    results = []
    for npz in npz_files:  # every file is read and checked before any figure is written
        result = read_npz(npz)
        if result.n < 2:
            raise ConfigError(f"{npz}: {result.n} sample(s); a figure needs at least 2")
        results.append((npz, result))
    written = []
    for npz, result in results:
        stem = Path(npz).name.removesuffix(".npz")
        for name, fig in figures(result).items():
            written.append(save_figure(fig, out_dir / f"{stem}.{name}.png"))
    return written
