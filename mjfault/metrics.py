"""Fault-estimation and fault-detection metrics, computed from plain arrays.

Everything here is numpy on the arrays of a :class:`~mjfault.sim.result.SimResult`
(or the same arrays read back from a recording), so that ``mjfault inspect`` can
recompute the metrics of a run from its ``.rrd`` alone.

Configuration: the scenario's ``[metrics]`` table
-------------------------------------------------
``window = [t0, t1]``
    Evaluation window in seconds, both ends included (a sample at time t is in the
    window when ``t0 <= t <= t1``). Default: the whole run, ``[t[0], t[-1]]``. A run
    that stopped early is evaluated on the samples it has.
``band = 0.1``
    Convergence band, as a fraction of the *band reference* of the true fault
    (below). Must be > 0.
``fault_windows = {fa = [t0, t1]}``
    Per-fault override of ``window`` for the estimate metrics (section ``faults``)
    of every estimate of fault ``fa``. Detection metrics always use ``window``.
``disturbance_windows = {d = [t0, t1]}``
    Per-disturbance override of ``window`` for the disturbance estimates
    (section ``disturbances``): every estimate ``"<observer>/<d>"`` whose
    disturbance ``d`` has a recorded true signal gets the same figures as a
    fault estimate (rmse, nrmse, peak, convergence); estimates of a
    disturbance without a true signal are left out.
``output_windows = {yaw_rate = [[t0, t1], ...]}``
    Where the estimates of plant outputs (section ``outputs``, observers with
    ``output_estimates``) are scored against the clean outputs: one window
    or a list of windows (e.g. seed 002's "after the transient that follows
    each fault onset"). Default: ``window``. Reported: ``rmse`` and
    ``max_abs_error`` over the union of the windows.
``detection = [{residual = "sto/fa", fault = "fa", threshold = 0.3}, ...]``
    One entry per evaluated residual: the residual key (``"<observer>/<name>"``,
    also the key of its alarm), the true fault it is meant to detect and the
    threshold that produced its alarm (reported, not re-applied: the alarm logic
    may add hysteresis).

Unknown keys anywhere are a :class:`~mjfault.errors.ConfigError`; ``CONFIG_KEYS``
and ``DETECTION_KEYS`` list what is allowed.

Fault estimates (section ``faults``)
------------------------------------
For an estimate key ``"<observer>/<fault>"`` the true signal is
``faults_true[<fault>]``; when the scenario has no fault of that name (a healthy
run) the true signal is 0. Over the window, with e = fhat - f on the samples
where fhat is finite (``nan_samples`` counts the others):

* ``rmse`` = sqrt(mean(e^2)); ``peak_abs_error`` = max |e|.
* ``nrmse`` = rmse / reference, the reference being the *range* of the true
  fault over the window (max f - min f), or, when that range is 0 (a step
  fault evaluated inside its episode, as seed 003's issue asks over [12 s,
  end]), max |f| over the window; ``nrmse_reference`` says which ("range" |
  "max_abs"). ``None`` when both are 0 (an absent fault: no scale exists).
* ``band_abs`` = band * reference, where the reference is the range of f over
  the window, or, when that range is 0, max |f| over the window (so that a
  constant step fault, evaluated on a window inside its episode, still has a
  band); ``None`` when both are 0.
* ``convergence_time_s``: with k* the first window sample such that |e| <= band_abs
  at k* and at every later window sample (a non-finite estimate counts as
  outside), ``t[k*] - t0``. ``None`` when the last window sample is outside the
  band, or band_abs is ``None``.

Detection (section ``detection``)
---------------------------------
An *episode* of fault f is a maximal run of consecutive samples with
``faults_active[f]`` true, found over the whole run; it belongs to the window
when its first sample lies in the window. For each configured residual:

* ``episodes``: number of episodes of its fault in the window (0 when the
  scenario has no fault of that name).
* ``alarm_at_onset_episodes``: episodes whose alarm was already on at the sample
  before their first one and still is at it: the alarm was raised before there was a
  fault, so it is not a detection (and no zero delay); such an episode is neither
  detected nor missed.
* Any other episode is *detected* when the alarm is true at some sample from its first
  to its last sample, both included; ``detection_delay_s`` is the mean, over the
  detected episodes, of (time of the first such alarm sample - time of the
  episode's first sample) (an alarm that rises at the episode's first sample gives 0).
  ``None`` when no episode was detected.
* ``missed_episodes``: the other episodes in the window (an alarm raised only after the
  episode ended counts as missed).
* ``auc``: the probability that the residual on a sample of the fault's episodes (first
  to last sample, both included) exceeds it on a fault-free sample, ties half (``None``
  without both kinds of samples).
* A sample is *fault-free* when none of the faults that the configured
  residuals are meant to detect (their ``fault`` keys) is active at it; faults
  no residual targets (measurement noise, a parameter change under study) do
  not make a sample faulty.
  ``false_alarm_rate`` = (fault-free window samples with the alarm on) /
  ``fault_free_samples`` (fault-free window samples); ``None`` when there are
  no fault-free samples.

With a healthy twin (``twin=``, the same run with the faults disabled: its seed, mismatch,
manoeuvre and noise draws; :func:`mjfault.faults.injector.healthy_twin`) the false alarms come
from the twin: ``false_alarm_rate`` is the fraction of the twin's window samples in alarm
(sample-wise), ``fault_free_samples`` their count, ``twin_alarmed`` whether the twin raised any
alarm in the window (run-wise), and ``auc`` takes its negatives from the twin's window samples;
``false_alarm_source`` says ``"twin"`` (else ``"within"``) and the within-run figures stay as
``within_false_alarm_rate``, ``within_fault_free_samples`` and ``within_auc``. A fault run's own
fault-free samples include the transients after each fault, which are not fault-free.

Residual statistics (section ``residual_stats``)
------------------------------------------------
Per configured residual, over the run's fault-free window samples (a healthy run: all of them):
``samples``, ``max`` (the run-wise calibration statistic) and ``quantiles``: for each level
alpha of ``CALIBRATION_LEVELS`` the smallest sample value q with at most alpha of the samples
above it (the ceil((1 - alpha) n)-th smallest: the threshold that gives this run a sample-wise
false-alarm rate of at most alpha). :mod:`mjfault.calibration` builds thresholds from them.

Matched false-alarm rates (section ``matched``)
-----------------------------------------------
With calibrated thresholds (``calibration=``: rule -> level -> residual -> threshold, this
plant kind's; :mod:`mjfault.calibration`), per rule, level and residual the detection figures
at that threshold: ``episodes``, ``detected_episodes``, ``missed_episodes``,
``alarm_at_onset_episodes``, ``detection_delay_s`` (mean over detected episodes),
``detected_within.<D>`` (episodes detected within D seconds of onset, for D of
``DETECTION_DELAYS``) and, from the twin (else the run's own fault-free samples),
``false_alarm_rate`` and ``alarmed`` (any alarm in the window: run-wise).

States (section ``states``)
---------------------------
When the true state and state estimates are given: per observer, per state name,
the RMSE of xhat - x over ``window`` on the samples where the estimate is finite
(``None`` if none is).

The result holds only ``int``, ``float``, ``str``, lists and ``None``: never NaN,
so it can be written with ``json.dump(..., allow_nan=False)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mjfault.errors import ConfigError
from mjfault.metrics_config import validate_config


def _opt(x: float) -> float | None:
    """A finite float, or None (JSON has no NaN)."""
    x = float(x)
    return x if math.isfinite(x) else None


def tracking_table(t: np.ndarray, reference: np.ndarray, tracked: dict[str, np.ndarray],
                   periods, baseline: str) -> dict:
    """Seed 000 section 5.3 / Table 2: per period the maximum tracking error
    ``max |y_r - y|`` of each mode (eq. 85, with the error's norm at each
    sample) and the performance index of eq. (86),
    ``eta = (1 - max_err_mode / max_err_baseline) * 100 %``.

    ``tracked`` maps a mode to its true tracked state over ``t``.
    """
    max_error: dict[str, list] = {}
    for mode, y in tracked.items():
        err = np.abs(np.asarray(reference, float) - np.asarray(y, float))
        row = []
        for t0, t1 in periods:
            w = (t >= t0) & (t <= t1) & np.isfinite(err)
            row.append(_opt(err[w].max()) if w.any() else None)
        max_error[mode] = row
    eta: dict[str, list] = {}
    base = max_error[baseline]
    for mode, row in max_error.items():
        if mode == baseline:
            continue
        eta[mode] = [None if (b is None or m is None or b == 0.0) else _opt((1.0 - m / b) * 100.0)
                     for m, b in zip(row, base)]
    return {"periods": [list(p) for p in periods], "baseline": baseline,
            "max_error": max_error, "eta_percent": eta}


def _check_series(name: str, arr: Any, n: int) -> np.ndarray:
    a = np.asarray(arr)
    if a.shape != (n,):
        raise ConfigError(
            f"metrics: signal {name!r} has shape {a.shape}; expected ({n},) like t"
        )
    return a


def _episodes(active: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of True as (first index, last index), both included."""
    a = np.concatenate(([False], active.astype(bool), [False]))
    d = np.diff(a.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def _estimate_metrics(t, t0, t1, true, est, band):
    """One estimate against its true signal over ``[t0, t1]`` (rmse, nrmse, peak error,
    convergence into the band), shared by fault and disturbance estimates so that both
    are scored by the same definitions."""
    in_w = (t >= t0) & (t <= t1)
    f = true[in_w]
    fh = est[in_w]
    tw = t[in_w]
    out: dict[str, Any] = {"samples": int(in_w.sum())}
    out["nan_samples"] = int((~np.isfinite(fh)).sum())
    err = fh - f
    finite = np.isfinite(err)
    if finite.any():
        e = err[finite]
        rmse = float(np.sqrt(np.mean(e * e)))
        peak = float(np.max(np.abs(e)))
    else:
        rmse = peak = None
    rng = float(np.max(f) - np.min(f)) if f.size else 0.0
    ref = rng if rng > 0.0 else (float(np.max(np.abs(f))) if f.size else 0.0)
    band_abs = band * ref if ref > 0.0 else None
    conv = None
    if band_abs is not None and tw.size:
        # NaN compares False, so a missing estimate is outside the band.
        inside = np.abs(err) <= band_abs
        if inside[-1]:
            outside = np.flatnonzero(~inside)
            k = 0 if outside.size == 0 else int(outside[-1]) + 1
            conv = float(tw[k] - t0)
    out.update(
        rmse=_opt(rmse) if rmse is not None else None,
        nrmse=_opt(rmse / ref) if (rmse is not None and ref > 0.0) else None,
        nrmse_reference=("range" if rng > 0.0 else "max_abs") if ref > 0.0 else None,
        peak_abs_error=_opt(peak) if peak is not None else None,
        true_range=_opt(rng),
        band_abs=_opt(band_abs) if band_abs is not None else None,
        convergence_time_s=conv,
    )
    return out


def _window(t: np.ndarray, config: Mapping[str, Any]) -> tuple[float, float]:
    """The evaluation window: the configured one, else the whole run (``[0, 0]`` for
    a run with no samples, which has no first or last time to take)."""
    if "window" in config:
        t0, t1 = config["window"]
        return t0, t1
    return (float(t[0]), float(t[-1])) if t.shape[0] else (0.0, 0.0)


def _fault_estimates(t, faults_est, faults_true, fault_windows, window, band) -> dict:
    """Section ``faults``: each ``"<observer>/<fault>"`` estimate scored against its true
    fault over that fault's window; a fault the scenario does not inject is scored
    against 0, so that a healthy run still shows how far an estimate drifts."""
    n = t.shape[0]
    out: dict[str, Any] = {}
    zero = np.zeros(n)
    for key, est in faults_est.items():
        est = _check_series(f"faults_est/{key}", est, n).astype(float)
        observer, sep, fault = key.partition("/")
        if not sep or not observer or not fault:
            raise ConfigError(
                f"metrics: fault estimate key {key!r} is not of the form '<observer>/<fault>'"
            )
        w0, w1 = fault_windows.get(fault, window)
        true = faults_true.get(fault, zero)
        m = _estimate_metrics(t, w0, w1, true, est, band)
        m["true_fault"] = fault if fault in faults_true else None
        m["window"] = [w0, w1]
        out[key] = m
    return out


def _disturbance_estimates(t, disturbances_est, disturbances_true, dist_windows, window,
                           band) -> dict:
    """Section ``disturbances``: the fault-estimate figures for each disturbance estimate
    whose disturbance has a recorded true signal. The others are left out rather than
    scored against 0: with no true signal there is no error to measure."""
    n = t.shape[0]
    out: dict[str, Any] = {}
    dist_true = disturbances_true or {}
    for key, est in (disturbances_est or {}).items():
        name = key.partition("/")[2]
        if name not in dist_true:
            continue
        true = _check_series(f"disturbances_true/{name}", dist_true[name], n).astype(float)
        est = _check_series(f"disturbances_est/{key}", est, n).astype(float)
        w0, w1 = dist_windows.get(name, window)
        m = _estimate_metrics(t, w0, w1, true, est, band)
        m["window"] = [w0, w1]
        out[key] = m
    return out


def _output_estimates(t, outputs_est, y_clean, output_names, output_windows, window) -> dict:
    """Section ``outputs``: RMSE and peak error of each plant-output estimate against the
    clean output (before sensor faults and noise), over the union of its windows: a list
    of windows lets a paper's "after the transient that follows each fault onset" (seed
    002) be scored as written."""
    n = t.shape[0]
    out: dict[str, Any] = {}
    if not outputs_est:
        return out
    t0, t1 = window
    names = tuple(output_names)
    y = np.asarray(y_clean, dtype=float)
    if y.ndim != 2 or y.shape != (n, len(names)):
        raise ConfigError(f"metrics: y_clean has shape {y.shape}; expected ({n}, {len(names)}) "
                          f"for output_names {names}")
    for key, est in outputs_est.items():
        name = key.partition("/")[2]
        if name not in names:
            raise ConfigError(f"metrics: output estimate {key!r}: the plant has no output {name!r}")
        est = _check_series(f"outputs_est/{key}", est, n).astype(float)
        windows = output_windows.get(name, [[t0, t1]])
        mask = np.zeros(n, dtype=bool)
        for w0, w1 in windows:
            mask |= (t >= w0) & (t <= w1)
        e = (est - y[:, names.index(name)])[mask]
        e = e[np.isfinite(e)]
        out[key] = {
            "windows": [list(w) for w in windows], "samples": int(e.size),
            "rmse": _opt(np.sqrt(np.mean(e * e))) if e.size else None,
            "max_abs_error": _opt(np.abs(e).max()) if e.size else None,
        }
    return out


def _fault_free(in_window, faults_active, det_cfg) -> np.ndarray:
    """Window samples at which no *targeted* fault is active: the denominator of the
    false-alarm rate. Only the faults some residual is meant to detect count, because
    measurement noise is injected as a sensor fault too and is always on."""
    targeted = [faults_active[e["fault"]] for e in det_cfg if e["fault"] in faults_active]
    if targeted:
        any_active = np.logical_or.reduce(targeted)
    else:
        any_active = np.zeros(in_window.shape[0], dtype=bool)
    return in_window & ~any_active


def _checked_alarm(where, res_key, residuals, alarms, n) -> np.ndarray:
    """The alarm of a configured residual, after checking that the run has both the
    residual and its alarm: a typo in ``detection`` must fail, not score as never raised."""
    if res_key not in residuals:
        raise ConfigError(
            f"metrics: {where}.residual = {res_key!r} is not a residual of this run; "
            f"available: {sorted(residuals)}"
        )
    if res_key not in alarms:
        raise ConfigError(
            f"metrics: {where}.residual = {res_key!r} has no alarm signal; "
            f"alarms available: {sorted(alarms)}"
        )
    alarm = _check_series(f"alarms/{res_key}", alarms[res_key], n).astype(bool)
    _check_series(f"residuals/{res_key}", residuals[res_key], n)
    return alarm


def _alarm_at_onset(alarm, s: int) -> bool:
    """The alarm was already on before the episode began and still is at its first sample: it
    did not detect the fault (it was raised before there was one)."""
    return s > 0 and bool(alarm[s - 1]) and bool(alarm[s])


def _detection_delays(t, alarm, episodes) -> list[float]:
    """Per detected episode, the time from its first sample to the first alarm sample
    inside it; an episode the alarm never hits while active contributes nothing (missed), nor
    does one whose alarm was on already before it began (:func:`_alarm_at_onset`)."""
    delays = []
    for s, e in episodes:
        if _alarm_at_onset(alarm, s):
            continue
        hits = np.flatnonzero(alarm[s:e + 1])
        if hits.size:
            delays.append(float(t[s + int(hits[0])] - t[s]))
    return delays


def _episode_outcomes(t, alarm, episodes) -> tuple[dict, list[float]]:
    """The counts of ``episodes`` an ``alarm`` detected, missed or was on at already, their mean
    delay (section ``detection``, and ``matched`` at each calibrated threshold), and the
    delays themselves."""
    delays = _detection_delays(t, alarm, episodes)
    at_onset = sum(1 for s, _ in episodes if _alarm_at_onset(alarm, s))
    return {"episodes": len(episodes), "detected_episodes": len(delays),
            "missed_episodes": len(episodes) - len(delays) - at_onset, "alarm_at_onset_episodes": at_onset,
            "detection_delay_s": float(np.mean(delays)) if delays else None}, delays


def _detected_within(delays: list[float]) -> dict:
    """Per D of ``DETECTION_DELAYS``, the episodes detected within D of their onset."""
    return {level_key(d): sum(1 for x in delays if x <= d + 1e-12) for d in DETECTION_DELAYS}


def _fault_episodes(t, window, faults_active, fault) -> list[tuple[int, int]]:
    """The episodes of ``fault`` that belong to the window: by their onset, so that one
    straddling t0 or t1 is counted once, whole, or not at all."""
    t0, t1 = window
    if fault not in faults_active:
        return []
    return [(s, e) for s, e in _episodes(faults_active[fault]) if t0 <= t[s] <= t1]


def _detection(t, window, faults_active, residuals, alarms, det_cfg, fault_free, twin=None) -> dict:
    """Section ``detection``: per configured residual, its fault's episodes in the window,
    how many its alarm caught and how fast, and its alarm rate on fault-free samples (the
    twin's where there is one, module docstring)."""
    n = t.shape[0]
    n_free = int(fault_free.sum())
    out: dict[str, Any] = {}
    for i, entry in enumerate(det_cfg):
        res_key, fault, thr = entry["residual"], entry["fault"], entry["threshold"]
        alarm = _checked_alarm(f"detection[{i}]", res_key, residuals, alarms, n)
        eps = _fault_episodes(t, window, faults_active, fault)
        outcomes, _ = _episode_outcomes(t, alarm, eps)
        residual = np.asarray(residuals[res_key], float)
        within = {"fault_free_samples": n_free,
                  "false_alarms": int((alarm & fault_free).sum()),
                  "false_alarm_rate": (float((alarm & fault_free).sum()) / n_free) if n_free else None,
                  # threshold-free: how well the residual separates the episodes from fault-free time
                  "auc": auc(residual[_episode_samples(n, eps)], residual[fault_free])}
        entry_out = {"fault": fault, "threshold": float(thr), **outcomes}
        if twin is None:
            entry_out.update(within, false_alarm_source="within")
        else:
            free, twin_residual, twin_alarm = twin["window"], twin["residuals"][res_key], twin["alarms"][res_key]
            n_twin = int(free.sum())
            entry_out.update({
                "fault_free_samples": n_twin,
                "false_alarms": int((twin_alarm & free).sum()),
                "false_alarm_rate": float((twin_alarm & free).sum()) / n_twin if n_twin else None,
                "twin_alarmed": bool((twin_alarm & free).any()),
                "auc": auc(residual[_episode_samples(n, eps)], twin_residual[free]),
                "false_alarm_source": "twin",
                **{f"within_{k}": v for k, v in within.items() if k != "false_alarms"},
            })
        out[res_key] = entry_out
    return out


# the sample-wise levels at which residual_stats keeps each run's quantile (calibration)
CALIBRATION_LEVELS = (0.001, 0.005, 0.01, 0.02, 0.05, 0.1)
# detected within D seconds of onset, at a matched false-alarm rate (section ``matched``)
DETECTION_DELAYS = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)


