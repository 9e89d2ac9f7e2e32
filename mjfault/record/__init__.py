"""Write finished runs to disk (.rrd, .npz, .json) and read them back.

This package is the only place that imports rerun (rerun-sdk 0.41). A run is written
once, after it finished, with one batched ``send_columns`` per scalar entity, never a
call per sample. Its modules: ``layout`` (entity paths, ``/meta``), ``blueprint``,
``writer``, ``reader`` (untrusted files), ``decoder`` (rerun's reader in a worker
process) and ``viewer``; the colours are :mod:`mjfault.style`'s, the signal groups
:mod:`mjfault.signals`'s.

Files of a run ``<stem>``:

``<stem>.rrd``
    A rerun recording (application id ``"mjfault"``, recording name ``<stem>``)
    with a default blueprint. Every signal is a float64 ``rr.Scalars`` entity on
    two timelines, ``step`` (sequence, k) and ``sim_time`` (duration, seconds;
    rerun stores it in integer nanoseconds, so exact times come from ``/meta``:
    ``t[k] = k * control_dt``)::

        /plant/state/<state>            /estimates/state/<observer>/<state>
        /sensors/clean/<output>         /sensors/measured/<output>
        /control/commanded/<input>      /control/applied/<input>
        /faults/true/<fault>            /faults/active/<fault>      (0/1)
        /faults/estimated/<observer>/<fault>
        /disturbances/true/<name>       /disturbances/estimated/<observer>/<name>
        /residuals/<observer>/<name>    /alarms/<observer>/<name>   (0/1)
        /thresholds/<observer>/<name>   (each detection threshold, a constant series)

    Each series has a fixed colour (``TRUTH``, ``OBSERVER_COLOURS`` in observer order,
    ``MEASURED``, ``COMMANDED``, ``APPLIED``, ``THRESHOLD``, ``ALARM``, ``EPISODE``); 0/1
    series aggregate by their maximum. The blueprint's tabs: ``summary`` (per detected fault:
    truth and estimates, the residual against its threshold, the alarm against the fault's
    episodes), ``faults``, ``residuals``, ``states``, ``disturbances``, ``sensors`` (with the
    measurement noise), ``control``; every view names its unit (``/meta`` ``units``).

    ``/meta`` (static ``rr.TextDocument``) holds the JSON of :func:`run_meta`:
    scenario, plant, seed, physics_dt, control_dt, n, status, step counts, the
    scenario's ``[metrics]`` table, ``state_names``/``output_names``/``input_names``
    and ``channels`` (the keys of every dict-valued group), which is what
    :func:`read_rrd` uses to map entities back to arrays. NaN (sensor dropout) is stored as a float64 NaN and
    comes back as NaN.
``<stem>.npz``
    Every array of the SimResult under the same group names (``t``, ``state``,
    ``y_clean``, ``faults_true/<fault>``, ``faults_est/<observer>/<fault>``, ...),
    channel names as unicode arrays and ``meta`` as a 0-d unicode array holding
    the same JSON. No object arrays: it loads with ``allow_pickle=False``.
``<stem>.json``
    The metrics document given to :func:`write_run`, written with
    ``allow_nan=False``.

Every file is written under a temporary name in its final directory, flushed to
disk and then ``os.replace``-d, so a crash or an exception never leaves a
truncated file under a final name. :func:`write_run` renames only once all three
temporaries are complete.
"""

from __future__ import annotations

from mjfault.errors import ConfigError
from mjfault.style import (ALARM, APPLIED, COMMANDED, CONTROLLER, EPISODE, MEASURED, OBSERVER_COLOURS,
                           THRESHOLD, TRUTH, observer_colour, observer_order)

from .layout import APPLICATION_ID, FORMAT_VERSION, META_ENTITY, SIM_TIME, STEP, THRESHOLDS, run_meta
from .reader import RecordedRun, read_npz, read_rrd
from .viewer import Viewer, view_recording
from .writer import recover, recover_for, write_json, write_npz, write_rrd, write_run

__all__ = ["APPLICATION_ID", "FORMAT_VERSION", "META_ENTITY", "SIM_TIME", "STEP", "THRESHOLDS", "ConfigError",
           "RecordedRun", "Viewer", "read_npz", "read_rrd", "recover", "recover_for", "run_meta",
           "view_recording", "write_json", "write_npz", "write_rrd", "write_run",
           "ALARM", "APPLIED", "COMMANDED", "CONTROLLER", "EPISODE", "MEASURED", "OBSERVER_COLOURS",
           "THRESHOLD", "TRUTH", "observer_colour", "observer_order"]
