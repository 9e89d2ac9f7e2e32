"""A fifth plant, its observer and its controller, registered from the tests folder (issue 11).

Nothing under ``mjfault/`` is edited: a cart on a spring (``tests/cart/cart.xml`` as the true
plant, the same equations as an ODE for the nominal one), an augmented-state Luenberger
observer of an additive actuator fault (the fault as a constant state, discretised with
:func:`mjfault.linear.discretize`, gain by pole placement) and a PD controller that subtracts
the estimated fault in FTC mode. The scenario ``tests/cart/cart.toml`` runs end to end on both
plant kinds, is written and read back like a shipped one, and the contract checks of
``tests/test_contracts.py`` hold for the new plant.
"""

from pathlib import Path

import numpy as np
import pytest
import scipy.signal

import test_contracts as contracts
from mjfault.config import load_scenario
from mjfault.control.base import CONTROLLERS, Controller, register_controller
from mjfault.errors import ConfigError
from mjfault.linear import LinearModel, discretize, signals
from mjfault.observers.base import OBSERVERS, Estimate, Observer, design_units, register_observer, require_input
from mjfault.plants import make_plant
from mjfault.plants.base import PLANT_CLASSES, MujocoPlant, register_plant
from mjfault.plants.nominal import NominalPlant
from mjfault.sim.runner import run_scenario

HERE = Path(__file__).parent / "cart"
MASS, STIFFNESS, DAMPING = 2.0, 50.0, 4.0  # as in cart.xml
UNITS = {"position": "m", "velocity": "m/s", "force": "N", "f": "N"}


def design_model() -> LinearModel:
    """x'' = (u + f - k x - c x') / m, both states measured; f enters with u (E = B)."""
    A = np.array([[0.0, 1.0], [-STIFFNESS / MASS, -DAMPING / MASS]])
    B = np.array([[0.0], [1.0 / MASS]])
    names = ("position", "velocity")
    return LinearModel(A=A, B=B, C=np.eye(2), D=np.zeros((2, 1)), states=signals(names, UNITS),
                       inputs=signals(("force",), UNITS), outputs=signals(names, UNITS), E=B,
                       faults=signals(("f",), UNITS))


class CartMujoco(MujocoPlant):
    """The cart of ``tests/cart/cart.xml``."""

    state_spec = (("position", "qpos", "slide"), ("velocity", "qvel", "slide"))
    input_names = ("force",)
    output_names = ("position", "velocity")
    units = UNITS

    def __init__(self, physics_dt=None):
        super().__init__(HERE / "cart.xml", physics_dt)


def _rhs(x, u, c):
    m, k, d = c
    return [x[1], (u[0] - k * x[0] - d * x[1]) / m]


class CartNominal(NominalPlant):
    """The design model as an ODE."""

    units = UNITS

    def __init__(self, physics_dt=None):
        super().__init__(
            rhs=_rhs, coefficients=lambda p: (p["mass"], p["stiffness"], p["damping"]),
            parameters={"mass": MASS, "stiffness": STIFFNESS, "damping": DAMPING},
            state_names=("position", "velocity"), input_names=("force",),
            output_names=("position", "velocity"), C=np.eye(2), x_operating_point=(0.0, 0.0),
            physics_dt=1e-3 if physics_dt is None else physics_dt)


class CartObserver(Observer):
    """z = (x, x', f), f' = 0: z_k = Phi z_{k-1} + Gamma u_{k-1} + L (y_k - C Phi z_{k-1} - ...)."""

    fault_names = ("f",)
    residual_names = ("f",)

    def __init__(self, dt: float, poles, input_index: int):
        m = design_model()
        Az = np.block([[m.A, m.E], [np.zeros((1, 3))]])
        Bz = np.vstack([m.B, np.zeros((1, 1))])
        Cz = np.hstack([m.C, np.zeros((2, 1))])
        self.Phi, self.Gamma = discretize(Az, dt, zoh=Bz)[:2]
        self.L = scipy.signal.place_poles(self.Phi.T, (Cz @ self.Phi).T, poles).gain_matrix.T
        self.C, self.index = Cz, input_index
        self.z = np.zeros(3)
        self.est = Estimate(xhat=self.z[:2], faults={"f": 0.0}, residuals={"f": 0.0})

    def _publish(self):
        self.est.xhat[:] = self.z[:2]
        self.est.faults["f"] = self.est.residuals["f"] = float(self.z[2])
        return self.est

    def reset(self, t0, y0):
        self.z[:] = (y0[0], y0[1], 0.0)
        return self._publish()

    def update(self, t, u, y):
        pred = self.Phi @ self.z + self.Gamma[:, 0] * u[self.index]
        self.z[:] = pred + self.L @ (y - self.C @ pred)
        return self._publish()


def _build_observer(spec, where, context):
    """``poles``: three discrete-time poles of the error dynamics in (0, 1) (default
    0.80, 0.82, 0.84)."""
    poles = spec.get("poles", [0.80, 0.82, 0.84])
    if (not isinstance(poles, list) or len(poles) != 3
            or not all(isinstance(p, float) and 0.0 < p < 1.0 for p in poles)):
        raise ConfigError(f"{where}: key 'poles' = {poles!r}; allowed: three numbers in (0, 1)")
    observer = CartObserver(context.control_dt, poles, require_input(context, "force", where))
    observer.units = design_units(design_model(), {"f": "f"})  # (as a shipped observer does: README)
    return observer


