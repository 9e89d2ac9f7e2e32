"""The README's plugin ("Your own code as a plugin"), as a file: a low-pass position observer,
a constant controller and a clamp actuator fault (tests/test_plugins.py holds it to the README)."""

import numpy as np

from mjfault.control import Controller, register_controller
from mjfault.faults import register_fault
from mjfault.faults.actuator import ChannelFault
from mjfault.observers.base import Estimate, Observer, register_observer


class LowPassPosition(Observer):
    """A first-order filter of the measured position; its residual is |y - yhat|."""

    residual_names = ("position",)

    def __init__(self, context, tau):
        self.i = context.output_names.index("position")
        self.a = context.control_dt / (tau + context.control_dt)
        j = context.state_names.index("position")
        self.estimated_states = (j,)  # the plant states it estimates; the others stay NaN
        self.est = Estimate(xhat=np.full(len(context.state_names), np.nan))
        self.j = j

    def reset(self, t0, y0):
        self.est.xhat[self.j] = y0[self.i]
        self.est.residuals["position"] = 0.0
        return self.est

    def update(self, t, u, y):
        yhat = self.est.xhat[self.j] + self.a * (y[self.i] - self.est.xhat[self.j])
        self.est.residuals["position"] = abs(y[self.i] - yhat)
        self.est.xhat[self.j] = yhat
        return self.est


@register_observer("lowpass_position", plant="hydraulic_slider", keys={"tau"})
def build_lowpass(spec, where, context):
    return LowPassPosition(context, float(spec.get("tau", 0.05)))


class Constant(Controller):
    """Holds every input at ``value``."""

    def __init__(self, value):
        self.value = value

    def command(self, t, y, estimates, out):
        out[:] = self.value


@register_controller("constant")
def build_constant(spec, where, context):  # context: the plant's input and output names, ftc
    return Constant(float(spec.get("value", 0.0)))


@register_fault("actuator", "clamp")
class Clamp(ChannelFault):
    """The channel cannot leave [-limit, limit]."""

    keys = frozenset({"limit"})
    required = ("limit",)

    def __init__(self, common, spec):
        super().__init__(common, spec)
        self.limit = float(spec["limit"])

    def _act(self, signal, t):
        for i, _ in self._iw:
            signal[i] = min(max(signal[i], -self.limit), self.limit)
        return self.limit