def level_key(level: float) -> str:
    """A level as a column's name part (0.01 -> "0.01")."""
    return format(level, "g")


def run_quantile(values: np.ndarray, alpha: float) -> float | None:
    """The smallest of ``values`` with at most ``alpha`` of them above it (the
    ceil((1 - alpha) n)-th smallest), or None without values."""
    values = np.sort(values[np.isfinite(values)])
    n = values.shape[0]
    if n == 0:
        return None
    k = max(1, math.ceil((1.0 - alpha) * n - 1e-9))
    return float(values[k - 1])


def _residual_stats(t, residuals, det_cfg, fault_free) -> dict:
    """Section ``residual_stats`` (module docstring)."""
    out: dict[str, Any] = {}
    for entry in det_cfg:
        key = entry["residual"]
        if key in out or key not in residuals:
            continue
        values = np.asarray(residuals[key], float)[fault_free]
        values = values[np.isfinite(values)]
        out[key] = {"samples": int(values.size), "max": _opt(values.max()) if values.size else None,
                    "quantiles": {level_key(a): run_quantile(values, a) for a in CALIBRATION_LEVELS}}
    return out


def _matched(t, window, faults_active, residuals, det_cfg, fault_free, calibration, twin) -> dict:
    """Section ``matched`` (module docstring): the detection figures at calibrated thresholds."""
    out: dict[str, Any] = {}
    for rule, levels in calibration.items():
        for level, thresholds in levels.items():
            block = out.setdefault(rule, {}).setdefault(level, {})
            for entry in det_cfg:
                key, fault = entry["residual"], entry["fault"]
                if key not in thresholds or key not in residuals:
                    continue
                tau = float(thresholds[key])
                residual = np.asarray(residuals[key], float)
                alarm = residual > tau
                outcomes, delays = _episode_outcomes(t, alarm, _fault_episodes(t, window, faults_active, fault))
                if twin is not None:
                    free = twin["window"]
                    negatives = twin["residuals"][key][free] > tau  # (float arrays: _twin_arrays)
                else:
                    negatives = alarm[fault_free]
                block[key] = {
                    "threshold": tau, **outcomes, "detected_within": _detected_within(delays),
                    "false_alarm_rate": float(negatives.mean()) if negatives.size else None,
                    "alarmed": bool(negatives.any()) if negatives.size else None,
                }
    return out


