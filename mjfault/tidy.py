"""A run as one tidy table: one row per signal and control instant (pyarrow).

Columns: ``t`` [s], ``signal`` (what the value is), ``source`` (the observer or
controller that produced it; ``""`` for the plant's truth and the sensors), ``name`` (the
channel: a state, output, input, fault, disturbance or residual name) and ``value``
(float64; alarms and fault episodes as 0/1). The signals:

=====================  ========================================================
``state``              the true plant state
``output_clean``       the sensors before the sensor faults
``output_measured``    what the observers and the controller saw (a dropout is NaN)
``input_commanded``    the controller's command
``input_applied``      after the actuator faults (what the plant got)
``fault``              each fault's true signal; ``fault_active`` its episode (0/1)
``disturbance``        each disturbance's true value
``state_estimate``     each observer's state estimate (NaN where it estimates none)
``fault_estimate``     each observer's fault estimates; ``disturbance_estimate``,
                       ``output_estimate`` likewise
``residual``           each observer's residuals; ``alarm`` (0/1) where a threshold is set
``controller``         the controller's own signals (source ``controller``)
=====================  ========================================================
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from mjfault.sim.result import SimResult

__all__ = ["tidy_table"]


def _keyed(group: dict, signal: str) -> list:
    """``"<observer>/<name>"`` arrays as (signal, source, name, values)."""
    out = []
    for key, values in group.items():
        source, _, name = key.partition("/")
        out.append((signal, source, name, values))
    return out


def tidy_table(result: SimResult) -> pa.Table:
    """Every signal of a run as rows of (t, signal, source, name, value), module docstring."""
    blocks = []
    for signal, names, array in (("state", result.state_names, result.state),
                                 ("output_clean", result.output_names, result.y_clean),
                                 ("output_measured", result.output_names, result.y_meas),
                                 ("input_commanded", result.input_names, result.u_cmd),
                                 ("input_applied", result.input_names, result.u_applied)):
        blocks += [(signal, "", name, array[:, j]) for j, name in enumerate(names)]
    blocks += [("fault", "", name, v) for name, v in result.faults_true.items()]
    blocks += [("fault_active", "", name, v) for name, v in result.faults_active.items()]
    blocks += [("disturbance", "", name, v) for name, v in result.disturbances_true.items()]
    for observer, xhat in result.state_est.items():
        blocks += [("state_estimate", observer, name, xhat[:, j]) for j, name in enumerate(result.state_names)]
    blocks += _keyed(result.faults_est, "fault_estimate")
    blocks += _keyed(result.disturbances_est, "disturbance_estimate")
    blocks += _keyed(result.outputs_est, "output_estimate")
    blocks += _keyed(result.residuals, "residual")
    blocks += _keyed(result.alarms, "alarm")
    blocks += [("controller", "controller", name, v) for name, v in result.controller_signals.items()]
    n = result.n
    count = len(blocks)
    values = np.empty(n * count)
    for b, (_, _, _, v) in enumerate(blocks):
        values[b * n:(b + 1) * n] = v
    # the labels as dictionary columns: encoded once per block, each index repeated over its rows

    def labels(position: int) -> pa.DictionaryArray:
        encoded = pa.array([b[position] for b in blocks], pa.string()).dictionary_encode()
        return pa.DictionaryArray.from_arrays(pa.array(np.repeat(encoded.indices.to_numpy(), n)),
                                              encoded.dictionary)

    return pa.table({
        "t": pa.array(np.tile(result.t, count)),
        "signal": labels(0),
        "source": labels(1),
        "name": labels(2),
        "value": pa.array(values),
    })
