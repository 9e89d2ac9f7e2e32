"""Controllers: what the plant's inputs are commanded to, from measurements and estimates."""

from mjfault.control.car_4ws import CAR_4WS_FTC_MODES
from mjfault.control.open_loop import OpenLoop, make_controller
from mjfault.control.pid import FTC_MODES as PID_FTC_MODES
from mjfault.control.pid import PID
from mjfault.control.uav_smc import UAV_FTC_MODES

# every controller's FTC modes (the scenario's top-level ``ftc``); each controller checks its own
# (seed 001's lane keeping: ftc = true | false, mjfault.control.lane_keeping)
FTC_MODES = (*dict.fromkeys((*PID_FTC_MODES, *UAV_FTC_MODES, *CAR_4WS_FTC_MODES)), False, True)

__all__ = ["FTC_MODES", "OpenLoop", "PID", "make_controller"]
