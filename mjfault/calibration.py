"""Thresholds with a guarantee, calibrated on healthy runs (``mjfault calibrate``).

Observers are compared at a matched false-alarm rate, so each residual's threshold comes from
K healthy runs (the healthy twins of a scenario's cells: the faults disabled, the noise, seed,
mismatch and manoeuvre kept) on calibration seeds, at the design point or under a mismatch
distribution (a sweep file's cells). The runs, not their samples, are the exchangeable units
(samples within a run are correlated), and the guarantees are distribution-free:

* rule ``"run"`` (no alarm in a healthy run): with the K window maxima M_(1) <= ... <= M_(K), the
  threshold M_(k), k = ceil((K + 1)(1 - alpha)), gives P(a new healthy run raises an alarm in
  its window) <= alpha (the split-conformal argument; it needs K >= 1/alpha - 1);
* rule ``"sample"`` (the fraction of a run's samples in alarm): with q_i the threshold at which
  run i has a sample-wise false-alarm rate of at most alpha (its ceil((1 - alpha) n)-th smallest
  sample, ``metrics.run_quantile``), a new healthy run's rate exceeds alpha exactly when its own
  q exceeds the threshold; so q_(k), k = ceil((K + 1)(1 - beta)), gives P(a new healthy run's
  sample-wise FAR > alpha) <= beta;
* with ``delta``, the statement holds with confidence 1 - delta over the calibration runs: k is
  the smallest with BinomCDF(k - 1; K, 1 - p) >= 1 - delta (p = alpha, or beta).

A level whose guarantee K cannot give is refused, naming the K it needs. The thresholds file
(JSON) records, per plant kind, rule, level and residual, the threshold with K, k, alpha, beta,
delta and the guarantee in words; the calibration seeds (evaluation seeds must be disjoint);
each observer's fingerprint (its table and design hash: a file of other observers is refused);
and the mjfault version. Scenarios select ``thresholds = "scenario" | "calibrated" | FILE`` (or
``{file = FILE, rule = "sample", far = 0.01}``); every run's JSON records the file's hash.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mjfault.errors import ConfigError
from mjfault.thresholds import FORMAT, RULES

__all__ = ["order_index", "calibrate_rows", "calibrate", "calibration_sweep"]


def order_index(K: int, p: float, delta: float | None = None) -> int:
    """k (1-based) of the order statistic with P(a new value > X_(k)) <= p over K exchangeable
    values (marginal: ceil((K + 1)(1 - p))), or, with ``delta``, that bound with confidence
    1 - delta; ConfigError when K is too small for it."""
    if not (0.0 < p < 1.0):
        raise ConfigError(f"calibrate: a false-alarm rate or risk of {p!r}; allowed: 0 < p < 1")
    if delta is None:
        k = math.ceil((K + 1) * (1.0 - p) - 1e-12)
        need = math.ceil(1.0 / p - 1.0 - 1e-12)
    else:
        if not (0.0 < delta < 1.0):
            raise ConfigError(f"calibrate: delta = {delta!r}; allowed: 0 < delta < 1")
        from scipy.stats import binom

        k = next((j for j in range(1, K + 1) if binom.cdf(j - 1, K, 1.0 - p) >= 1.0 - delta), K + 1)
        need = math.ceil(math.log(delta) / math.log(1.0 - p) - 1e-12)  # k = K needs (1-p)^K <= delta
    if k > K or K < 1:
        what = f"p = {p:g}" + ("" if delta is None else f" with confidence {1 - delta:g}")
        raise ConfigError(f"calibrate: K = {K} healthy runs are too few for {what}: the guarantee needs "
                          f"K >= {need}")
    return max(k, 1)


def _guarantee(rule: str, alpha: float, beta: float | None, delta: float | None, K: int, k: int) -> str:
    conf = "" if delta is None else f", with confidence {1 - delta:g} over the calibration runs"
    if rule == "run":
        return (f"P(a new healthy run raises an alarm in its window) <= {alpha:g}{conf} (the {k}-th of "
                f"{K} window maxima)")
    return (f"P(a new healthy run's sample-wise false-alarm rate > {alpha:g}) <= {beta:g}{conf} (the {k}-th "
            f"of {K} per-run thresholds)")


def calibrate_rows(rows: list[dict], residuals: list[str], levels: Mapping[str, list[float]], *,
                   beta: float = 0.05, delta: float | None = None) -> dict:
    """kind -> rule -> level -> residual -> {threshold, K, k, alpha, beta, delta, guarantee} from
    healthy runs' table rows (their ``residual_stats`` columns). ``levels``: rule -> alphas."""
    from mjfault.metrics import CALIBRATION_LEVELS, level_key

    out: dict[str, Any] = {}
    for kind in sorted({r["plant"] for r in rows}):
        mine = [r for r in rows if r["plant"] == kind]
        bad = [r for r in mine if r.get("status") != "ok"]
        if bad:
            raise ConfigError(f"calibrate: {len(bad)} healthy run(s) on the {kind} plant did not finish "
                              f"({bad[0].get('status')}: {str(bad[0].get('status_message'))[:120]}); a "
                              "calibration needs healthy runs that stay in their envelope")
        block = out.setdefault(kind, {})
        for rule, alphas in levels.items():
            if rule not in RULES:
                raise ConfigError(f"calibrate: rule {rule!r}; allowed: {', '.join(RULES)}")
            for alpha in alphas:
                if rule == "sample" and alpha not in CALIBRATION_LEVELS:
                    raise ConfigError(f"calibrate: sample-wise false-alarm rate {alpha!r}; allowed: "
                                      f"{', '.join(map(level_key, CALIBRATION_LEVELS))}")
                k = order_index(len(mine), alpha if rule == "run" else beta, delta)
                for key in residuals:
                    column = (f"residual_stats.{key}.max" if rule == "run"
                              else f"residual_stats.{key}.quantiles.{level_key(alpha)}")
                    values = [r.get(column) for r in mine]
                    if any(v is None or not math.isfinite(v) for v in values):
                        raise ConfigError(f"calibrate: residual {key!r} has no finite statistic in some "
                                          f"healthy run on the {kind} plant ({column})")
                    # (sorted with the run as tie-break: the run named is the same on every rerun)
                    order = sorted(range(len(mine)), key=lambda i: (values[i], mine[i].get("cell", i)))
                    at = mine[order[k - 1]]
                    block.setdefault(rule, {}).setdefault(level_key(alpha), {})[key] = {
                        "threshold": float(values[order[k - 1]]), "K": len(mine), "k": k, "alpha": alpha,
                        "beta": beta if rule == "sample" else None, "delta": delta,
                        # the run whose statistic is the threshold: a reader reruns it to check
                        "from": {"cell": at.get("cell"), "seed": at.get("seed")},
                        "guarantee": _guarantee(rule, alpha, beta, delta, len(mine), k)}
    return out




