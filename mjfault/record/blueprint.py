"""The default blueprint of a recording: its tabs and views, for one run or an overlay of
several runs of one scenario (each under an entity prefix of its own)."""

from __future__ import annotations

import math

import rerun as rr
import rerun.blueprint as rrb

from mjfault.errors import ConfigError
from mjfault.style import (APPLIED, COMMANDED, MEASURED, THRESHOLD, TRUTH, colour_name, observer_colour,
                           observer_order)

from .layout import (META_ENTITY, SIM_TIME, STATUS_ENTITY, Channel, envelope_bound, envelope_path, path_of,
                     stopped_channel_path, threshold_path, thresholds_of)

# rerun draws a legend inside the plot, over the data: the series' names and colours go into
# the view's title instead
NO_LEGEND = rrb.PlotLegend(visible=False)
# a 0/1 lane: a fixed range a little wider than [0, 1], so a step sits clear of the frame
LANE_AXIS = rrb.ScalarAxis(range=(-0.15, 1.15), zoom_lock=True)
OVERLAY_ENTITY = "/overlay"  # an overlay's key: which run is drawn in which shade
OVERLAY_RUNS = "runs"  # an overlay's runs live under /runs/<label> (no label can take /overlay)


def make_blueprint(channels: list[Channel], meta: dict, active_tab: str | None = None,
                   runs: list[tuple[str, str, set[str]]] | None = None) -> rrb.Blueprint:
    """The tabs of a run's recording (``summary`` first: a row per detected fault with its
    truth and estimates, its residuals against their thresholds, and below them one 0/1 lane
    per alarm and one for the fault's episodes, so a detection, a false alarm and a miss
    look different). ``runs``: an overlay's runs as (entity prefix, label, the paths it has);
    each view then holds every run's series of its channel."""
    overlay = runs is not None
    runs = runs or [("", "", None)]
    by_group: dict[str, list[Channel]] = {}
    for ch in channels:
        by_group.setdefault(ch.group, []).append(ch)
    units = meta.get("units", {})
    kinds = meta.get("fault_kinds", {})
    noise = {name for name, kind in kinds.items() if kind.endswith(" noise")}
    observers = observer_order(meta["channels"])

    def unit(group, name):
        u = units.get(group, {}).get(name, "")
        return f" [{u}]" if u else ""

    def over(paths, among=None):  # every run's (or those ``among``'s) copy of the paths it has
        return [prefix + p for prefix, _, have in (among or runs) for p in paths if have is None or p in have]

    def paths(group, pred):
        return [c.path for c in by_group.get(group, []) if pred(c)]

    def name_of(c):
        return c.key.partition("/")[2] if c.group in ("faults_est", "disturbances_est") else c.key

    def last(c):  # a matrix column's channel name, from its path
        return c.path.rsplit("/", 1)[1]

    def named(nm):
        return path_of(nm)[1:]

    # the whole run with a margin each side: the last time tick ("+20s") is not cut off (an
    # overlay's meta carries its longest run's n)
    end = max(float(meta.get("n") or 0) - 1.0, 1.0) * float(meta.get("control_dt") or 1.0)
    time_axis = rrb.TimeAxis(view_range=rr.TimeRange(start=rr.TimeRangeBoundary.absolute(seconds=-0.02 * end),
                                                     end=rr.TimeRangeBoundary.absolute(seconds=1.05 * end)))

    def view(name, contents, **kw):
        return rrb.TimeSeriesView(name=name, origin="/", contents=over(contents), plot_legend=NO_LEGEND,
                                  axis_x=time_axis, **kw)

    def lane(name, contents):
        return rrb.TimeSeriesView(name=name, origin="/", contents=contents, axis_y=LANE_AXIS, axis_x=time_axis,
                                  plot_legend=NO_LEGEND)

    def key_of(parts):  # the title's legend: "true (black), smo (blue)"
        if not parts:
            return ""
        return ": " + ", ".join(f"{label} ({colour})" for label, colour in parts) + (
            "; each next run lighter" if overlay else "")

    def estimators(group, pred):
        found = list(dict.fromkeys(c.key.partition("/")[0] for c in by_group.get(group, []) if pred(c)))
        return [(o, colour_name(observer_colour(observers, o))) for o in found]

    def pair_view(true_group, est_group, nm, unit_group):
        truth = paths(true_group, lambda c: c.key == nm)
        parts = ([("true", colour_name(TRUTH))] if truth else []) + estimators(est_group, lambda c: name_of(c) == nm)
        return view(f"{nm}{unit(unit_group, nm)}{key_of(parts)}",
                    truth + paths(est_group, lambda c: name_of(c) == nm))

    def pair_names(true_group, est_group):
        return [nm for nm in dict.fromkeys([c.key for c in by_group.get(true_group, [])]
                                           + [name_of(c) for c in by_group.get(est_group, [])])
                if nm not in noise]

    thresholds = thresholds_of(meta)
    targets = {d["residual"]: d["fault"] for d in meta["metrics_config"].get("detection", [])}

    def residual_view(key):
        contents = [path_of("residuals", *key.split("/", 1))]
        parts = [(key, colour_name(observer_colour(observers, key.partition("/")[0])))]
        if key in thresholds:
            contents.append(threshold_path(key))
            parts.append(("threshold", colour_name(THRESHOLD)))
        return view(f"{key}{unit('estimate', key)}{key_of(parts)}", contents)

    def lanes(keys, fault):
        """One 0/1 lane per alarm (per run of an overlay), then the fault's episodes."""
        out = []
        for run in runs:
            tag = f", {run[1]}" if overlay else ""
            for key in keys:
                alarm = over(paths("alarms", lambda a: a.key == key), [run])
                if alarm:
                    out.append(lane(f"{key} alarm{tag} (0/1)", alarm))
            episode = over(paths("faults_active", lambda a: a.key == fault), [run]) if fault is not None else []
            if episode:
                out.append(lane(f"{fault} episodes{tag} (0/1)", episode))
        return out

    def stack(top, bottom):  # the residuals take at least half the height, the lanes the rest
        share = max(2.0, len(bottom) / max(len(top), 1))
        return rrb.Vertical(*top, *bottom, row_shares=[share] * len(top) + [1.0] * len(bottom))

    tabs = []
    # a run that lost control or diverged opens on how it ended: the message, and the channel
    # that left the envelope against its bounds (one run: an overlay's runs are opened alone)
    if not overlay and meta.get("status", "ok") != "ok":
        views = [rrb.TextDocumentView(origin=STATUS_ENTITY, name=f"status: {meta['status'].replace('_', ' ')}")]
        stop_path = stopped_channel_path(meta)
        if stop_path is not None:
            group, name = (meta.get("stop") or {}).get("channel", " ").split(" ", 1)
            views.append(view(
                f"{name}{unit(group, name)} and its envelope",
                [stop_path, *(envelope_path(group, name, side) for side, value in
                              zip(("low", "high"), envelope_bound(meta, group, name) or ()) if math.isfinite(value))]))
        tabs.append(rrb.Grid(*views, grid_columns=len(views), name="status"))
    # the summary: a row per detected fault
    faults = list(dict.fromkeys(fault for key, fault in targets.items() if key in thresholds))
    rows = []
    for fault in faults:
        keys = [key for key, f in targets.items() if f == fault and key in thresholds]
        fault_view, residual_views = pair_view("faults_true", "faults_est", fault, "fault"), [residual_view(k) for k in keys]
        if overlay:  # a lane per run and alarm: a column of their own, or they would be slivers
            rows.append(rrb.Horizontal(fault_view, rrb.Vertical(*residual_views), rrb.Vertical(*lanes(keys, fault))))
        else:
            rows.append(rrb.Horizontal(fault_view, stack(residual_views, lanes(keys, fault))))
    if rows:
        top = [rrb.TextDocumentView(origin=OVERLAY_ENTITY, name="runs")] if overlay else []
        tabs.append(rrb.Vertical(*top, *rows, row_shares=[0.3] * len(top) + [1.0] * len(rows), name="summary"))
    fault_views = [pair_view("faults_true", "faults_est", nm, "fault")
                   for nm in pair_names("faults_true", "faults_est")]
    if fault_views:
        tabs.append(rrb.Grid(*fault_views, name="faults"))
    res_views = []
    for c in by_group.get("residuals", []):
        res_views.append(residual_view(c.key))
        alarmed = lanes([c.key], targets.get(c.key))
        if alarmed:
            res_views.append(rrb.Vertical(*alarmed))
    if res_views:
        tabs.append(rrb.Grid(*res_views, grid_columns=2, name="residuals"))
    state_views = []
    for nm in meta["state_names"]:
        truth = paths("state", lambda c: last(c) == named(nm))
        parts = ([("true", colour_name(TRUTH))] if truth else []) + estimators("state_est", lambda c: last(c) == named(nm))
        state_views.append(view(f"{nm}{unit('state', nm)}{key_of(parts)}",
                                truth + paths("state_est", lambda c: last(c) == named(nm))))
    if state_views:
        tabs.append(rrb.Grid(*state_views, name="states"))
    dist_views = [pair_view("disturbances_true", "disturbances_est", nm, "disturbance")
                  for nm in pair_names("disturbances_true", "disturbances_est")]
    if dist_views:
        tabs.append(rrb.Grid(*dist_views, name="disturbances"))
    for title, names_key, g1, g2, unit_group, parts in (
        ("sensors", "output_names", "y_clean", "y_meas", "output",
         [("clean", colour_name(TRUTH)), ("measured", colour_name(MEASURED))]),
        ("control", "input_names", "u_cmd", "u_applied", "input",
         [("commanded", colour_name(COMMANDED)), ("applied", colour_name(APPLIED))]),
    ):
        views = [view(f"{nm}{unit(unit_group, nm)}{key_of(parts)}",
                      paths(g1, lambda c: last(c) == named(nm)) + paths(g2, lambda c: last(c) == named(nm)))
                 for nm in meta[names_key]]
        if views:
            if title == "sensors":  # measurement noise is the sensors' own, not a fault
                views += [view(f"{nm} (sensor noise){unit('fault', nm)}",
                               paths("faults_true", lambda c, nm=nm: c.key == nm))
                          for nm in sorted(noise) if paths("faults_true", lambda c, nm=nm: c.key == nm)]
            if title == "control":  # the controller's own signals (e.g. a sliding variable)
                views += [view(c.key, [c.path]) for c in by_group.get("controller_signals", [])]
            tabs.append(rrb.Grid(*views, name=title))
    if not tabs:
        return rrb.Blueprint(rrb.TextDocumentView(origin=META_ENTITY, name="meta"), collapse_panels=True)
    names = [t.name for t in tabs]
    if active_tab is not None and active_tab not in names:
        raise ConfigError(f"tab {active_tab!r}; this recording's tabs: {', '.join(names)}")
    # the side and time panels collapsed: the plots get the width (rerun's menu opens them)
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=None if active_tab is None else names.index(active_tab)),
                         rrb.TimePanel(timeline=SIM_TIME, state="collapsed"), collapse_panels=True)
