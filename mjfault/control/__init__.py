"""Controllers: what the plant's inputs are commanded to, from measurements and estimates."""

from mjfault.control.open_loop import OpenLoop, make_controller
from mjfault.control.pid import FTC_MODES, PID

__all__ = ["FTC_MODES", "OpenLoop", "PID", "make_controller"]
