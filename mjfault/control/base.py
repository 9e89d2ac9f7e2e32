"""What a controller is, and where each kind registers itself.

A controller kind is a module that defines a :class:`Controller` subclass and registers a
factory for it with :func:`register_controller` (the kind's name, the FTC modes it takes).
The runner, the config and the CLI only look kinds up here (:func:`make_controller`,
:func:`ftc_modes`): a new controller, in the package or in a user's module, touches no
other file. The built-in kinds are the modules of this package, loaded on the first lookup.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mjfault.errors import ConfigError
from mjfault.registry import Registry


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


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is built from besides its table: the plant's input and output names,
    the scenario's FTC mode and the plant kind (which resolves values given per kind). Never the
    plant itself (the wall: mjfault.sim.wall)."""

    input_names: tuple[str, ...]
    output_names: tuple[str, ...] = ()
    ftc: object = "none"
    plant_kind: str = "mujoco"


# factory(spec, where, context) -> Controller, as an observer's build(spec, where, context)
Factory = Callable[[dict, str, ControllerContext], Controller]


@dataclass(frozen=True)
class ControllerKind:
    factory: Factory
    ftc_modes: tuple  # the scenario's top-level ftc values it takes ("none" first)


CONTROLLERS = Registry("controller kind", "mjfault.control")


def register_controller(kind: str, ftc_modes: tuple = ("none",)):
    """Decorator of a factory ``(spec, where, context)`` (context: :class:`ControllerContext`)."""
    return CONTROLLERS.register(kind, lambda factory: ControllerKind(factory, tuple(ftc_modes)))


def ftc_modes() -> tuple:
    """Every registered controller's FTC modes: the names in order, then false and true."""
    CONTROLLERS.load()
    names = [m for k in CONTROLLERS.values() for m in k.ftc_modes if not isinstance(m, bool)]
    bools = any(isinstance(m, bool) for k in CONTROLLERS.values() for m in k.ftc_modes)
    return (*dict.fromkeys(names), *((False, True) if bools else ()))


def make_controller(spec: dict, where: str, context: ControllerContext):
    """The scenario's controller; ``context.ftc`` is the scenario's top-level FTC mode."""
    CONTROLLERS.load()
    ftc = context.ftc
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
    controller = CONTROLLERS[kind].factory(spec, where, context)
    if not isinstance(controller, Controller):
        raise TypeError(f"controller kind {kind!r}: its factory returned a {type(controller).__name__}, "
                        "not a mjfault.control.Controller")
    return controller
