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


class SimulationDiverged(MjfaultError):
    """The simulation produced NaN/Inf or MuJoCo raised a warning.

    ``partial`` holds the SimResult simulated up to the failure, so that it can
    still be written to disk.
    """

    def __init__(self, message: str, time: float, channel: str, partial=None):
        super().__init__(message)
        self.time = time
        self.channel = channel
        self.partial = partial