DEFAULT_LEVELS = {"sample": (0.001, 0.01, 0.05), "run": (0.05,)}
DEFAULT_SEEDS = range(1000, 1040)  # 40 healthy runs, apart from the seeds evaluations use


def _is_sweep_file(path: Path) -> bool:
    """A sweep file names a scenario; a scenario file names a plant."""
    from mjfault.config import read_toml

    raw = read_toml(path)
    return "scenario" in raw and "plant" not in raw


def calibration_sweep(path: str | os.PathLike, seeds=None):
    """The healthy runs a sweep file calibrates on: its cells' healthy twins, unrecorded."""
    import dataclasses

    from mjfault.sweep import load_sweep

    sweep = load_sweep(path)
    return dataclasses.replace(sweep, name=f"calibrate-{sweep.name}", healthy=True, twins=False, record=False,
                               tracking=False, **({} if seeds is None else {"seeds": tuple(seeds)}))


def calibrate(target: str | os.PathLike, out: str | os.PathLike, *, plants=("mujoco",), seeds=None,
              levels: Mapping[str, Any] | None = None, beta: float = 0.05, delta: float | None = None,
              default: tuple[str, float] = ("sample", 0.01), executor: str = "process",
              workers: int | None = None, work: str | os.PathLike | None = None,
              progress: bool | None = None) -> Path:
    """Calibrate thresholds for ``target``'s detection residuals and write the thresholds file
    ``out`` (module docstring); the path written.

    ``target``: a scenario (name or TOML path), calibrated at its design point on ``seeds``
    (default 1000..1039) and the ``plants``; or a sweep file, whose cells' healthy twins are the
    calibration runs (a mismatch distribution: its ``[sample]`` or grid; ``seeds`` replaces its
    own). ``levels``: rule -> false-alarm rates (default: sample-wise 0.1 %, 1 %, 5 %; run-wise
    5 %). The runs go through :func:`mjfault.sweep.run_sweep` into ``work`` (default
    ``<out>.runs``), so an interrupted calibration resumes."""
    import dataclasses

    import mjfault
    from mjfault.kinds import PLANT_KINDS
    from mjfault.pipeline import code_fingerprint
    from mjfault.sim.runner import Session
    from mjfault.sweep import Sweep, cell_scenario, load_sweep, read_table, run_sweep, sweep_cells
    from mjfault.thresholds import observer_fingerprint

    levels = {rule: tuple(float(a) for a in alphas) for rule, alphas in (levels or DEFAULT_LEVELS).items()}
    for rule, alphas in levels.items():
        if rule not in RULES:
            raise ConfigError(f"calibrate: rule {rule!r}; allowed: {', '.join(RULES)}")
        for a in alphas:
            if not 0.0 < a < 1.0:
                raise ConfigError(f"calibrate: {rule}-wise false-alarm rate {a!r}; allowed: 0 < rate < 1")
    if not 0.0 < beta < 1.0:
        raise ConfigError(f"calibrate: beta = {beta!r}; allowed: 0 < beta < 1")
    if seeds is not None:
        seeds = tuple(int(s) for s in seeds)
        if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
            raise ConfigError(f"calibrate: seeds {list(seeds)[:10]}; allowed: distinct integers >= 0")
    if isinstance(target, Sweep):  # (mjfault score: a benchmark's sweep with an observer added)
        from_sweep = True
        sweep = dataclasses.replace(target, name=f"calibrate-{target.name}", healthy=True, twins=False,
                                    record=False, tracking=False, **({} if seeds is None else {"seeds": tuple(seeds)}))
        target = target.where
    elif (path := Path(target)).suffix == ".toml" and path.is_file() and _is_sweep_file(path):
        from_sweep = True
        sweep = calibration_sweep(path, seeds)
    else:
        from_sweep = False
        if any(p not in PLANT_KINDS for p in plants) or not plants:
            raise ConfigError(f"calibrate: plants {list(plants)}; allowed: some of {', '.join(PLANT_KINDS)}")
        name = str(target)
        scenario = name if not name.endswith(".toml") else str(Path(name).resolve())
        sweep = Sweep(f"calibrate-{Path(name).stem}", scenario, tuple(plants),
                      tuple(DEFAULT_SEEDS if seeds is None else seeds), (), (), (), None, False,
                      Path(name).name, None, False, True)
    if sweep.seeds is None and not (sweep.sample and (sweep.sample.seeds_from is not None
                                                      or any(a.path == "seed" for a in sweep.sample.axes))):
        raise ConfigError(f"calibrate: {sweep.where} has no seeds; give seeds (the healthy runs)")
    sweep = dataclasses.replace(sweep, tracking=False)  # (the healthy runs' residuals are what counts)
    out = Path(out)
    work = Path(work) if work is not None else out.with_name(out.name + ".runs")
    run_sweep(sweep, work, executor=executor, workers=workers, progress=progress)
    rows = read_table(work).to_pylist()
    cells = sweep_cells(sweep)
    varied = sorted({p for p, _ in sweep.grid} | {p for c in sweep.cases for p, _ in c}
                    | ({a.path for a in sweep.sample.axes} if sweep.sample else set()))
    if any(p.startswith(("observers", "metrics", "thresholds")) for p in varied):
        raise ConfigError(f"calibrate: {sweep.where} varies {next(p for p in varied if p.startswith(('observers', 'metrics', 'thresholds')))!r}; "
                          "a threshold is calibrated for one observer and residual: vary the plant, not them")
    observers: dict[str, str] = {}
    residuals: list[str] = []
    for kind in sweep.plants:  # (the observers are the scenario's in every cell)
        scenario = cell_scenario(sweep, next(c for c in cells if c.plant == kind))
        session = Session(scenario, kind, check_only=True)
        specs = [s for s in scenario["observers"] if s.get("name") in {o.name for o in session.observers}]
        for o, spec in zip(session.observers, specs):
            fp = observer_fingerprint(spec, o)
            if observers.setdefault(o.name, fp) != fp:  # (a design solved per kind: one fingerprint each)
                observers[f"{o.name}@{kind}"] = fp
        residuals = list(dict.fromkeys([*residuals, *(d["residual"] for d in session.metrics_config["detection"])]))
    kinds = calibrate_rows(rows, residuals, levels, beta=beta, delta=delta)
    default_rule, default_far = default
    from mjfault.metrics import level_key

    if level_key(default_far) not in {level_key(a) for a in levels.get(default_rule, ())}:
        default_rule, default_far = next((r, a[0]) for r, a in levels.items() if a)
    first = cell_scenario(sweep, cells[0])
    doc = {
        "format": FORMAT, "scenario": first["name"], "mjfault": mjfault.__version__, "code": code_fingerprint(),
        "seeds": sorted({r["seed"] for r in rows}),
        "calibration": {"runs": {k: sum(1 for r in rows if r["plant"] == k) for k in sweep.plants},
                        "sweep": str(target) if from_sweep else None,
                        "varied": varied,
                        "beta": beta, "delta": delta},
        "observers": observers,
        "default": {"rule": default_rule, "far": level_key(default_far)},
        "kinds": kinds,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n")
    os.replace(tmp, out)
    return out
