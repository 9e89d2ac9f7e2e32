"""Run a scenario and write everything it produced: what ``mjfault run`` does.

Output files are always named ``<scenario>.<plant>.<ext>`` (ext = rrd, npz,
json), so that both plants can be run into one folder and a script can build
the path without knowing whether the other plant was run too.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

import mujoco
import numpy as np

import mjfault
from mjfault.errors import ConfigError, RunStopped
from mjfault.sim.result import SimResult
from mjfault.sim.runner import Session


# Every package whose numerics can change a run's numbers (the solvers through the designs).
NUMERICAL_PACKAGES = ("mujoco", "numpy", "scipy", "cvxpy", "clarabel", "scs", "osqp", "rerun-sdk", "numba",
                      "llvmlite")


def versions() -> dict[str, str]:
    """Installed versions of mjfault, Python and every numerical dependency (read from the
    package metadata: no solver is imported for it)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"mjfault": mjfault.__version__, "python": platform.python_version()}
    for name in NUMERICAL_PACKAGES:
        try:
            out[name.replace("-", "_")] = version(name)
        except PackageNotFoundError:
            out[name.replace("-", "_")] = "not installed"
    out["mujoco"] = mujoco.__version__  # the loaded library, which is what ran
    out["numpy"] = np.__version__
    return out


# the files whose content can change a run's numbers: code, models, shipped scenarios
CODE_SUFFIXES = (".py", ".xml", ".toml", ".json")  # (.json: the shipped calibrated thresholds)


def code_fingerprint() -> str:
    """A hash of this installation's own code and models (``CODE_SUFFIXES`` under the package and
    its ``models``): what ``versions()`` cannot tell apart, an edit within one version. A sweep
    keeps it with each finished cell and runs the cells of other code again; the loaded plugins'
    sources count too (:mod:`mjfault.plugins`). Not cached:
    models and scenarios are read at run time, so an edit in a long-lived process counts."""
    import hashlib
    from importlib.util import find_spec

    package = Path(mjfault.__file__).parent
    models = [Path(p) for p in find_spec("mjfault.models").submodule_search_locations]
    files = {}  # name -> path, the same names whether models/ is inside the package (a wheel) or not
    for root, prefix in ((package, "mjfault"), *((m, "models") for m in models)):
        for path in root.rglob("*"):
            if path.suffix in CODE_SUFFIXES and "__pycache__" not in path.parts and not (
                    root == package and any(m in path.parents for m in models)):
                files[f"{prefix}/{path.relative_to(root).as_posix()}"] = path
    h = hashlib.sha256()
    for name in sorted(files):
        data = files[name].read_bytes()
        h.update(f"{name}\0{len(data)}\0".encode() + data)
    from mjfault.plugins import fingerprint as plugins_fingerprint

    plugins = plugins_fingerprint()
    if plugins:  # (no plugin: the same fingerprint as before plugins existed)
        h.update(f"plugins\0{plugins}".encode())
    return h.hexdigest()[:16]


def run_id(scenario: dict, plant_kind: str, seed: int) -> str:
    """What identifies a run's result: the resolved scenario, the plant kind, the seed and the
    versions of everything numerical (the three files of a run carry it)."""
    from mjfault.hashing import fingerprint

    resolved = {k: v for k, v in scenario.items() if not k.startswith("_")}
    return fingerprint(resolved, plant_kind, int(seed), versions(), thresholds_identity(scenario))[:16]


def thresholds_identity(scenario: dict) -> str | None:
    """The hash of the thresholds file a scenario selects (its content is part of what a run
    computes), or None for the scenario's own thresholds."""
    from mjfault.thresholds import file_hash, shipped_thresholds

    selection = scenario.get("thresholds", "scenario")
    name = selection.get("file") if isinstance(selection, dict) else selection
    if name in (None, "scenario"):
        return None
    path = shipped_thresholds(scenario["name"]) if name == "calibrated" else Path(name)
    if not path.is_absolute() and scenario.get("_dir"):
        path = Path(scenario["_dir"]) / path
    try:
        return file_hash(path)
    except OSError as exc:
        raise ConfigError(f"{scenario.get('_where', scenario['name'])}: thresholds file {path}: cannot be read "
                          f"({exc.strerror or exc})") from None