# false-alarm rates at which a residual's ROC is tabulated: its thresholds are the fault-free
# residual's quantiles at 1 - FAR (0: its largest value, so no false alarm at all)
ROC_FAR_LEVELS = (0.0, 0.001, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5)


def _episode_samples(n: int, episodes) -> np.ndarray:
    """The samples of the episodes, each (first, last) with both ends included."""
    mask = np.zeros(n, dtype=bool)
    for s, e in episodes:
        mask[s:e + 1] = True
    return mask


def auc(positive: np.ndarray, negative: np.ndarray) -> float | None:
    """Area under the sample-wise ROC: P(residual with the fault > residual without it), ties
    counted half (the Mann-Whitney statistic, exact, no threshold chosen)."""
    positive, negative = positive[np.isfinite(positive)], negative[np.isfinite(negative)]
    if positive.size == 0 or negative.size == 0:
        return None
    # pairs won plus half the pairs tied, counted on the sorted negatives (exact integers; the
    # rank-sum form needs scipy.stats, whose import costs half a second of every run)
    negative = np.sort(negative)
    below = np.searchsorted(negative, positive, side="left")
    tied = np.searchsorted(negative, positive, side="right") - below
    u = (2 * int(below.sum()) + int(tied.sum())) / 2.0
    return float(u / (positive.size * negative.size))


