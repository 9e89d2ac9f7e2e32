"""PID and seed 000's fault compensation (eqs. 81-83), step by step by hand."""

from types import SimpleNamespace

import numpy as np
import pytest

from mjfault.control import ControllerContext, make_controller
from mjfault.errors import ConfigError

INPUTS, OUTPUTS = ("pump", "other"), ("position", "velocity")
BASE = {"kind": "pid", "input": "pump", "output": "position",
        "reference": {"kind": "step", "value": 1.0}, "kp": 2.0, "ki": 10.0, "kd": 0.5}
COMP = {"actuator": {"estimate": "smo/fa", "gain": 3.0, "residual": "smo/r", "threshold": 0.1},
        "sensor": {"estimates": {"position": "uio/fp"}, "residual": "uio/r", "threshold": 0.1}}


def estimates(fa=0.0, fp=0.0, r_smo=0.0, r_uio=0.0):
    return {"smo": SimpleNamespace(faults={"fa": fa}, residuals={"r": r_smo}),
            "uio": SimpleNamespace(faults={"fp": fp}, residuals={"r": r_uio})}


def controller(ftc="none", **extra):
    c = make_controller({**BASE, **extra}, "test.toml", ControllerContext(INPUTS, OUTPUTS, ftc))
    c.bind(0.01)
    c.reset()
    return c


def test_pid_steps_by_hand():
    c, out = controller(), np.zeros(2)
    c.command(0.0, np.array([0.2, 0.0]), estimates(), out)
    # e = 0.8; first sample: no derivative; u = kp e + ki * 0 (integral before this step)
    assert out.tolist() == [pytest.approx(1.6), 0.0]
    c.command(0.01, np.array([0.3, 0.0]), estimates(), out)
    # e = 0.7, integral = 0.8 * 0.01, de/dt = -10
    assert out[0] == pytest.approx(2.0 * 0.7 + 10.0 * 0.008 + 0.5 * (-10.0))


def test_saturation_stops_the_integrator():
    c, out = controller(limits=[-1.0, 1.0], kd=0.0), np.zeros(2)
    for k in range(100):
        c.command(0.01 * k, np.array([0.0, 0.0]), estimates(), out)
    assert out[0] == 1.0 and c.integral == 0.0  # saturated from the first step: nothing integrates


def test_compensation_switches_on_the_residual():
    y = np.array([0.2, 0.0])
    out_none, out_ftc = np.zeros(2), np.zeros(2)
    plain, ftc = controller(kd=0.0, ki=0.0), controller("actuator-sensor", kd=0.0, ki=0.0, compensation=COMP)
    # residuals below threshold: identical to the PID alone
    plain.command(0.0, y, estimates(fa=5.0, fp=0.1), out_none)
    ftc.command(0.0, y, estimates(fa=5.0, fp=0.1), out_ftc)
    assert out_ftc[0] == out_none[0] and not ftc.sensor_on and not ftc.actuator_on
    # both residuals above: y_c = y - fp (83), u = u_pid - K_a fa (82)
    ftc.command(0.01, y, estimates(fa=0.5, fp=0.1, r_smo=1.0, r_uio=1.0), out_ftc)
    assert out_ftc[0] == pytest.approx(2.0 * (1.0 - (0.2 - 0.1)) - 3.0 * 0.5)
    sensor_only = controller("sensor", kd=0.0, ki=0.0, compensation=COMP)
    sensor_only.command(0.0, y, estimates(fa=0.5, fp=0.1, r_smo=1.0, r_uio=1.0), out_ftc)
    assert out_ftc[0] == pytest.approx(2.0 * 0.9)


def test_velocity_derivative_uses_the_compensated_rate():
    comp = {"sensor": {"estimates": {"velocity": "uio/fp"}, "residual": "uio/r", "threshold": 0.0}}
    c = controller("sensor", kp=0.0, ki=0.0, kd=1.0, derivative_output="velocity", compensation=comp)
    out = np.zeros(2)
    c.command(0.0, np.array([0.0, 2.0]), estimates(fp=0.5, r_uio=1.0), out)
    assert out[0] == pytest.approx(-(2.0 - 0.5))  # reference rate 0 on the first sample


@pytest.mark.parametrize("extra, ftc, needle", [
    ({"kp": "x"}, "none", "'kp' = 'x'"),
    ({"input": "nope"}, "none", "'input' = 'nope'; allowed: pump, other"),
    ({"kpp": 1.0}, "none", "unknown key 'kpp'"),
    ({}, "sometimes", "'ftc' = 'sometimes'; allowed: none, sensor, actuator-sensor"),
    ({}, "sensor", "needs a 'sensor' table"),
    ({"compensation": {"sensor": COMP["sensor"]}}, "actuator-sensor", "needs an 'actuator' table"),
    ({"limits": [1.0, -1.0]}, "none", "'limits' = [1.0, -1.0]"),
])
def test_bad_pid_specs(extra, ftc, needle):
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        make_controller({**BASE, **extra}, "test.toml", ControllerContext(INPUTS, OUTPUTS, ftc))


def test_switch_hysteresis_holds_until_quiet_long_enough():
    comp = {"sensor": {"estimates": {"position": "uio/fp"}, "residual": "uio/r", "threshold": 1.0,
                       "release": 0.2, "hold": 0.05}}
    c, out = controller("sensor", compensation=comp), np.zeros(2)
    residuals = [2.0, 0.5, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.5, 0.1]
    states = []
    for k, r in enumerate(residuals):
        c.command(0.01 * k, np.zeros(2), estimates(r_uio=r), out)
        states.append(c.sensor_on)
    # on at 2.0; 0.5 is above release (stays on); quiet from t = 0.02, released at t = 0.07
    assert states == [True, True, True, True, True, True, True, False, False, False]
    with pytest.raises(ConfigError, match="'release' = 2.0 must be <= threshold"):
        controller("sensor", compensation={"sensor": {**comp["sensor"], "release": 2.0}})
