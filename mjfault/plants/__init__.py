"""The plants: one module per plant (same name as its ``models/<plant>/`` folder).

``make_plant(plant_name, kind, physics_dt, **options)`` builds the true MuJoCo plant
(``kind="mujoco"``) or the paper's nominal ODE plant (``kind="nominal"``). Each plant class
registers itself where it is defined (:func:`~mjfault.plants.base.register_plant`); the
built-in ones are the modules of this package, imported on the first lookup, and a plant
defined elsewhere registers when its module is imported.
"""

from __future__ import annotations

import inspect

from mjfault.errors import ConfigError
from mjfault.kinds import PLANT_KINDS

from .base import MujocoPlant, Plant, plants, register_plant

__all__ = ["PLANT_KINDS", "MujocoPlant", "Plant", "make_plant", "plant_class", "plant_names",
           "plants", "register_plant"]


def plant_names() -> tuple[str, ...]:
    """Every registered plant's name, sorted."""
    return tuple(sorted(plants()))


def plant_class(plant_name: str, kind: str) -> type[Plant]:
    """The class ``make_plant`` would instantiate, or ConfigError naming what is allowed."""
    registered = plants()
    if plant_name not in registered:
        raise ConfigError(f"plant = {plant_name!r}; allowed: {', '.join(plant_names())}")
    classes = registered[plant_name]
    if kind not in classes:
        raise ConfigError(f"plant {plant_name!r}: kind = {kind!r}; allowed: "
                          f"{', '.join(k for k in PLANT_KINDS if k in classes)}")
    return classes[kind]


def make_plant(plant_name: str, kind: str, physics_dt: float | None, **options) -> Plant:
    """Build plant ``plant_name`` of ``kind``; ``options`` are the class's keyword arguments.

    ``physics_dt=None`` keeps the model's own step (the MJCF ``timestep``).
    """
    cls = plant_class(plant_name, kind)
    allowed = [p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "physics_dt")]
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ConfigError(f"plant {plant_name!r} ({kind}): unknown option(s) {', '.join(unknown)}; "
                          f"allowed: {', '.join(allowed) or 'none'}")
    return cls(physics_dt=physics_dt, **options)
