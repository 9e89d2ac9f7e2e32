"""Controllers: what the plant's inputs are commanded to, from measurements and estimates.

Each kind registers itself in its module (:mod:`mjfault.control.base`); the built-in kinds
are the modules of this package, loaded on the first lookup (here: by ``FTC_MODES``).
"""

from mjfault.control.base import (CONTROLLERS, Controller, ControllerContext, ftc_modes, make_controller,
                                  register_controller)
from mjfault.control.open_loop import OpenLoop
from mjfault.control.pid import PID

# every controller's FTC modes (the scenario's top-level ``ftc``); each controller checks its own
# (the built-in ones; ftc_modes() also has those of kinds registered later)
FTC_MODES = ftc_modes()

__all__ = ["CONTROLLERS", "Controller", "ControllerContext", "FTC_MODES", "OpenLoop", "PID", "ftc_modes",
           "make_controller", "register_controller"]
