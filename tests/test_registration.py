"""A controller kind registered from outside the package (issue 11): no file under mjfault/
is edited, and a scenario runs with it end to end on both plant kinds."""

import numpy as np
import pytest

from mjfault.config import load_scenario
from mjfault.control import CONTROLLERS, Controller, ftc_modes, register_controller
from mjfault.errors import ConfigError
from mjfault.sim.runner import run_scenario


class Bang(Controller):
    """+amplitude or -amplitude on one input by the sign of one measured output."""

    def __init__(self, spec, where, input_names, output_names, ftc):
        unknown = sorted(set(spec) - {"kind", "input", "output", "amplitude"})
        if unknown:
            raise ConfigError(f"{where}: unknown key 'controller.{unknown[0]}' for kind 'test_bang'")
        self.i, self.j = input_names.index(spec["input"]), output_names.index(spec["output"])
        self.amplitude, self.boost = float(spec["amplitude"]), 2.0 if ftc == "boost" else 1.0
        self.signals = {"sign": 0.0}

    def command(self, t, y, estimates, out):
        out[:] = 0.0
        sign = -1.0 if y[self.j] > 0 else 1.0
        out[self.i] = sign * self.amplitude * self.boost
        self.signals["sign"] = sign


@pytest.fixture(scope="module", autouse=True)
def bang_kind():
    register_controller("test_bang", ftc_modes=("none", "boost"))(
        lambda spec, where, c: Bang(spec, where, c.input_names, c.output_names, c.ftc))
    yield
    CONTROLLERS.pop("test_bang")


def test_a_registered_controller_runs_a_scenario_on_both_plants():
    assert "boost" in ftc_modes()
    scenario = load_scenario("flexible-link-healthy", [
        "controller={kind='test_bang', input='motor', output='theta_m', amplitude=0.5}",
        "ftc='boost'"], duration=0.5)
    for kind in ("mujoco", "nominal"):
        result = run_scenario(scenario, kind)
        motor = result.u_cmd[:, result.input_names.index("motor")]
        assert set(np.unique(motor)) <= {-1.0, 1.0} and result.status == "ok"
        assert set(np.unique(result.controller_signals["sign"])) <= {-1.0, 1.0}


def test_its_keys_and_modes_are_checked_like_a_builtin():
    with pytest.raises(ConfigError, match="bogus"):
        from mjfault.sim.runner import Session

        Session(load_scenario("flexible-link-healthy", [
            "controller={kind='test_bang', input='motor', output='theta_m', amplitude=1.0, bogus=1}"]))
    with pytest.raises(ConfigError, match="ftc"):
        load_scenario("flexible-link-healthy", ["controller.kind='test_bang'", "ftc='turbo'"])


def test_one_registration_helper_holds_every_kind():
    """Plants, observers, controllers, faults and envs are one kind of table (mjfault.registry):
    filled where each entry is defined, a second registration of a name refused."""
    from mjfault.envs import ENVS
    from mjfault.faults.registry import PORTS
    from mjfault.observers.base import OBSERVERS
    from mjfault.plants.base import PLANT_CLASSES
    from mjfault.registry import Registry

    tables = [PLANT_CLASSES.load(), OBSERVERS.load(), CONTROLLERS.load(), ENVS, *PORTS.values()]
    assert all(isinstance(t, Registry) and len(t) > 0 for t in tables)
    for table in tables:
        name = next(iter(table))
        with pytest.raises(ValueError, match="registered twice"):
            table.add(name, table[name])
    assert dict(PORTS["actuator"])["lock"] is dict(PORTS["sensor"])["stuck"]  # one class, two kinds
