"""Observers compared fairly (issue 26): healthy twins, calibrated thresholds with a guarantee,
sampled axes, matched false-alarm rates and paired comparisons, honest intervals."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

import mjfault
from mjfault.calibration import calibrate, calibrate_rows, order_index
from mjfault.cli import main
from mjfault.config import load_scenario
from mjfault.errors import ConfigError
from mjfault.faults.injector import has_twin, healthy_twin
from mjfault.intervals import median_interval, order_coverage, paired, proportion_interval
from mjfault.metrics import metrics_for, run_quantile
from mjfault.sampling import draws, parse_sample
from mjfault.sim.runner import Session
from mjfault.sweep import read_table, run_sweep

SCENARIO = "hydraulic-slider-combined"


# --- order statistics ----------------------------------------------------------------------------

def test_order_statistic_indices_are_the_textbook_ones():
    assert order_index(99, 0.01) == 99 and order_index(20, 0.05) == 20 and order_index(19, 0.05) == 19
    assert order_index(40, 0.05) == 39 and order_index(1000, 0.01) == 991
    with pytest.raises(ConfigError, match=r"K = 18 healthy runs are too few .* K >= 19"):
        order_index(18, 0.05)
    with pytest.raises(ConfigError, match="0 < p < 1"):
        order_index(40, 1.5)
    # with confidence: the smallest k with BinomCDF(k - 1; K, 1 - alpha) >= 1 - delta
    from scipy.stats import binom

    k = order_index(300, 0.05, delta=0.1)
    assert binom.cdf(k - 1, 300, 0.95) >= 0.9 > binom.cdf(k - 2, 300, 0.95)
    with pytest.raises(ConfigError, match="confidence"):
        order_index(40, 0.05, delta=0.1)


def test_the_run_wise_guarantee_holds_on_exchangeable_runs():
    """E[P(a new run > M_(k))] = 1 - k / (K + 1) <= alpha, whatever the distribution: 4000
    calibrations of K = 40 Gumbel window maxima, each judged by its exact exceedance."""
    rng = np.random.default_rng(11)
    K, alpha = 40, 0.05
    k = order_index(K, alpha)
    exceed = []
    for _ in range(4000):
        maxima = np.sort(rng.gumbel(size=K))
        tau = maxima[k - 1]
        exceed.append(1.0 - math.exp(-math.exp(-tau)))  # 1 - F(tau) of the standard Gumbel
    mean, se = float(np.mean(exceed)), float(np.std(exceed) / math.sqrt(len(exceed)))
    assert mean <= alpha + 3 * se and abs(mean - (1 - k / (K + 1))) < 4 * se


def test_a_run_quantile_leaves_at_most_alpha_of_the_samples_above_it():
    rng = np.random.default_rng(3)
    for n in (10, 997, 2000):
        x = rng.normal(size=n)
        for alpha in (0.001, 0.01, 0.05, 0.1):
            q = run_quantile(x, alpha)
            assert np.sum(x > q) <= alpha * n + 1e-9
            assert np.sum(x >= q) > alpha * n  # (the smallest such: one step lower leaves too many)


def test_calibrate_rows_takes_the_kth_statistic_and_states_the_guarantee():
    rows = [{"plant": "mujoco", "status": "ok", "seed": i, "residual_stats.o/r.max": float(i),
             "residual_stats.o/r.quantiles.0.01": float(100 - i)} for i in range(20)]
    out = calibrate_rows(rows, ["o/r"], {"run": [0.05], "sample": [0.01]}, beta=0.05)
    run, sample = out["mujoco"]["run"]["0.05"]["o/r"], out["mujoco"]["sample"]["0.01"]["o/r"]
    assert (run["threshold"], run["k"], run["K"]) == (19.0, 20, 20)
    assert (sample["threshold"], sample["k"]) == (100.0, 20)
    assert run["from"] == {"cell": None, "seed": 19} and sample["from"]["seed"] == 0
    assert "sample-wise false-alarm rate > 0.01) <= 0.05" in sample["guarantee"]
    rows[3]["status"] = "lost_control"
    with pytest.raises(ConfigError, match="did not finish"):
        calibrate_rows(rows, ["o/r"], {"run": [0.05]})
    with pytest.raises(ConfigError, match="allowed: 0.001"):
        calibrate_rows([r for r in rows if r["status"] == "ok"], ["o/r"], {"sample": [0.03]})


# --- healthy twins -------------------------------------------------------------------------------

def test_a_healthy_twin_is_the_run_until_the_first_fault_and_gives_its_false_alarms():
    scenario = load_scenario(SCENARIO, duration=6.0)
    twin = healthy_twin(scenario)
    assert has_twin(scenario) and not has_twin(twin)
    assert [f.get("enabled", True) for f in twin["faults"]] == [False, False, False, True]  # noise stays
    a, b = Session(scenario, "nominal").run(), Session(twin, "nominal").run()
    first = min(int(np.flatnonzero(v)[0]) for k, v in a.faults_active.items() if k != "noise" and v.any())
    assert a.t[first] == 2.5
    for name in ("y_meas", "state"):
        assert getattr(a, name)[:first].tobytes() == getattr(b, name)[:first].tobytes()
    assert not any(v.any() for k, v in b.faults_active.items() if k != "noise")
    m = metrics_for(a, twin=b)
    for key, d in m["detection"].items():
        assert d["false_alarm_source"] == "twin" and d["fault_free_samples"] == int(((b.t >= 1.0) & (b.t <= 6.0)).sum())
        assert d["false_alarm_rate"] == pytest.approx(float(b.alarms[key][(b.t >= 1.0) & (b.t <= 6.0)].mean()))
        assert "within_false_alarm_rate" in d and "twin_alarmed" in d


def test_mjfault_run_twin_and_a_disabled_fault(tmp_path, capsys):
    assert main(["run", SCENARIO, "--plant", "nominal", "--set", "duration=5", "--twin", "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / f"{SCENARIO}.nominal.json").read_text())
    assert doc["twin"]["status"] == "ok" and doc["detection"]["smo/fa"]["false_alarm_source"] == "twin"
    with pytest.raises(ConfigError, match="enabled"):
        Session(load_scenario(SCENARIO, ["faults.0.enabled=1"]), "nominal")


# --- calibration files ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    """Thresholds of the nominal slider from 20 healthy runs (seeds 0-19), 6 s each."""
    folder = tmp_path_factory.mktemp("cal")
    sweep = folder / "cal.toml"
    sweep.write_text(f'scenario = "{SCENARIO}"\nplants = ["nominal"]\nduration = 6.0\n'
                     'seeds = { start = 0, count = 20 }\n'
                     "set = ['metrics.detection.3={residual = \"smo/output\", fault = \"fa\", threshold = 1.0}']\n")
    path = calibrate(sweep, folder / "t.json", levels={"sample": [0.01, 0.05], "run": [0.05]},
                     executor="serial", progress=False)
    return path


def test_calibrate_writes_a_file_every_run_records(calibrated, tmp_path):
    doc = json.loads(calibrated.read_text())
    assert doc["scenario"] == SCENARIO and doc["seeds"] == list(range(20)) and doc["default"] == {
        "rule": "sample", "far": "0.01"}
    entry = doc["kinds"]["nominal"]["sample"]["0.01"]["smo/fa"]
    assert entry["K"] == 20 and entry["k"] == 20 and entry["beta"] == 0.05
    r = mjfault.run(mjfault.load(SCENARIO, duration=6.0, thresholds=str(calibrated)), "nominal", seed=100)
    assert r.metrics["thresholds"]["sha256"] and r.metrics["thresholds"]["rule"] == "sample"
    assert r.result.metrics_config["detection"][0]["threshold"] == entry["threshold"]
    assert set(r.metrics["matched"]) == {"sample", "run"} and set(r.metrics["matched"]["sample"]) == {"0.01", "0.05"}
    run = mjfault.run(mjfault.load(SCENARIO, duration=6.0, thresholds={"file": str(calibrated), "rule": "run",
                                                                        "far": 0.05}), "nominal", seed=100)
    assert run.result.metrics_config["detection"][0]["threshold"] == doc["kinds"]["nominal"]["run"]["0.05"]["smo/fa"][
        "threshold"]


def test_the_sample_wise_bound_holds_on_held_out_healthy_runs(calibrated):
    """P(a new healthy run's sample-wise FAR > 1 %) <= 5 % (K = 20, k = 20): on 20 held-out
    healthy runs (seeds 100-119) the count above 1 % stays where a 5 % rate puts it (at most 3
    of 20 has probability 0.98 under it)."""
    scenario = healthy_twin(load_scenario(SCENARIO, [f"thresholds='{calibrated}'"], duration=6.0))
    above = 0
    for seed in range(100, 120):
        r = Session(scenario, "nominal", seed).run()
        w = (r.t >= 1.0) & (r.t <= 6.0)
        above += any(r.alarms[k][w].mean() > 0.01 for k in ("smo/fa",))
    assert above <= 3


@pytest.mark.parametrize("override, needle", [
    (["observers.0.rho_a=4e4"], "observer 'smo' was calibrated with other settings"),
    (["plant_options.nominal={}", "name='other'"], "calibrated for scenario"),
])
def test_a_thresholds_file_of_other_observers_or_another_scenario_is_refused(calibrated, tmp_path, override, needle):
    scenario_path = tmp_path / "s.toml"
    scenario_path.write_text(mjfault.config.scenario_path(SCENARIO).read_text())
    with pytest.raises(ConfigError, match=needle):
        Session(load_scenario(str(scenario_path), [*override, f"thresholds='{calibrated}'"], duration=6.0), "nominal")


def test_a_damaged_or_foreign_thresholds_file_is_one_line(calibrated, tmp_path, capsys):
    bad = tmp_path / "bad.json"
    for text, needle in (("{", "not readable as JSON"), ('{"format": "x"}', "not an mjfault thresholds file")):
        bad.write_text(text)
        status = main(["run", SCENARIO, "--plant", "nominal", "--set", f"thresholds='{bad}'", "--out", str(tmp_path)])
        err = capsys.readouterr().err
        assert status == 2 and needle in err and err.count("\n") == 1
    doc = json.loads(calibrated.read_text())
    doc["mjfault"] = "0.0.1"
    bad.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="calibrated by mjfault 0.0.1"):
        Session(load_scenario(SCENARIO, [f"thresholds='{bad}'"]), "nominal")
    with pytest.raises(ConfigError, match="no level sample 0.1"):
        Session(load_scenario(SCENARIO, [f"thresholds={{file = '{calibrated}', far = 0.1}}"]), "nominal")
    with pytest.raises(ConfigError, match="no calibration for the mujoco plant"):
        Session(load_scenario(SCENARIO, [f"thresholds='{calibrated}'"]), "mujoco")
    with pytest.raises(ConfigError, match="no shipped calibration"):
        Session(load_scenario("hydraulic-slider-healthy", ["thresholds='calibrated'"]), "nominal")


@pytest.mark.parametrize("argv, needle", [
    (["--sample", "1.5"], "rates 0 < r < 1"), (["--sample", "x"], "not a number"),
    (["--seeds", "5:5"], "--seeds"), (["--sample", "0.01", "--run", "0.001", "--seeds", "0:20"], "K >= 999"),
])
def test_calibrate_bad_input_is_one_line(tmp_path, capsys, argv, needle):
    status = main(["calibrate", SCENARIO, "--plant", "nominal", "--out", str(tmp_path / "t.json"),
                   "--executor", "serial", *argv])
    err = capsys.readouterr().err
    assert status == 2 and needle in err and err.count("\n") == 1, err


def test_evaluation_seeds_must_be_disjoint_from_the_calibrations(calibrated, tmp_path):
    sweep = tmp_path / "e.toml"
    sweep.write_text(f'scenario = "{SCENARIO}"\nplants = ["nominal"]\nduration = 6.0\nseeds = [3, 200]\n'
                     f"set = [\"thresholds='{calibrated}'\"]\n")
    with pytest.raises(ConfigError, match="seed 3, one of the seeds that calibrated"):
        run_sweep(sweep, tmp_path / "out", executor="serial", progress=False)


# --- sampled axes --------------------------------------------------------------------------------

@pytest.mark.parametrize("axis, needle", [
    ("{ uniform = [2.0, 1.0] }", "lo < hi"), ("{ loguniform = [0.0, 1.0] }", "0 < lo"),
    ("{ normal = [1.0, 0.0] }", "sd > 0"), ("{ choice = [] }", "non-empty"),
    ("{ normal = [0.0, 1.0], clip = [50.0, 60.0] }", "has mass"), ("{ beta = [1, 2] }", "exactly one of"),
    ("{ uniform = [0, 1], normal = [0, 1] }", "exactly one of"), ("{ integers = [3, 3] }", "lo < hi"),
    ("{ choice = [1, 2], signed = true }", "numeric axis"),
])
def test_a_distribution_with_no_support_is_refused(axis, needle):
    with pytest.raises(ConfigError, match=needle):
        parse_sample({"n": 8, "axes": {"mismatch.x": _toml(axis)}}, "s.toml")


def _toml(text):
    import tomllib

    return tomllib.loads(f"v = {text}")["v"]


def test_sampled_draws_are_seeded_inside_their_support_and_signed_both_ways():
    design = parse_sample({"n": 64, "seed": 5, "axes": {
        "a": {"uniform": [0.5, 2.0], "signed": True}, "b": {"loguniform": [0.01, 1.0]},
        "c": {"normal": [1.0, 0.1], "clip": [0.9, 1.1]}, "d": {"choice": ["x", "y", "z"]},
        "seed": {"integers": [0, 10]}}}, "s.toml")
    first, again = draws(design), draws(design)
    assert first == again and len(first) == 64
    a = np.array([dict(d)["a"] for d in first])
    assert np.all((np.abs(a) >= 0.5) & (np.abs(a) <= 2.0)) and (a < 0).sum() > 20 and (a > 0).sum() > 20
    assert all(0.01 <= dict(d)["b"] <= 1.0 and 0.9 <= dict(d)["c"] <= 1.1 for d in first)
    assert {dict(d)["d"] for d in first} == {"x", "y", "z"} and {dict(d)["seed"] for d in first} <= set(range(10))
    with pytest.raises(ConfigError, match="power of two"):
        parse_sample({"n": 10, "axes": {"a": {"uniform": [0, 1]}}}, "s.toml")
    assert len(draws(parse_sample({"n": 10, "method": "lhs", "axes": {"a": {"uniform": [0, 1]}}}, "s.toml"))) == 10


SAMPLED = (f'scenario = "{SCENARIO}"\nplants = ["mujoco"]\nduration = 4.0\ntracking = false\n'
           '[sample]\nn = 4\nseed = 9\n[sample.axes]\n"faults.0.scale" = {{ uniform = [0.3, 1.5], signed = true }}\n'
           '"faults.0.shift" = {{ uniform = [0.0, 1.0] }}\n"seed" = {{ integers = [0, 100] }}\n'
           '{grid}')


def _csv(folder: Path) -> bytes:
    return (folder / "results.csv").read_bytes() + (folder / "results.parquet").read_bytes()


def test_a_sampled_sweep_with_twins_is_the_same_bytes_across_batches_executors_and_resumes(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SAMPLED.format(grid='[grid]\n"mismatch.load_mass" = [1.0, 1.5]\n'))
    run_sweep(path, tmp_path / "alone", executor="serial", progress=False, batch=1)
    run_sweep(path, tmp_path / "batched", executor="serial", progress=False)
    run_sweep(path, tmp_path / "pool", executor="process", workers=2, progress=False, batch=3)
    assert _csv(tmp_path / "batched") == _csv(tmp_path / "alone") == _csv(tmp_path / "pool")
    rows = read_table(tmp_path / "alone").to_pylist()
    assert len(rows) == 8 and [r["draw"] for r in rows] == [0, 1, 2, 3] * 2
    assert all(r["detection.smo/fa.false_alarm_source"] == "twin" for r in rows)
    assert len({r["draw.seed"] for r in rows}) > 1 and rows[0]["seed"] == rows[0]["draw.seed"]
    # killed halfway: some cells lost; the resumed sweep ends with the same bytes
    for cell in sorted((tmp_path / "alone" / "cells").glob("*.json"))[::2]:
        cell.unlink()
    (tmp_path / "alone" / "results.parquet").unlink()
    run_sweep(path, tmp_path / "alone", executor="serial", progress=False)
    assert _csv(tmp_path / "alone") == _csv(tmp_path / "pool")


def test_report_scores_at_matched_rates_and_compares_pairs(calibrated, tmp_path):
    from mjfault.report import compare, matched

    path = tmp_path / "e.toml"
    path.write_text(f'scenario = "{SCENARIO}"\nplants = ["nominal"]\nduration = 6.0\ntracking = false\n'
                    '[sample]\nn = 8\nseed = 9\nseeds_from = 200\n[sample.axes]\n'
                    '"faults.0.scale" = { uniform = [0.3, 1.5], signed = true }\n'
                    '"faults.0.shift" = { uniform = [0.0, 1.0] }\n'
                    f"[grid]\nthresholds = ['{calibrated}']\n"
                    '"metrics.detection.3" = [{ residual = "smo/output", fault = "fa", threshold = 1.0 }]\n')
    rows = read_table(run_sweep(path, tmp_path / "out", executor="serial", progress=False)).to_pylist()
    scores = matched(rows)
    smo = next(m for m in scores if m["name"] == "smo/fa" and m["rule"] == "sample" and m["level"] == "0.01")
    assert smo["cells"] == 8 and smo["episodes"] == 8 and smo["detection"]["n"] == 8
    assert smo["twin_far"] <= 0.05 and smo["delay"]["n"] == smo["detected"]
    pairs = compare(rows)
    pair = next(p for p in pairs if (p["a"], p["b"], p["level"]) == ("smo/fa", "smo/output", "0.01"))
    assert pair["fault"] == "fa" and "p_holm" in pair and pair["delay_difference"]["pairs"] <= 8
    assert main(["report", str(tmp_path / "out")]) == 0
    md = (tmp_path / "out" / "report.md").read_text()
    assert "### At matched false-alarm rates" in md and "### Paired comparisons" in md
    assert (tmp_path / "out" / f"{SCENARIO}.nominal.roc.png").is_file()


# --- intervals -----------------------------------------------------------------------------------

def test_median_intervals_say_their_real_level():
    assert order_coverage(3, 1) == 0.75 and round(order_coverage(10, 2), 4) == 0.9785
    assert round(order_coverage(10, 3), 4) == 0.8906
    m = median_interval([3.0, 1.0, 2.0])
    assert (m["low"], m["high"], m["level"]) == (1.0, 3.0, 0.75)
    m = median_interval(list(range(10)))
    assert (m["low"], m["high"]) == (1, 8) and round(m["level"], 4) == 0.9785
    assert median_interval([None, float("nan")])["median"] is None
    p = proportion_interval(0, 10)
    assert p["low"] == 0.0 and 0.25 < p["high"] < 0.35  # Clopper-Pearson: 0.308
    d = paired([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], [0.5, 1.0, 1.0, 2.0, 2.0, 3.0, 3.5])
    assert d["pairs"] == 7 and d["b_lower"] == 7 and d["p_value"] < 0.05


def test_the_committed_coverage_table_is_what_the_benchmark_measures():
    """docs/intervals.md holds benchmarks/interval_coverage.py's table; here its order-statistic
    column and level are recomputed for the normal rows (the bootstraps take the benchmark's
    benchmark's minutes), and the percentile bootstrap's shortfall it shows at n = 3 and 10 is checked."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from interval_coverage import REPS, SEED, distributions

    text = (Path(__file__).resolve().parents[1] / "docs" / "intervals.md").read_text()
    draw, median = distributions()["normal"]
    for n in (3, 5, 10, 30):
        rng = np.random.default_rng([SEED, 0, n])  # (the normal is the benchmark's first distribution)
        x = draw(rng, (REPS, n))
        hits = np.mean([(iv := median_interval(row))["low"] <= median <= iv["high"] for row in x])
        committed = next(ln for ln in text.splitlines() if ln.startswith(f"| normal | {n} |")).split("|")
        assert float(committed[5]) == round(float(hits), 3)
        assert float(committed[6]) == round(median_interval(x[0])["level"], 3)
        if n in (3, 10):  # the percentile bootstrap falls short of its 95 % by more than the MC error
            assert float(committed[3]) < 0.95 - 2 * math.sqrt(0.95 * 0.05 / REPS)


def test_the_docs_say_what_every_sampled_axis_of_the_benchmark_drives():
    import tomllib

    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "seeds.md").read_text()
    for path in sorted((root / "benchmarks" / "robustness").glob("*.toml")):
        if path.name.endswith(".calibrate.toml") or path.stem.endswith("-mc"):
            continue
        for axis in tomllib.loads(path.read_text())["sample"]["axes"]:
            assert f"| `{path.stem}` | `{axis}` |" in doc, (path.name, axis)


def test_a_sampled_sweep_killed_and_resumed_is_the_same_bytes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "s.toml"
    path.write_text(f'scenario = "{SCENARIO}"\nplants = ["nominal"]\nduration = 3.0\ntracking = false\n'
                    '[sample]\nn = 8\nseed = 4\nseeds_from = 50\n[sample.axes]\n'
                    '"faults.0.scale" = { uniform = [0.3, 1.5], signed = true }\n'
                    '"faults.0.shift" = { uniform = [0.0, 0.4] }\n'
                    '"initial_state.position" = { normal = [0.0, 0.001] }\n')
    run_sweep(path, tmp_path / "whole", executor="serial", progress=False)
    proc = subprocess.Popen([sys.executable, "-m", "mjfault.cli", "sweep", str(path), "--out", str(tmp_path / "killed"),
                             "--executor", "serial"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    cells = tmp_path / "killed" / "cells"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not (cells.is_dir() and any(cells.glob("*.json"))):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 1 <= len(list(cells.glob("*.json"))) < 8
    run_sweep(path, tmp_path / "killed", executor="serial", progress=False)
    assert _csv(tmp_path / "killed") == _csv(tmp_path / "whole")


def test_the_delay_aware_roc_keeps_every_delay_of_the_table():
    """The report's P(detected within D) for each D of DETECTION_DELAYS, from the table's own
    columns: a delay's decimal point is no separator (0.05 and 0.5 were once read as '05' and
    '5', columns that do not exist, and 0.1 and 1 as one)."""
    from mjfault.metrics import DETECTION_DELAYS, level_key
    from mjfault.report import matched
    from mjfault.sweep import read_table

    table = Path(__file__).resolve().parents[1] / "docs" / "robustness" / "uav" / "results.parquet"
    rows = read_table(table).to_pylist()
    entry = matched(rows)[0]
    assert list(entry["within"]) == [level_key(d) for d in DETECTION_DELAYS]
    members = [r for r in rows if r["status"] == "ok" and all(r[f"set.{k}"] == v for k, v in entry["set"].items())]
    base = f"matched.{entry['rule']}.{entry['level']}.{entry['name']}"
    episodes = sum(int(r[f"{base}.episodes"] or 0) for r in members)
    assert members and episodes
    for d, value in entry["within"].items():
        assert value == sum(int(r[f"{base}.detected_within.{d}"] or 0) for r in members) / episodes
    assert list(entry["within"].values()) == sorted(entry["within"].values())