def roc_curve(t, residual, episodes, fault_free, far_levels=ROC_FAR_LEVELS) -> dict:
    """A residual judged at every threshold, not one: for each false-alarm level, the threshold
    that gives it on the fault-free samples, the sample-wise detection probability over the
    fault's episodes, the episodes detected, their mean delay and the delay-aware ROC's points
    (the fraction of episodes detected within each D of ``DETECTION_DELAYS``); and the AUC."""
    residual = np.asarray(residual, dtype=float)
    positive = _episode_samples(residual.shape[0], episodes)
    free = residual[fault_free & np.isfinite(residual)]
    rows = []
    for level in far_levels:
        if free.size == 0:
            break
        threshold = float(np.max(free)) if level == 0.0 else float(np.quantile(free, 1.0 - level))
        alarm = residual > threshold
        delays = _detection_delays(t, alarm, episodes)
        rows.append({
            "far_target": level, "threshold": threshold,
            "false_alarm_rate": float(alarm[fault_free].mean()) if fault_free.any() else None,
            "detection_probability": float(alarm[positive].mean()) if positive.any() else None,
            "detected_episodes": len(delays), "episodes": len(episodes),
            "detection_delay_s": float(np.mean(delays)) if delays else None,
            "detected_within": {d: (count / len(episodes) if episodes else None)
                                for d, count in _detected_within(delays).items()},
        })
    return {"auc": auc(residual[positive], residual[fault_free]), "points": rows}


