"""mjfault: a MuJoCo testbed for fault estimation and fault-tolerant control.

The public API (README, "Python API"): :func:`load`, :func:`run`, :class:`Scenario`,
:class:`Run`, the steppable :class:`Session`, :class:`BatchSession`, :class:`SimResult`,
:func:`read_npz` / :func:`read_rrd`, :func:`figures`, the errors; the gymnasium environments
register under ``mjfault/`` (:mod:`mjfault.envs`).
"""

__version__ = "0.1.0"

# name -> module: imported on first use, so that ``import mjfault.<module>`` (every command
# of the CLI) does not pay for the API's imports
_EXPORTS = {
    "load": "mjfault.api", "run": "mjfault.api", "scenario_names": "mjfault.api", "replace": "mjfault.api",
    "Scenario": "mjfault.api", "Run": "mjfault.api",
    "Session": "mjfault.sim.runner", "Observation": "mjfault.sim.runner",
    "SimResult": "mjfault.sim.result", "BatchSession": "mjfault.sim.batch",
    "read_npz": "mjfault.record", "read_rrd": "mjfault.record",
    "figures": "mjfault.plotting", "save_figure": "mjfault.plotting",
    "tidy_table": "mjfault.tidy",
    "MjfaultError": "mjfault.errors", "ConfigError": "mjfault.errors",
    "SimulationDiverged": "mjfault.errors", "InfeasibleDesign": "mjfault.errors",
    "LostControl": "mjfault.errors", "RunStopped": "mjfault.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'mjfault' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(__all__)