class CartPD(Controller):
    """u = kp (setpoint - x) - kd x' (- the estimated fault with ftc = 'compensate')."""

    def __init__(self, spec, where, ftc):
        unknown = sorted(set(spec) - {"kind", "setpoint", "kp", "kd", "observer"})
        if unknown:
            raise ConfigError(f"{where}: unknown key 'controller.{unknown[0]}' for kind 'test_cart_pd'")
        self.setpoint = float(spec.get("setpoint", 0.0))
        self.kp, self.kd = float(spec.get("kp", 200.0)), float(spec.get("kd", 30.0))
        self.observer, self.compensate = spec.get("observer", "lo"), ftc == "compensate"
        self.signals = {"fault_estimate": 0.0}

    def check_references(self, observers):
        if self.compensate and self.observer not in {o.name for o in observers}:
            raise ConfigError(f"controller: observer {self.observer!r} is not in the scenario")

    def command(self, t, y, estimates, out):
        fhat = estimates[self.observer].faults["f"] if self.observer in estimates else 0.0
        out[0] = self.kp * (self.setpoint - y[0]) - self.kd * y[1] - (fhat if self.compensate else 0.0)
        self.signals["fault_estimate"] = fhat


@pytest.fixture(scope="module", autouse=True)
def cart_kinds():
    register_plant("test_cart")(CartMujoco)
    register_plant("test_cart")(CartNominal)
    register_observer("test_cart_luenberger", plant="test_cart", keys={"poles"})(_build_observer)
    register_controller("test_cart_pd", ftc_modes=("none", "compensate"))(
        lambda spec, where, context: CartPD(spec, where, context.ftc))
    yield
    PLANT_CLASSES.pop(("test_cart", "mujoco"))
    PLANT_CLASSES.pop(("test_cart", "nominal"))
    OBSERVERS.pop("test_cart_luenberger")
    CONTROLLERS.pop("test_cart_pd")


@pytest.mark.parametrize("plant_kind", ["mujoco", "nominal"])
def test_the_cart_scenario_runs_end_to_end(plant_kind, tmp_path):
    from mjfault.pipeline import run_and_write
    from mjfault.record import read_npz

    scenario = load_scenario(str(HERE / "cart.toml"))
    result = run_scenario(scenario, plant_kind)
    assert result.status == "ok"
    t, fhat = result.t, result.faults_est["lo/f"]
    # error poles 0.80-0.84 at 10 ms settle in ~0.3 s: the mean over t >= 3 s is the 2 N bias to
    # 2e-7 N (measured, both plants), and before the fault |f^| <= 1.2e-3 N (MuJoCo's Euler step
    # is not the design model's exact one); 1e-2 N leaves room for another machine's round-off
    assert abs(fhat[t >= 3.0].mean() - 2.0) < 1e-2
    assert np.abs(fhat[(t > 0.5) & (t < 2.0)]).max() < 1e-2
    # compensated, the cart settles where it would without the fault, kp sp / (kp + k) = 0.08 m;
    # uncompensated, (kp sp + f) / (kp + k) = 0.088 m (both measured to 5e-10 m)
    assert abs(result.state[-1, 0] - 0.08) < 1e-4
    uncompensated = run_scenario(load_scenario(str(HERE / "cart.toml"), ["ftc='none'"]), plant_kind)
    assert abs(uncompensated.state[-1, 0] - 0.088) < 1e-4
    _, doc, paths, error = run_and_write(scenario, plant_kind, tmp_path, None)
    # the metrics come from the run like a shipped scenario's: NRMSE over [0.5, 4] s measured
    # 0.135, nearly all of it the ~0.3 s of settling after the step at 2 s
    assert error is None and 0.05 < doc["faults"]["lo/f"]["nrmse"] < 0.2
    back = read_npz(paths["npz"])
    assert back.faults_est["lo/f"].tobytes() == fhat.tobytes()
    assert back.units["estimate"]["lo/f"] == "N"  # from the observer's design model


def test_its_keys_are_checked_like_a_builtin():
    with pytest.raises(ConfigError, match="poles"):
        run_scenario(load_scenario(str(HERE / "cart.toml"), ["observers.0.poles=[1.5, 0.1, 0.2]"]), "nominal")
    with pytest.raises(ConfigError, match="bogus"):
        run_scenario(load_scenario(str(HERE / "cart.toml"), ["observers.0.bogus=1"]), "nominal")
    with pytest.raises(ConfigError, match="observer kind 'test_cart_luenberger' is for plant 'test_cart'"):
        run_scenario(load_scenario("flexible-link-healthy", [
            "observers=[{name='lo', kind='test_cart_luenberger'}]", "metrics={}"]), "nominal")


@pytest.mark.parametrize("kind", ["mujoco", "nominal"])
def test_the_contracts_hold_for_the_new_plant(kind):
    plant = make_plant("test_cart", kind, None)
    contracts.test_plant_names_its_signals_with_units(plant)
    contracts.test_linearize_is_a_named_model_and_leaves_the_simulation_alone(plant)
    contracts.test_output_matrix_is_the_finite_difference_of_outputs(plant)
    contracts.test_one_physics_step_follows_the_linearization(plant)
    contracts.test_reset_is_deterministic(plant)
    if kind == "mujoco":
        contracts.test_mjcf_elements_are_all_named(plant)
    lin, model = plant.linearize(), design_model()
    np.testing.assert_allclose(lin.A, model.A, atol=1e-6)
    np.testing.assert_allclose(lin.B, model.B, atol=1e-6)
