"""A plant's advance next to bare MuJoCo, and a recording's write next to the .npz's, side by side.

Run from the repository root (the package installed, e.g. ``make install``)::

    .venv/bin/python benchmarks/plant_io_speed.py [--repeats 5] [--out benchmarks/results]

Interleaved round by round (``mjfault.bench.interleave``), ``repeats`` rounds, medians of the
per-call times (each timer calls its function ``number`` times):

``bare_loop``        ten ``mj_step`` calls from Python on the flexible link's MJCF;
``bare_nstep``       one ``mj_step(m, d, 10)`` (MuJoCo's own loop);
``mujoco_advance``   ``FlexibleLinkMujoco.advance(u, 10)`` (the plant's checks on top);
``mujoco_io``        the same and ``outputs()`` (one lazy ``mj_forward``);
``nominal_advance``  ``FlexibleLinkNominal.advance(u, 10)`` (the unrolled RK4 of the paper's ODE);
``write_rrd``        a run's .rrd of 20 000 instants and 33 entities; ``write_npz`` its .npz.

Ratios: ``mujoco_advance / bare_nstep`` (what the plant's checks cost), ``nominal_advance /
bare_nstep`` (the ODE against MuJoCo's RK4) and ``write_rrd / write_npz``. These were timed
assertions in the unit tests; a loaded machine made them flaky, and a speed goal is a ratio
measured in one run, not a bound on one machine's time. Writes ``<out>/plant_io_speed.json``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from mjfault import bench
from mjfault.api import load, run
from mjfault.plants.flexible_link import PAPER_X0, FlexibleLinkMujoco, FlexibleLinkNominal
from mjfault.record import write_npz, write_rrd

def _per_call(fn, number: int):
    def timer() -> float:
        t = time.perf_counter()
        for _ in range(number):
            fn()
        return (time.perf_counter() - t) / number

    return timer


def measure(repeats: int) -> dict:
    mj, nom = FlexibleLinkMujoco(), FlexibleLinkNominal()
    mj.reset(PAPER_X0)
    nom.reset(PAPER_X0)
    u1, u2, y = np.array([0.5]), np.array([0.5, 0.0]), np.zeros(len(mj.output_names))
    m = mujoco.MjModel.from_xml_path(mj.xml_path)
    d = mujoco.MjData(m)

    def bare_loop():
        for _ in range(10):
            mujoco.mj_step(m, d)

    result = run(load("flexible-link-paper", duration=20.0), "nominal").result
    out = Path(tempfile.mkdtemp(prefix="mjfault-bench-"))
    timers = {
        "bare_loop": _per_call(bare_loop, 2000),
        "bare_nstep": _per_call(lambda: mujoco.mj_step(m, d, 10), 2000),
        "mujoco_advance": _per_call(lambda: mj.advance(u1, 10), 2000),
        "mujoco_io": _per_call(lambda: (mj.advance(u1, 10), mj.outputs(y)), 2000),
        "nominal_advance": _per_call(lambda: nom.advance(u2, 10), 2000),
        "write_rrd": _per_call(lambda: write_rrd(result, out / "run.rrd"), 3),
        "write_npz": _per_call(lambda: write_npz(result, out / "run.npz"), 3),
    }
    times = bench.interleave(timers, repeats)
    medians = {name: float(np.median(t)) for name, t in times.items()}
    return {
        "machine": bench.machine_info(),
        "repeats": repeats,
        "recorded_instants": int(result.n),
        "seconds_per_call": {name: bench.timing_stats(t) for name, t in times.items()},
        "ratios": {
            "mujoco_advance_over_bare_nstep": medians["mujoco_advance"] / medians["bare_nstep"],
            "mujoco_io_over_bare_nstep": medians["mujoco_io"] / medians["bare_nstep"],
            "nominal_advance_over_bare_nstep": medians["nominal_advance"] / medians["bare_nstep"],
            "write_rrd_over_write_npz": medians["write_rrd"] / medians["write_npz"],
        },
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = parser.parse_args(argv)
    bench.check_repeats(args.repeats)
    doc = measure(args.repeats)
    bench.write_json_atomically(doc, args.out / "plant_io_speed.json")
    for name, value in doc["ratios"].items():
        print(f"{name}: {value:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
