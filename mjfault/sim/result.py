"""SimResult: every signal of one run, as plain numpy arrays.

All time series share the control-instant grid ``t[k] = k * control_dt``
(k = 0 .. n-1). A run that stopped early (divergence) has ``n`` equal to the
number of instants actually simulated and ``status`` says why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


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

        def cut(d):
            return {k: v[:n].copy() for k, v in d.items()}

        return SimResult(
            scenario=self.scenario, plant=self.plant, seed=self.seed,
            physics_dt=self.physics_dt, control_dt=self.control_dt,
            t=self.t[:n].copy(), state_names=self.state_names, state=self.state[:n].copy(),
            output_names=self.output_names, y_clean=self.y_clean[:n].copy(),
            y_meas=self.y_meas[:n].copy(), input_names=self.input_names,
            u_cmd=self.u_cmd[:n].copy(), u_applied=self.u_applied[:n].copy(),
            faults_true=cut(self.faults_true), faults_active=cut(self.faults_active),
            disturbances_true=cut(self.disturbances_true),
            faults_est=cut(self.faults_est), disturbances_est=cut(self.disturbances_est),
            state_est=cut(self.state_est), residuals=cut(self.residuals), alarms=cut(self.alarms),
            controller_signals=cut(self.controller_signals), outputs_est=cut(self.outputs_est),
            physics_steps=self.physics_steps, control_steps=min(self.control_steps, n),
            wall_time_s=self.wall_time_s, status=self.status, status_message=self.status_message,
            stop=self.stop,
            metrics_config=self.metrics_config, envelope=self.envelope, thresholds=self.thresholds,
            designs=self.designs, run_id=self.run_id,
            units=self.units, fault_kinds=self.fault_kinds,
        )
