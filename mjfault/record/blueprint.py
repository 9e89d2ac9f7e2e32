"""The default blueprint of a run's recording: its tabs and views."""

from __future__ import annotations

import math

import rerun.blueprint as rrb

from mjfault.errors import ConfigError

from .layout import (META_ENTITY, SIM_TIME, STATUS_ENTITY, Channel, envelope_bound, envelope_path, path_of,
                     stopped_channel_path, threshold_path, thresholds_of)


def make_blueprint(channels: list[Channel], meta: dict, active_tab: str | None = None) -> rrb.Blueprint:
    by_group: dict[str, list[Channel]] = {}
    for ch in channels:
        by_group.setdefault(ch.group, []).append(ch)
    units = meta.get("units", {})
    kinds = meta.get("fault_kinds", {})
    noise = {name for name, kind in kinds.items() if kind.endswith(" noise")}

    def unit(group, name):
        u = units.get(group, {}).get(name, "")
        return f" [{u}]" if u else ""

    def paths(group, pred):
        return [c.path for c in by_group.get(group, []) if pred(c)]

    def name_of(c):
        return c.key.partition("/")[2] if c.group in ("faults_est", "disturbances_est") else c.key

    def pair_view(true_group, est_group, nm, unit_group):
        return rrb.TimeSeriesView(
            name=f"{nm}{unit(unit_group, nm)}", origin="/",
            contents=paths(true_group, lambda c: c.key == nm) + paths(est_group, lambda c: name_of(c) == nm))

    def pair_names(true_group, est_group):
        return [nm for nm in dict.fromkeys([c.key for c in by_group.get(true_group, [])]
                                           + [name_of(c) for c in by_group.get(est_group, [])])
                if nm not in noise]

    thresholds = thresholds_of(meta)
    targets = {d["residual"]: d["fault"] for d in meta["metrics_config"].get("detection", [])}

    def residual_view(key):
        contents = [path_of("residuals", *key.split("/", 1))]
        if key in thresholds:
            contents.append(threshold_path(key))
        name = f"{key}{unit('estimate', key)}" + (" and threshold" if key in thresholds else "")
        return rrb.TimeSeriesView(name=name, origin="/",
                                  contents=contents)

    def alarm_view(key):
        contents = paths("alarms", lambda a: a.key == key)
        fault = targets.get(key)
        contents += paths("faults_active", lambda a: a.key == fault)
        return rrb.TimeSeriesView(name=f"{key}: alarm, {fault} episode (0/1)" if fault else f"{key}: alarm (0/1)",
                                  origin="/", contents=contents)

    tabs = []
    # a run that lost control or diverged opens on how it ended: the message, and the channel
    # that left the envelope against its bounds
    if meta.get("status", "ok") != "ok":
        views = [rrb.TextDocumentView(origin=STATUS_ENTITY, name=f"status: {meta['status'].replace('_', ' ')}")]
        stop_path = stopped_channel_path(meta)
        if stop_path is not None:
            group, name = (meta.get("stop") or {}).get("channel", " ").split(" ", 1)
            views.append(rrb.TimeSeriesView(
                name=f"{name}{unit(group, name)} and its envelope", origin="/",
                contents=[stop_path, *(envelope_path(group, name, side) for side, value in
                                       zip(("low", "high"), envelope_bound(meta, group, name) or ())
                                       if math.isfinite(value))]))
        tabs.append(rrb.Grid(*views, grid_columns=len(views), name="status"))
    # the summary next: per detected fault, its truth and estimates, the residual against its
    # threshold, the alarm against the fault's episodes
    summary = []
    for key, fault in targets.items():
        if key not in thresholds:
            continue
        summary += [pair_view("faults_true", "faults_est", fault, "fault"), residual_view(key), alarm_view(key)]
    if summary:
        tabs.append(rrb.Grid(*summary, grid_columns=3, name="summary"))
    fault_views = [pair_view("faults_true", "faults_est", nm, "fault")
                   for nm in pair_names("faults_true", "faults_est")]
    if fault_views:
        tabs.append(rrb.Grid(*fault_views, name="faults"))
    res_views = []
    for c in by_group.get("residuals", []):
        res_views.append(residual_view(c.key))
        if c.key in targets or paths("alarms", lambda a: a.key == c.key):
            res_views.append(alarm_view(c.key))
    if res_views:
        tabs.append(rrb.Grid(*res_views, grid_columns=2, name="residuals"))
    state_views = [
        rrb.TimeSeriesView(name=f"{nm}{unit('state', nm)}", origin="/",
                           contents=paths("state", lambda c: c.column == j)
                           + paths("state_est", lambda c: c.column == j))
        for j, nm in enumerate(meta["state_names"])
    ]
    if state_views:
        tabs.append(rrb.Grid(*state_views, name="states"))
    dist_views = [pair_view("disturbances_true", "disturbances_est", nm, "disturbance")
                  for nm in pair_names("disturbances_true", "disturbances_est")]
    if dist_views:
        tabs.append(rrb.Grid(*dist_views, name="disturbances"))
    for title, names_key, g1, g2, unit_group in (
        ("sensors", "output_names", "y_clean", "y_meas", "output"),
        ("control", "input_names", "u_cmd", "u_applied", "input"),
    ):
        views = [
            rrb.TimeSeriesView(name=f"{nm}{unit(unit_group, nm)}", origin="/",
                               contents=paths(g1, lambda c: c.column == j)
                               + paths(g2, lambda c: c.column == j))
            for j, nm in enumerate(meta[names_key])
        ]
        if views:
            if title == "sensors":  # measurement noise is the sensors' own, not a fault
                views += [rrb.TimeSeriesView(name=f"{nm} (sensor noise){unit('fault', nm)}", origin="/",
                                             contents=paths("faults_true", lambda c, nm=nm: c.key == nm))
                          for nm in sorted(noise) if paths("faults_true", lambda c, nm=nm: c.key == nm)]
            if title == "control":  # the controller's own signals (e.g. a sliding variable)
                views += [rrb.TimeSeriesView(name=c.key, origin="/", contents=[c.path])
                          for c in by_group.get("controller_signals", [])]
            tabs.append(rrb.Grid(*views, name=title))
    if not tabs:
        return rrb.Blueprint(rrb.TextDocumentView(origin=META_ENTITY, name="meta"))
    names = [t.name for t in tabs]
    if active_tab is not None and active_tab not in names:
        raise ConfigError(f"tab {active_tab!r}; this recording's tabs: {', '.join(names)}")
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=None if active_tab is None else names.index(active_tab)),
                         rrb.TimePanel(timeline=SIM_TIME))
