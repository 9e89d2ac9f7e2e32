"""The project's exceptions: every user-facing failure is one of these."""


class MjfaultError(Exception):
    """Base class of every error mjfault raises on purpose."""


class ConfigError(MjfaultError, ValueError):
    """A scenario, a fault specification or a command-line value is invalid."""


class InfeasibleDesign(MjfaultError):
    """An observer/controller synthesis problem has no (accurate) solution."""

    def __init__(self, message: str, residual: float | None = None):
        super().__init__(message)
        self.residual = residual


class RunStopped(MjfaultError):
    """A run ended before its duration: ``status`` says how (the run's status), ``time`` [s] and
    ``channel`` where, and ``partial`` holds the SimResult simulated up to then, so that it can
    still be written to disk and scored on the samples it has."""

    status = "stopped"

    def __init__(self, message: str, time: float, channel: str, partial=None):
        super().__init__(message)
        self.time = time
        self.channel = channel
        self.partial = partial


class SimulationDiverged(RunStopped):
    """The simulation produced NaN/Inf (or a value past the divergence bound) or MuJoCo raised a
    warning."""

    status = "diverged"


class LostControl(RunStopped):
    """The true plant left the scenario's operating envelope (``[envelope]``: a state or output
    outside its bounds, an actuator at its limit for too much of a window). Counted apart from
    the runs that worked, never averaged in."""

    status = "lost_control"
