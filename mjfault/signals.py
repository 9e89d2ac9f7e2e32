"""The signal groups of a run: one table read by everything that stores or shows a run.

Each group is one field of :class:`mjfault.sim.result.SimResult` and of a running
:class:`mjfault.sim.runner.Session` (same name), one family of ``.npz`` members (``<field>`` for
a matrix, ``<field>/<key>`` otherwise), one subtree of a recording's entities, one ``signal`` of
the tidy table (:mod:`mjfault.tidy`) and one table of ``SimResult.units``. The group order is the
order of a recording's entities and of an ``.npz``'s members; ``TIDY_ORDER`` is the tidy
table's (it reads truth before estimates, the controller last).

Kinds: ``matrix`` is an (n, k) array whose columns are the plant's ``names``; ``dict`` maps a
name to an (n,) array; ``observer_dict`` maps ``"<observer>/<name>"`` to an (n,) array;
``observer_matrix`` maps an observer to an (n, nx) array in ``state_names`` order.

A leaf: no mjfault import, so the result type, the runner, the recorder and the envs can all
read it without reaching into each other.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Group", "GROUPS", "TIDY_ORDER", "group", "DICT_GROUPS", "BOOL_GROUPS", "OBSERVER_GROUPS",
           "NAME_LISTS"]

# the plant's channel-name lists (SimResult fields): the columns of the matrix groups
NAME_LISTS = ("state_names", "output_names", "input_names")


@dataclass(frozen=True)
class Group:
    field: str  # SimResult / Session attribute and .npz member (prefix)
    kind: str  # "matrix", "dict", "observer_dict" or "observer_matrix"
    entity: tuple[str, ...]  # a recording's entity prefix: /<entity...>/[<observer>/]<name>
    tidy: str  # the tidy table's ``signal``
    unit: str  # the table of SimResult.units that holds its channels' units
    names: str | None = None  # the name list of its columns (matrix kinds)
    boolean: bool = False  # 0/1 values (stored as bool)
    truth: bool = False  # the plant's truth (not the sensors', the controller's or an observer's)
    doc: str = ""

    @property
    def per_observer(self) -> bool:
        return self.kind in ("observer_dict", "observer_matrix")


GROUPS: tuple[Group, ...] = (
    Group("state", "matrix", ("plant", "state"), "state", "state", "state_names", truth=True,
          doc="the true plant state"),
    Group("y_clean", "matrix", ("sensors", "clean"), "output_clean", "output", "output_names", truth=True,
          doc="the sensors before the sensor faults"),
    Group("y_meas", "matrix", ("sensors", "measured"), "output_measured", "output", "output_names",
          doc="what the observers and the controller saw (a dropout is NaN)"),
    Group("u_cmd", "matrix", ("control", "commanded"), "input_commanded", "input", "input_names",
          doc="the controller's command"),
    Group("u_applied", "matrix", ("control", "applied"), "input_applied", "input", "input_names",
          doc="after the actuator faults (what the plant got)"),
    Group("faults_true", "dict", ("faults", "true"), "fault", "fault", truth=True,
          doc="each fault's true signal"),
    Group("faults_active", "dict", ("faults", "active"), "fault_active", "fault", boolean=True,
          doc="each fault's declared episode (0/1)"),
    Group("faults_est", "observer_dict", ("faults", "estimated"), "fault_estimate", "estimate",
          doc="each observer's fault estimates"),
    Group("disturbances_true", "dict", ("disturbances", "true"), "disturbance", "disturbance", truth=True,
          doc="each disturbance's true value"),
    Group("disturbances_est", "observer_dict", ("disturbances", "estimated"), "disturbance_estimate",
          "estimate", doc="each observer's disturbance estimates"),
    Group("state_est", "observer_matrix", ("estimates", "state"), "state_estimate", "state", "state_names",
          doc="each observer's state estimate (NaN where it estimates none)"),
    Group("residuals", "observer_dict", ("residuals",), "residual", "estimate",
          doc="each observer's residuals"),
    Group("alarms", "observer_dict", ("alarms",), "alarm", "estimate", boolean=True,
          doc="each residual's alarm (0/1) where a threshold is set"),
    Group("controller_signals", "dict", ("control", "internal"), "controller", "",
          doc="the controller's own signals (e.g. seed 003's sliding variable s)"),
    Group("outputs_est", "observer_dict", ("estimates", "outputs"), "output_estimate", "estimate",
          doc="each observer's estimates of plant outputs (Observer.output_estimates)"),
)

_BY_FIELD = {g.field: g for g in GROUPS}

TIDY_ORDER: tuple[str, ...] = ("state", "y_clean", "y_meas", "u_cmd", "u_applied", "faults_true",
                               "faults_active", "disturbances_true", "state_est", "faults_est",
                               "disturbances_est", "outputs_est", "residuals", "alarms",
                               "controller_signals")
assert sorted(TIDY_ORDER) == sorted(_BY_FIELD)

DICT_GROUPS: tuple[str, ...] = tuple(g.field for g in GROUPS if g.kind != "matrix")
BOOL_GROUPS: frozenset[str] = frozenset(g.field for g in GROUPS if g.boolean)
OBSERVER_GROUPS: tuple[str, ...] = tuple(g.field for g in GROUPS if g.per_observer)


def group(field: str) -> Group:
    """The group stored under ``field`` (KeyError for none)."""
    return _BY_FIELD[field]
