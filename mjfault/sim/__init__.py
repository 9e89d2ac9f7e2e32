"""The runner: a steppable closed-loop session and ``run()`` on top of it."""

from mjfault.sim.result import SimResult
from mjfault.sim.runner import Session, run_scenario

__all__ = ["SimResult", "Session", "run_scenario"]
