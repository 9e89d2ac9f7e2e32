"""Regenerate docs/figures: for one fault scenario per plant (MuJoCo plant, seed 0), the run's
summary and residual figures and a screenshot of its recording's summary tab in rerun's web
viewer, and one overlay of a scenario's nominal and MuJoCo runs.

    .venv/bin/python docs/figures/make_figures.py            # from the repository root

The same as, per scenario NAME::

    mjfault run NAME --plant both --out DIR
    mjfault plot DIR/NAME.mujoco.npz --out docs/figures      # the summary and residuals PNGs are kept
    mjfault view DIR/NAME.mujoco.rrd --screenshot docs/figures/NAME.mujoco.viewer-summary.png

and for the overlay ``mjfault view DIR/NAME.nominal.rrd DIR/NAME.mujoco.rrd --screenshot
docs/figures/NAME.overlay.viewer-summary.png``.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent

import mjfault  # noqa: E402
from mjfault.plotting import plot_runs  # noqa: E402

SCENARIOS = ("hydraulic-slider-combined", "flexible-link-paper", "car-4ws-faults-apart-dry", "uav-model-1")
OVERLAY = "flexible-link-paper"  # nominal against MuJoCo: the gap the benchmark is about


def _screenshot(recordings: list[Path], png: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "mjfault.cli", "view", *map(str, recordings), "--screenshot",
                          str(png), "--seconds", "600"], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"{png.name}: {out.stderr.strip()}")


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        for name in SCENARIOS:
            paths = mjfault.run(name, plant="mujoco").write(tmp)
            for png in plot_runs([paths["npz"]], Path(tmp) / "plots"):
                kind = png.name.split(".")[-2]
                if kind in ("summary", "residuals"):
                    png.replace(HERE / f"{name}.mujoco.{kind}.png")
            _screenshot([paths["rrd"]], HERE / f"{name}.mujoco.viewer-summary.png")
            print(f"{name}: figures and screenshot in {HERE}")
        nominal = mjfault.run(OVERLAY, plant="nominal").write(tmp)["rrd"]
        _screenshot([nominal, Path(tmp) / f"{OVERLAY}.mujoco.rrd"], HERE / f"{OVERLAY}.overlay.viewer-summary.png")
        print(f"{OVERLAY}: the overlay of its nominal and MuJoCo runs in {HERE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
