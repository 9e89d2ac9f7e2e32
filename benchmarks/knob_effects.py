"""What each mismatch knob does to each shipped scenario: the model READMEs' knob tables.

For every plant kind, every registered knob (the plant's own and the generic ones) at a
non-identity level (x1.5 for a scale knob; 1.5 x the plant's value, or +1 of its unit where
that is 0, for a set knob; 2 control periods of actuator delay; 2 x the sensor noise), on every
shipped scenario of its plant, the whole run against the unperturbed one: the largest change of
any state relative to that state's range in the unperturbed run, the largest change of a
measured sensor likewise, and, on the MuJoCo plant, whether the mass matrix at the keyframe
changed. A change at or below 1e-9 is "inert". A knob the plant refuses for the scenario (it
cannot feel it) is listed with the reason.

    .venv/bin/python benchmarks/knob_effects.py [--out benchmarks/results] [--workers 2]

writes ``knob_effects.json`` and prints the markdown tables.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

INERT = 1e-9


def _levels(plant, knob: str, control_dt: float):
    from mjfault.mismatch import GENERIC_KNOBS

    if knob == "sensor_noise":
        return 2.0
    if knob == "actuator_delay":
        return 2 * control_dt
    spec = plant.mismatch_knobs[knob] if knob not in GENERIC_KNOBS else GENERIC_KNOBS[knob]
    if spec.mode == "scale":
        return 1.5
    element, target, field, index = spec.targets[0]
    current = float(np.asarray(plant.get_parameter(element, target, field)).reshape(-1)[index or 0])
    return 1.5 * current if current > 0 else current + 1.0


def _full_m(plant):
    import mujoco

    m = plant.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, plant._key_id)
    mujoco.mj_forward(m, d)
    out = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, out)
    return out


def _run(scenario: str, kind: str, mismatch: dict | None):
    from mjfault.config import load_scenario
    from mjfault.errors import ConfigError, RunStopped
    from mjfault.sim.runner import Session

    overrides = [] if not mismatch else [f"mismatch.{k}={v!r}" for k, v in mismatch.items()]
    try:
        session = Session(load_scenario(scenario, overrides), kind)
    except ConfigError as exc:
        return None, str(exc)
    try:
        session.run()
    except RunStopped:
        pass
    return session, None


def measure(job):
    """One (scenario, kind, knob): the relative changes and whether the mass matrix moved."""
    scenario, kind, knob = job
    from mjfault.plants import MujocoPlant

    base, _ = _run(scenario, kind, None)
    level = _levels(base.plant, knob, base.control_dt)
    moved, refused = _run(scenario, kind, {knob: level})
    if refused is not None:
        return {"scenario": scenario, "kind": kind, "knob": knob, "level": level, "refused": refused}
    n = min(base.k, moved.k)

    def change(a, b):
        scale = np.nanmax(a[:n], axis=0) - np.nanmin(a[:n], axis=0)
        scale = np.where(scale > 0, scale, np.maximum(np.nanmax(np.abs(a[:n]), axis=0), 1e-300))
        return float(np.nanmax(np.abs(b[:n] - a[:n]) / scale))

    out = {"scenario": scenario, "kind": kind, "knob": knob, "level": level,
           "state_change": change(base.state, moved.state), "sensor_change": change(base.y_meas, moved.y_meas),
           "status": moved.result().status}
    if isinstance(base.plant, MujocoPlant):
        out["mass_matrix_changed"] = bool(not np.array_equal(_full_m(base.plant), _full_m(moved.plant)))
    return out


def jobs():
    from mjfault.config import load_scenario, scenario_names
    from mjfault.mismatch import GENERIC_KNOBS
    from mjfault.plants import plant_class

    out = []
    for scenario in scenario_names():
        plant = load_scenario(scenario)["plant"]
        for kind in ("mujoco", "nominal"):
            cls = plant_class(plant, kind)
            for knob in sorted({*cls.mismatch_knobs, *GENERIC_KNOBS}):
                out.append((scenario, kind, knob))
    return out


def tables(rows: list[dict]) -> str:
    from mjfault.config import load_scenario

    lines = []
    by_plant: dict = {}
    for r in rows:
        by_plant.setdefault(load_scenario(r["scenario"])["plant"], []).append(r)
    for plant, entries in by_plant.items():
        lines += [f"### {plant}", "", "| knob | kind | largest state change (relative to its range) | "
                  "mass matrix changed | inert on | refused on |", "|---|---|---|---|---|---|"]
        keys = list(dict.fromkeys((r["knob"], r["kind"]) for r in entries))
        for knob, kind in keys:
            mine = [r for r in entries if r["knob"] == knob and r["kind"] == kind]
            ran = [r for r in mine if "refused" not in r]
            best = max((max(r["state_change"], r["sensor_change"]) for r in ran), default=None)
            inert = [r["scenario"] for r in ran if max(r["state_change"], r["sensor_change"]) <= INERT]
            refused = [r["scenario"] for r in mine if "refused" in r]
            mm = {r.get("mass_matrix_changed") for r in ran} - {None}
            lines.append(f"| `{knob}` | {kind} | {'-' if best is None else f'{best:.3g}'} | "
                         f"{'-' if not mm else ('yes' if True in mm else 'no')} | {', '.join(inert) or '-'} | "
                         f"{', '.join(refused) or '-'} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="benchmarks/results")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    todo = jobs()
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(measure, todo, chunksize=4))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "knob_effects.json").write_text(json.dumps(rows, indent=1, sort_keys=True) + "\n")
    print(tables(rows))
    print(f"wrote {out / 'knob_effects.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
