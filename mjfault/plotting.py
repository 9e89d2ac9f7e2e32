"""PNG figures of finished runs, from their ``.npz`` arrays (``mjfault plot``).

Per run ``<stem>``: ``<stem>.faults.png`` (each fault and disturbance, true
against every observer's estimate: seed 004 Fig. 3), ``<stem>.states.png``
(each state, true against estimates, and the estimation errors: Fig. 2),
``<stem>.residuals.png`` (residuals against their thresholds, alarms shaded),
``<stem>.control.png`` (each measured output, each input as commanded and as
applied, and the controller's own signals such as seed 003's sliding
variable: seed 003 Figs. 4-6, 9-15), and for a plant with ``x`` and ``y``
outputs ``<stem>.path.png`` (the path in the plane, seed 001 Fig. 7).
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


def _estimates_of(mapping: dict, name: str) -> dict[str, np.ndarray]:
    return {key.split("/", 1)[0]: v for key, v in mapping.items() if key.split("/", 1)[1] == name}


def _limits(true: np.ndarray, estimates) -> tuple[float, float]:
    """Y range of a panel: the true signal with room, so a start-up transient
    of an estimate does not flatten the part that matters (it is clipped)."""
    values = true if np.ptp(true) > 0 else np.concatenate([e[np.isfinite(e)] for e in estimates])
    lo, hi = float(np.min(values)), float(np.max(values))
    pad = 0.5 * (hi - lo) if hi > lo else max(abs(hi), 1.0)
    return lo - pad, hi + pad


def faults_figure(result) -> Figure:
    panels = [(f"fault {name}", result.faults_true[name], _estimates_of(result.faults_est, name))
              for name in result.faults_true if _estimates_of(result.faults_est, name)]
    panels += [(f"disturbance {name}", result.disturbances_true[name],
                _estimates_of(result.disturbances_est, name))
               for name in result.disturbances_true if _estimates_of(result.disturbances_est, name)]
    # faults some observer estimates but the scenario does not inject (healthy runs)
    for key in result.faults_est:
        name = key.split("/", 1)[1]
        if name not in result.faults_true and all(p[0] != f"fault {name}" for p in panels):
            panels.append((f"fault {name} (not injected)", np.zeros(result.n),
                           _estimates_of(result.faults_est, name)))
    observers = list(dict.fromkeys(o for _, _, est in panels for o in est))  # scenario order
    rows, cols = max(len(panels), 1), max(len(observers), 1)
    fig, axes = plt.subplots(rows, cols, figsize=(max(8.0, 5.5 * cols), 2.3 * rows), sharex=True, squeeze=False)
    for r, (title, true, estimates) in enumerate(panels):
        for c, observer in enumerate(observers):
            ax = axes[r, c]
            ax.plot(result.t, true, "k", lw=1.4, label="true")
            if observer in estimates:
                ax.plot(result.t, estimates[observer], "C0" if c == 0 else "C1", lw=0.7,
                        label=f"{observer} estimate")
                ax.set_ylim(*_limits(true, [estimates[observer]]))
            else:
                ax.text(0.5, 0.5, f"{observer} does not estimate it", ha="center",
                        transform=ax.transAxes, color="0.5")
            ax.set_ylabel(title)
            ax.legend(loc="upper right", fontsize=7)
            ax.grid(alpha=0.3)
    for c in range(cols):
        axes[-1, c].set_xlabel("t [s]")
    fig.suptitle(f"{result.scenario} [{result.plant}]: faults and their estimates "
                 "(start-up transients clipped)")
    return fig


def states_figure(result) -> Figure:
    nx = len(result.state_names)
    fig, axes = plt.subplots(nx, 2, figsize=(11, 2.2 * nx), sharex=True, squeeze=False)
    for i, name in enumerate(result.state_names):
        axes[i, 0].plot(result.t, result.state[:, i], "k", lw=1.5, label="true")
        for observer, xhat in result.state_est.items():
            axes[i, 0].plot(result.t, xhat[:, i], lw=0.9, label=observer)
            axes[i, 1].plot(result.t, xhat[:, i] - result.state[:, i], lw=0.9, label=observer)
        axes[i, 0].set_ylabel(name)
        axes[i, 1].set_ylabel(f"error {name}")
        for ax in axes[i]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=7)
    axes[0, 1].legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle(f"{result.scenario} [{result.plant}]: states, estimates and estimation errors")
    return fig


def residuals_figure(result) -> Figure | None:
    if not result.residuals:
        return None
    thresholds = {d["residual"]: d["threshold"] for d in result.metrics_config.get("detection", [])}
    keys = list(result.residuals)
    fig, axes = plt.subplots(len(keys), 1, figsize=(8, 2.2 * len(keys)), sharex=True, squeeze=False)
    for ax, key in zip(axes[:, 0], keys):
        ax.plot(result.t, result.residuals[key], lw=0.9, label=key)
        if key in thresholds:
            ax.axhline(thresholds[key], color="r", ls="--", lw=1, label="threshold")
        if key in result.alarms:
            ax.fill_between(result.t, 0, 1, where=result.alarms[key], color="r", alpha=0.12,
                            transform=ax.get_xaxis_transform(), label="alarm")
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{result.scenario} [{result.plant}]: residuals and alarms")
    return fig


def control_figure(result) -> Figure:
    panels = [(f"output {name}", [("clean", result.y_clean[:, j], "k"), ("measured", result.y_meas[:, j], "C0")])
              for j, name in enumerate(result.output_names)]
    panels += [(f"input {name}", [("commanded", result.u_cmd[:, j], "C0"), ("applied", result.u_applied[:, j], "C3")])
               for j, name in enumerate(result.input_names)]
    panels += [(f"controller {name}", [(name, v, "C2")]) for name, v in result.controller_signals.items()]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 1.9 * len(panels)), sharex=True, squeeze=False)
    for ax, (title, lines) in zip(axes[:, 0], panels):
        for label, values, color in lines:
            ax.plot(result.t, values, color, lw=0.8 if label != "clean" else 1.3, label=label)
        ax.set_ylabel(title, fontsize=8)
        ax.legend(loc="upper right", fontsize=7)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{result.scenario} [{result.plant}]: outputs, inputs and controller signals")
    return fig


def path_figure(result) -> Figure | None:
    names = result.output_names
    if "x" not in names or "y" not in names:
        return None
    x, y = result.y_clean[:, names.index("x")], result.y_clean[:, names.index("y")]
    fig, ax = plt.subplots(figsize=(9, 3))
    ax.plot(x, y, "k", lw=1.2, label="path of the CG")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(f"{result.scenario} [{result.plant}]: path in the plane")
    return fig


FIGURES = ("faults", "states", "residuals", "control", "path")


def figures(result) -> dict[str, Figure]:
    """Every figure a run has, by name (``FIGURES`` order; ``residuals`` and ``path`` only where
    the run has residuals / planar outputs): matplotlib Figures, not yet saved. Close them
    (``matplotlib.pyplot.close(fig)``) when done, or save them with :func:`save_figure`."""
    makers = {"faults": faults_figure, "states": states_figure, "residuals": residuals_figure,
              "control": control_figure, "path": path_figure}
    out = {}
    for name in FIGURES:
        fig = makers[name](result)
        if fig is not None:
            out[name] = fig
    return out


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as PNG to ``path`` (a temporary name, then renamed) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.tight_layout()
    fig.savefig(tmp, dpi=110)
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