def run_document(result: SimResult, twin: SimResult | None = None, calibration=None) -> dict:
    """The metrics JSON of a run: identification, cost, and metrics computed from the run (its
    false alarms from its healthy ``twin`` where there is one; scored at the ``calibration``'s
    levels, rule -> level -> residual -> threshold, where there are some)."""
    from mjfault.metrics import metrics_for

    doc = {
        "run_id": result.run_id,
        "scenario": result.scenario,
        "plant": result.plant,
        "seed": result.seed,
        "status": result.status,
        # why a run that did not finish stopped, and when and where ({"time_s", "channel"})
        "status_message": result.status_message,
        "stop": result.stop,
        "sim_time_s": float(result.t[-1]) if result.n else 0.0,
        "wall_time_s": result.wall_time_s,
        "physics_steps": result.physics_steps,
        "control_steps": result.control_steps,
        "physics_dt": result.physics_dt,
        "control_dt": result.control_dt,
        "versions": versions(),
        "designs": result.designs,
        # every channel's unit, as the recording's meta holds it (SimResult.units)
        "units": result.units,
        # where the detection thresholds came from (a calibration file: its hash and guarantee)
        "thresholds": result.thresholds,
    }
    doc.update(metrics_for(result, twin, calibration))
    if twin is not None:
        doc["twin"] = {"status": twin.status, "status_message": twin.status_message, "n": twin.n}
    return doc


def compare_modes(scenario: dict, plant_kind: str, seed, session: Session, result: SimResult,
                  tracking: dict, progress=None, say=None) -> dict:
    """Rerun the scenario under every other FTC mode (same seed, same plant,
    nothing recorded) and tabulate the tracking errors: seed 000 Table 2 (a
    state against the controller's reference) or seed 001 Fig. 7 (a clean
    output that should stay at 0, e.g. the lateral deviation from the path)."""
    from mjfault.kinds import mode_label
    from mjfault.metrics import tracking_table

    if "state" in tracking:
        name, names, signal = tracking["state"], result.state_names, "state"
        reference_profile = session.controller.reference
        if reference_profile is None:
            raise ConfigError("metrics.tracking.state needs a controller with a reference (kind = 'pid')")
        reference = [reference_profile(t) for t in result.t.tolist()]
    else:
        name, names, signal = tracking["output"], result.output_names, "y_clean"
        reference = np.zeros(result.n)
    if name not in names:
        raise ConfigError(f"metrics.tracking.{'state' if signal == 'state' else 'output'} = {name!r}; "
                          f"the plant's: {', '.join(names)}")
    index = names.index(name)
    tracked = {}
    current = scenario.get("ftc", "none")
    for mode in tracking["modes"]:
        if mode == current and isinstance(mode, bool) == isinstance(current, bool):
            tracked[mode_label(mode)] = getattr(result, signal)[:, index]
            continue
        other = dict(scenario, ftc=mode)
        label = f"{plant_kind}, ftc = {mode_label(mode)}"
        if say is not None:
            say(f"metrics.tracking: rerunning {scenario['name']} [{plant_kind}] with ftc = {mode_label(mode)}")
        rerun = Session(other, plant_kind, seed).run(
            None if progress is None else lambda k, n: progress(label, k, n))
        tracked[mode_label(mode)] = getattr(rerun, signal)[:, index]
    table = tracking_table(result.t, reference, tracked, tracking["periods"],
                           mode_label(tracking["modes"][0]))
    table["state" if signal == "state" else "output"] = name
    return table


def check_every_plant_kind(scenario: dict, seed: int | None = None, kinds=None) -> None:
    """Build the scenario's session on every plant kind without running it: every key of
    every section (both kinds' plant options, faults, observers, controller, metrics) is
    validated before any run starts, so a bad key never costs a finished run. ``kinds``: the
    plant kinds that will run (default: all); on the others a mismatch knob given for every kind
    that they lack belongs to the kinds that run and is not refused."""
    from mjfault.kinds import PLANT_KINDS

    kinds = PLANT_KINDS if kinds is None else tuple(kinds)
    for kind in PLANT_KINDS:
        Session(scenario, kind, seed, check_only=kind not in kinds)


