"""SimResult: every signal of one run, as plain numpy arrays.

All time series share the control-instant grid ``t[k] = k * control_dt``
(k = 0 .. n-1). A run that stopped early (divergence) has ``n`` equal to the
number of instants actually simulated and ``status`` says why. The signal groups (the
array fields from ``state`` to ``controller_signals``) are those of :mod:`mjfault.signals`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mjfault.signals import GROUPS


@dataclass
class SimResult:
    scenario: str
    plant: str  # "mujoco" or "nominal"
    seed: int
    physics_dt: float
    control_dt: float
    t: np.ndarray  # (n,)
    state_names: tuple[str, ...]
    state: np.ndarray  # (n, nx) true plant state
    output_names: tuple[str, ...]
    y_clean: np.ndarray  # (n, ny) sensors before sensor faults
    y_meas: np.ndarray  # (n, ny) what the observers and controller saw
    input_names: tuple[str, ...]
    u_cmd: np.ndarray  # (n, nu) controller output
    u_applied: np.ndarray  # (n, nu) after actuator faults (what the plant got)
    faults_true: dict[str, np.ndarray]  # fault name -> (n,) true fault signal
    faults_active: dict[str, np.ndarray]  # fault name -> (n,) bool, inside its declared episode
    disturbances_true: dict[str, np.ndarray]  # disturbance name -> (n,)
    # "<observer>/<name>" -> (n,)
    faults_est: dict[str, np.ndarray] = field(default_factory=dict)
    disturbances_est: dict[str, np.ndarray] = field(default_factory=dict)
    # observer name -> (n, nx) state estimate in state_names order
    state_est: dict[str, np.ndarray] = field(default_factory=dict)
    residuals: dict[str, np.ndarray] = field(default_factory=dict)  # "<observer>/<name>" -> (n,)
    alarms: dict[str, np.ndarray] = field(default_factory=dict)  # same keys as residuals, bool (n,)
    # "<observer>/<output>" -> (n,): estimates of plant outputs (Observer.output_estimates)
    outputs_est: dict[str, np.ndarray] = field(default_factory=dict)
    # the controller's own signals, name -> (n,) (e.g. seed 003's sliding variable s)
    controller_signals: dict[str, np.ndarray] = field(default_factory=dict)
    physics_steps: int = 0
    control_steps: int = 0
    wall_time_s: float = 0.0
    # how the run ended: "ok" (every instant), "diverged" (NaN/Inf, a MuJoCo warning),
    # "lost_control" (it left its operating envelope, mjfault.envelope) or "stopped" (an error
    # outside the physics); ``status_message`` says why, ``stop`` when and where
    # ({"time_s", "channel"}, None for "ok")
    status: str = "ok"
    status_message: str = ""
    stop: dict | None = None
    # the scenario's [metrics] table (windows, bands, thresholds, residual -> fault)
    metrics_config: dict[str, Any] = field(default_factory=dict)
    # the scenario's operating envelope ([envelope], mjfault.envelope; {} for none)
    envelope: dict[str, Any] = field(default_factory=dict)
    # where the detection thresholds came from: {"source": "scenario"}, or a calibration file's
    # path, hash, rule, level, calibration seeds and guarantees (mjfault.calibration)
    thresholds: dict[str, Any] = field(default_factory=lambda: {"source": "scenario"})
    # observer name -> how its LMI design was obtained (hash, solver, version, status, stages)
    designs: dict[str, Any] = field(default_factory=dict)
    # hash of the resolved scenario, plant kind, seed and versions: the three files of a run carry it
    run_id: str = ""
    # the unit of every channel by group: "state", "output", "input" (the plant's table),
    # "fault", "disturbance" (by name) and "estimate" ("<observer>/<name>" of faults_est,
    # disturbances_est, outputs_est, residuals); "" where nothing declares one
    units: dict[str, dict[str, str]] = field(default_factory=dict)
    # fault name -> "<port> <kind>" (e.g. "sensor noise"): where a recording shows it
    fault_kinds: dict[str, str] = field(default_factory=dict)

    def unit(self, group: str, name: str) -> str:
        """The unit of ``name`` in ``group`` ("" where none is known)."""
        return self.units.get(group, {}).get(name, "")

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    def truncated(self, n: int) -> "SimResult":
        """A copy holding only the first ``n`` instants (for partial results)."""
        return dataclasses.replace(self, t=self.t[:n].copy(), control_steps=min(self.control_steps, n),
                                   **signal_arrays(self, n))


def signal_arrays(source, n: int) -> dict:
    """Copies of the first ``n`` instants of every signal group (mjfault.signals) of
    ``source``: a SimResult, or a Session, which holds its groups under the same names."""
    out = {}
    for g in GROUPS:
        value = getattr(source, g.field)
        out[g.field] = value[:n].copy() if g.kind == "matrix" else {k: v[:n].copy() for k, v in value.items()}
    return out
