"""What a controller is, and where each kind registers itself.

A controller kind is a module that defines a :class:`Controller` subclass and registers a
factory for it with :func:`register_controller` (the kind's name, the FTC modes it takes).
The runner, the config and the CLI only look kinds up here (:func:`make_controller`,
:func:`ftc_modes`): a new controller, in the package or in a user's module, touches no
other file. The built-in kinds register when ``mjfault.control`` is imported.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mjfault.errors import ConfigError


class Controller(ABC):
    """The interface the runner drives, once per control period.

    To implement (abstract): :meth:`command`; the others default to doing nothing.

    * ``bind(control_dt)``: the control period, once, before the run.
    * ``check_references(observers)``: the built observers, once; raise ConfigError if a
      named observer, estimate or residual is missing (before any run starts).
    * ``reset()``: back to the initial state (each run).
    * ``command(t, y, estimates, out)``: write the commanded inputs into ``out`` from the
      measured outputs ``y`` and ``estimates`` (observer name -> its current estimates).
    * ``signals``: name -> current value of internal signals worth recording (optional).
    * ``reference``: ``t -> value`` of the reference the tracking metrics score a state
      against, or None (optional).
    """

    signals: dict[str, float] = {}
    reference = None

    def bind(self, control_dt: float) -> None:
        pass

    def check_references(self, observers) -> None:
        pass

    def reset(self) -> None:
        pass

    @classmethod
    def rows(cls, controllers, times):
        """The batched engine's form of N runs' controllers (instances of this class, bound and
        reset) over the control instants ``times``: an object with ``command(k, t, Y, estimates,
        out)`` over (N, .) arrays (``estimates``: observer name -> EstimateRows) and ``signals``
        (name -> (N,) array), computing row by row, bit for bit, what each instance computes;
        or a string saying why there is none (the batch then runs its control instants run by
        run)."""
        return f"controller kind {getattr(cls, 'kind', cls.__name__)} has no batched form"

    @abstractmethod
    def command(self, t: float, y: np.ndarray, estimates, out: np.ndarray) -> None:
        """The commanded inputs into ``out``."""


# factory(spec, where, input_names, output_names, ftc, plant_kind) -> Controller
Factory = Callable[[dict, str, tuple, tuple, object, str], Controller]


@dataclass(frozen=True)
class ControllerKind:
    factory: Factory
    ftc_modes: tuple  # the scenario's top-level ftc values it takes ("none" first)


CONTROLLERS: dict[str, ControllerKind] = {}


def register_controller(kind: str, ftc_modes: tuple = ("none",)):
    """Decorator of a factory ``(spec, where, input_names, output_names, ftc, plant_kind)``."""
    def register(factory: Factory) -> Factory:
        if kind in CONTROLLERS:
            raise ValueError(f"controller kind {kind!r} is registered twice")
        CONTROLLERS[kind] = ControllerKind(factory, tuple(ftc_modes))
        return factory

    return register


def ftc_modes() -> tuple:
    """Every registered controller's FTC modes: the names in order, then false and true."""
    names = [m for k in CONTROLLERS.values() for m in k.ftc_modes if not isinstance(m, bool)]
    bools = any(isinstance(m, bool) for k in CONTROLLERS.values() for m in k.ftc_modes)
    return (*dict.fromkeys(names), *((False, True) if bools else ()))


def make_controller(spec: dict, where: str, input_names: tuple[str, ...],
                    output_names: tuple[str, ...] = (), ftc="none", plant_kind: str = "mujoco"):
    """The scenario's controller; ``ftc`` is the scenario's top-level FTC mode; ``plant_kind``
    resolves values given per plant kind (kind 'car_4ws': its diagnosis thresholds)."""
    kinds = ", ".join(CONTROLLERS)
    if "kind" not in spec:
        raise ConfigError(f"{where}: key 'controller.kind' is missing; allowed: {kinds}")
    kind = spec["kind"]
    if not isinstance(kind, str) or kind not in CONTROLLERS:
        raise ConfigError(f"{where}: key 'controller.kind' = {kind!r}; allowed: {kinds}")
    modes = CONTROLLERS[kind].ftc_modes
    if isinstance(ftc, bool) and not any(m is ftc for m in modes):
        switches = ", ".join(repr(k) for k, c in CONTROLLERS.items()
                             if any(isinstance(m, bool) for m in c.ftc_modes))
        raise ConfigError(f"{where}: ftc = {str(ftc).lower()}: true/false is the switch of kind "
                          f"{switches}; kind {kind!r} takes a mode name")
    if modes == ("none",) and ftc != "none":
        raise ConfigError(f"{where}: key 'ftc' = {ftc!r}: controller kind {kind!r} has no FTC modes; "
                          "allowed: 'none' (or a controller that takes the mode)")
    controller = CONTROLLERS[kind].factory(spec, where, tuple(input_names), tuple(output_names), ftc,
                                           plant_kind)
    if not isinstance(controller, Controller):
        raise TypeError(f"controller kind {kind!r}: its factory returned a {type(controller).__name__}, "
                        "not a mjfault.control.Controller")
    return controller