def output_stem(scenario_name: str, plant_kind: str, seed: int | None = None) -> str:
    """``NAME.<plant>``, and ``.seed<N>`` for a run with a seed other than the scenario's, so a
    loop over seeds into one folder keeps every seed's files."""
    return f"{scenario_name}.{plant_kind}" + ("" if seed is None else f".seed{seed}")


def run_and_write(scenario: dict, plant_kind: str, out_dir: Path, seed: int | None = None,
                  record: bool = True, progress=None, say=None, tracking: bool = True, twin: bool = False):
    """Run to the end (or to a divergence) and write rrd/npz/json.

    Returns (result, document, paths, error) where error is the
    RunStopped (SimulationDiverged, LostControl) that stopped the run, if any; the partial result is
    written either way. ``tracking``: rerun the other FTC modes of ``metrics.tracking`` for the
    document's tracking table. ``twin``: also run the healthy twin (the faults disabled, the rest
    the same), from which the false alarms come. ``progress(label, k, n)`` follows the run and the
    tracking reruns; ``say(text)`` is told what is about to happen (the reruns, the twin).
    """
    from mjfault.faults.injector import has_twin, healthy_twin

    out_dir = Path(out_dir)
    if record:  # a bad --out must fail before the simulation, not after it
        out_dir.mkdir(parents=True, exist_ok=True)
        if not os.access(out_dir, os.W_OK):
            raise ConfigError(f"output folder {out_dir} is not writable")
    session = Session(scenario, plant_kind, seed)
    twin_session = Session(healthy_twin(scenario), plant_kind, seed) if twin and has_twin(scenario) else None
    result, error = run_session(session, None if progress is None else lambda k, n: progress(plant_kind, k, n))
    twin_result = None
    if twin_session is not None:
        if say is not None:
            say(f"twin: running {scenario['name']} [{plant_kind}] with its faults disabled (its false alarms)")
        twin_result, _ = run_session(twin_session, None if progress is None
                                     else lambda k, n: progress(f"{plant_kind}, healthy twin", k, n))
    return finish_run(scenario, plant_kind, out_dir, seed, session, result, error, record, progress, say,
                      tracking, twin=twin_result)


def run_session(session: Session, progress=None) -> tuple[SimResult, Exception | None]:
    """Run a session to its end: (its result, what stopped it or None). A run that diverged or
    left its envelope keeps what it simulated, as does one a fault formula stopped at some t."""
    try:
        return session.run(progress), None
    except RunStopped as exc:  # diverged or lost control: what it simulated is the result
        return exc.partial, exc
    except ConfigError as exc:
        if session.k == 0:
            raise
        return session.stop(f"stopped after t = {session.t[session.k - 1]:.6g} s: {exc}"), exc


def finish_run(scenario: dict, plant_kind: str, out_dir: Path, seed, session: Session, result: SimResult,
               error, record: bool = True, progress=None, say=None, tracking: bool = True, twin=None):
    """The document (with the tracking reruns) and files of a finished run, as
    :func:`run_and_write` returns them; ``error`` is what stopped the run (None: it finished),
    also for the runs of a batch; ``twin``: its healthy twin's result."""
    from mjfault.record import write_run

    result.run_id = run_id(scenario, plant_kind, result.seed)
    doc = run_document(result, twin, session.calibration)
    # each accepted fault: did it change its port while active (a sweep row leaves it out: the
    # run's JSON and `mjfault run` say it)
    doc["injection"] = session.injection()
    if session.injector.triggered:  # when each trigger fired, its episodes' onsets and stops
        doc["triggers"] = session.triggers()
    tracking = scenario["metrics"].get("tracking") if tracking else None
    if tracking is not None and error is None:
        try:
            doc["tracking"] = compare_modes(scenario, plant_kind, seed, session, result, tracking,
                                            progress, say)
        except (ConfigError, RunStopped) as exc:  # the finished run is still written
            doc["tracking"] = {"error": str(exc)}
    paths = {}
    if record:
        other_seed = None if result.seed == scenario["seed"] else result.seed
        paths = write_run(result, doc, Path(out_dir), output_stem(scenario["name"], plant_kind, other_seed))
    return result, doc, paths, error
