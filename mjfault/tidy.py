"""A run as one tidy table: one row per signal and control instant (pyarrow).

Columns: ``t`` [s], ``signal`` (what the value is), ``source`` (the observer or
controller that produced it; ``""`` for the plant's truth and the sensors), ``name`` (the
channel: a state, output, input, fault, disturbance or residual name), ``unit`` (its unit,
``SimResult.units``; ``""`` for 0/1 signals and where none is known) and ``value`` (float64;
alarms and fault episodes as 0/1). The signals:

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
``threshold``          each thresholded residual's detection threshold (constant over t)
``controller``         the controller's own signals (source ``controller``)
=====================  ========================================================
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from mjfault.metrics_config import detection_thresholds
from mjfault.signals import TIDY_ORDER, group
from mjfault.sim.result import SimResult

__all__ = ["tidy_table"]


def _blocks(result: SimResult) -> list:
    """(signal, source, name, unit, values) of every channel, group by group in TIDY_ORDER, then
    the thresholds."""
    blocks = []
    for field in TIDY_ORDER:
        g = group(field)
        value = getattr(result, field)

        def unit(key: str) -> str:
            return "" if g.boolean else result.unit(g.unit, key)

        if g.kind == "matrix":
            blocks += [(g.tidy, "", name, unit(name), value[:, j]) for j, name in enumerate(getattr(result, g.names))]
        elif g.kind == "observer_matrix":
            for observer, xhat in value.items():
                blocks += [(g.tidy, observer, name, unit(name), xhat[:, j])
                           for j, name in enumerate(getattr(result, g.names))]
        elif g.kind == "observer_dict":
            blocks += [(g.tidy, *key.partition("/")[::2], unit(key), v) for key, v in value.items()]
        else:  # the truth's own names; the controller's signals have the controller as source
            source = "controller" if field == "controller_signals" else ""
            blocks += [(g.tidy, source, name, unit(name), v) for name, v in value.items()]
    for key, threshold in detection_thresholds(result.metrics_config, result.residuals).items():
        blocks.append(("threshold", *key.partition("/")[::2], result.unit("estimate", key),
                       np.full(result.n, threshold)))
    return blocks


def tidy_table(result: SimResult) -> pa.Table:
    """Every signal of a run as rows of (t, signal, source, name, value), module docstring."""
    blocks = _blocks(result)
    n = result.n
    count = len(blocks)
    values = np.empty(n * count)
    for b, (_, _, _, _, v) in enumerate(blocks):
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
        "unit": labels(3),
        "value": pa.array(values),
    })
