"""Regenerate docs/figures: for one scenario per plant (MuJoCo plant, seed 0), the run's
summary and residual figures and screenshots of its recording in rerun's web viewer
(summary and residuals tabs, headless Chromium).

    .venv/bin/python docs/figures/make_figures.py            # from the repository root

The same as, per scenario NAME: ``mjfault run NAME --plant mujoco --out DIR``, ``mjfault plot
DIR/NAME.mujoco.npz --out docs/figures`` (the summary and residuals PNGs are kept), and
``mjfault view DIR/NAME.mujoco.rrd --web --tab summary|residuals`` opened in Chromium.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1] / "tests"))

import chromium  # noqa: E402

import mjfault  # noqa: E402
from mjfault.plotting import plot_runs  # noqa: E402

SCENARIOS = ("hydraulic-slider-combined", "flexible-link-paper", "car-4ws-faults-apart-dry", "uav-model-1")


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        for name in SCENARIOS:
            paths = mjfault.run(name, plant="mujoco").write(tmp)
            for png in plot_runs([paths["npz"]], Path(tmp) / "plots"):
                kind = png.name.split(".")[-2]
                if kind in ("summary", "residuals"):
                    png.replace(HERE / f"{name}.mujoco.{kind}.png")
            for tab in ("summary", "residuals"):
                proc = subprocess.Popen([sys.executable, "-m", "mjfault.cli", "view", str(paths["rrd"]), "--web",
                                         "--tab", tab, "--seconds", "600"], stdout=subprocess.PIPE, text=True)
                try:
                    url = proc.stdout.readline().split(": ", 1)[1].strip()
                    png = chromium.wait_for_render(url, str(HERE / f"{name}.mujoco.viewer-{tab}.png"))
                    if not chromium.rendered(png):
                        raise SystemExit(f"{name}: the viewer did not render the {tab} tab")
                finally:
                    proc.terminate()
                    proc.wait(30)
            print(f"{name}: figures and screenshots in {HERE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