def _state_rmse(in_window, state, state_est, state_names) -> dict:
    """Section ``states``: per observer and state, the RMSE of its state estimate over
    the window, on the finite samples, so that observers of one plant compare state by state."""
    out: dict[str, Any] = {}
    if state is None or not state_est:
        return out
    n = in_window.shape[0]
    x = np.asarray(state, dtype=float)
    names = tuple(state_names)
    if x.ndim != 2 or x.shape[0] != n or x.shape[1] != len(names):
        raise ConfigError(
            f"metrics: state has shape {x.shape}; expected ({n}, {len(names)}) "
            f"for state_names {names}"
        )
    xw = x[in_window]
    for obs, xh in state_est.items():
        xh = np.asarray(xh, dtype=float)
        if xh.shape != x.shape:
            raise ConfigError(
                f"metrics: state_est[{obs!r}] has shape {xh.shape}; expected {x.shape}"
            )
        e = xh[in_window] - xw
        per = {}
        for j, name in enumerate(names):
            ej = e[:, j][np.isfinite(e[:, j])]
            per[name] = _opt(np.sqrt(np.mean(ej * ej))) if ej.size else None
        out[obs] = per
    return out


def compute_metrics(
    t,
    faults_true: Mapping[str, np.ndarray],
    faults_active: Mapping[str, np.ndarray],
    faults_est: Mapping[str, np.ndarray],
    residuals: Mapping[str, np.ndarray],
    alarms: Mapping[str, np.ndarray],
    config: Mapping[str, Any],
    *,
    state=None,
    state_est: Mapping[str, np.ndarray] | None = None,
    state_names: Sequence[str] = (),
    disturbances_true: Mapping[str, np.ndarray] | None = None,
    disturbances_est: Mapping[str, np.ndarray] | None = None,
    outputs_est: Mapping[str, np.ndarray] | None = None,
    y_clean=None,
    output_names: Sequence[str] = (),
    twin: Mapping[str, Any] | None = None,
    calibration: Mapping[str, Any] | None = None,
) -> dict:
    """Metrics of one run; definitions in the module docstring. ``twin``: the healthy twin's
    ``t``, ``residuals`` and ``alarms`` (its false alarms are the run's); ``calibration``: rule ->
    level -> residual -> threshold (the section ``matched``).

    Returns ``{"window": [t0, t1], "samples": int, "faults": {...},
    "disturbances": {...}, "outputs": {...}, "detection": {...}, "states": {...}}``.
    Raises ConfigError for a malformed ``config`` (naming the key and value) or arrays
    of the wrong shape; the sections are checked in that order, so the first problem
    reported does not depend on what else is wrong.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ConfigError(f"metrics: t has shape {t.shape}; expected (n,)")
    n = t.shape[0]
    config = validate_config(config)
    window = _window(t, config)
    t0, t1 = window
    band = config["band"]
    faults_true = {k: _check_series(f"faults_true/{k}", v, n).astype(float)
                   for k, v in faults_true.items()}
    faults_active = {k: _check_series(f"faults_active/{k}", v, n).astype(bool)
                     for k, v in faults_active.items()}
    in_window = (t >= t0) & (t <= t1)

    fault_windows = {k: tuple(v) for k, v in config["fault_windows"].items()}
    faults_out = _fault_estimates(t, faults_est, faults_true, fault_windows, window, band)
    dist_windows = {k: tuple(v) for k, v in config["disturbance_windows"].items()}
    dist_out = _disturbance_estimates(t, disturbances_est, disturbances_true, dist_windows,
                                      window, band)
    outputs_out = _output_estimates(t, outputs_est, y_clean, output_names,
                                    config["output_windows"], window)
    det_cfg = config["detection"]
    fault_free = _fault_free(in_window, faults_active, det_cfg)
    twin_arrays = None if twin is None else _twin_arrays(twin, window, det_cfg)
    det_out = _detection(t, window, faults_active, residuals, alarms, det_cfg, fault_free, twin_arrays)
    states_out = _state_rmse(in_window, state, state_est, state_names)
    out = {
        "window": [t0, t1],
        "samples": int(in_window.sum()),
        "faults": faults_out,
        "disturbances": dist_out,
        "outputs": outputs_out,
        "detection": det_out,
        "states": states_out,
        "residual_stats": _residual_stats(t, residuals, det_cfg, fault_free),
    }
    if calibration:
        out["matched"] = _matched(t, window, faults_active, residuals, det_cfg, fault_free, calibration,
                                  twin_arrays)
    return out


def _twin_arrays(twin: Mapping[str, Any], window, det_cfg) -> dict:
    """A twin's window mask and the configured residuals' values and alarms, checked."""
    t = np.asarray(twin["t"], dtype=float)
    n = t.shape[0]
    t0, t1 = window
    out = {"window": (t >= t0) & (t <= t1), "residuals": {}, "alarms": {}}
    for i, entry in enumerate(det_cfg):
        key = entry["residual"]
        alarm = _checked_alarm(f"twin detection[{i}]", key, twin["residuals"], twin["alarms"], n)
        out["alarms"][key] = alarm
        out["residuals"][key] = np.asarray(twin["residuals"][key], dtype=float)
    return out


def roc_for(result, metrics_config=None) -> dict:
    """Per configured detection residual of a run (a SimResult or a recording's), its
    :func:`roc_curve` over the metrics window."""
    config = validate_config(result.metrics_config if metrics_config is None else metrics_config)
    t = np.asarray(result.t, dtype=float)
    t0, t1 = _window(t, config)
    in_window = (t >= t0) & (t <= t1)
    active = {k: np.asarray(v, dtype=bool) for k, v in result.faults_active.items()}
    free = _fault_free(in_window, active, config["detection"])
    out = {}
    for entry in config["detection"]:
        key, fault = entry["residual"], entry["fault"]
        if key not in result.residuals:
            raise ConfigError(f"metrics.detection: residual {key!r} is not in the run; "
                              f"it has: {', '.join(result.residuals) or 'none'}")
        eps = [(s, e) for s, e in _episodes(active[fault]) if t0 <= t[s] <= t1] if fault in active else []
        out[key] = {"fault": fault, **roc_curve(t, result.residuals[key], eps, free)}
    return out


def metrics_for(result, twin=None, calibration=None) -> dict:
    """:func:`compute_metrics` on a SimResult, with its scenario's ``[metrics]`` table; ``twin``:
    its healthy twin's SimResult; ``calibration``: rule -> level -> residual -> threshold."""
    return compute_metrics(
        result.t, result.faults_true, result.faults_active, result.faults_est,
        result.residuals, result.alarms, result.metrics_config,
        state=result.state, state_est=result.state_est, state_names=result.state_names,
        disturbances_true=result.disturbances_true, disturbances_est=result.disturbances_est,
        outputs_est=result.outputs_est, y_clean=result.y_clean, output_names=result.output_names,
        twin=None if twin is None else {"t": twin.t, "residuals": twin.residuals, "alarms": twin.alarms},
        calibration=calibration,
    )
