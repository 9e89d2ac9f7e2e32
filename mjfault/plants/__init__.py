"""The plants: one module per plant (same name as its ``models/<plant>/`` folder).

``make_plant(plant_name, kind, physics_dt, **options)`` builds the true MuJoCo
plant (``kind="mujoco"``) or the paper's nominal ODE plant (``kind="nominal"``).
Plant modules are imported on first use, so a broken or slow-to-import plant
does not affect the others.
"""

from __future__ import annotations

import importlib
import inspect

from mjfault.errors import ConfigError
from mjfault.kinds import PLANT_KINDS

from .base import Plant

__all__ = ["PLANT_NAMES", "PLANT_KINDS", "make_plant", "plant_class", "Plant"]

# plant name -> (module, {kind: class name})
_REGISTRY: dict[str, tuple[str, dict[str, str]]] = {
    "flexible_link": ("mjfault.plants.flexible_link",
                      {"mujoco": "FlexibleLinkMujoco", "nominal": "FlexibleLinkNominal"}),
    "hydraulic_slider": ("mjfault.plants.hydraulic_slider", {"mujoco": "HydraulicSliderMujoco", "nominal": "HydraulicSliderNominal"}),
    "uav_longitudinal": ("mjfault.plants.uav_longitudinal", {"mujoco": "UavLongitudinalMujoco", "nominal": "UavLongitudinalNominal"}),
    "bicycle_car": ("mjfault.plants.bicycle_car", {"mujoco": "BicycleCarMujoco", "nominal": "BicycleCarNominal"}),
}
PLANT_NAMES = tuple(_REGISTRY)


def plant_class(plant_name: str, kind: str) -> type[Plant]:
    """The class ``make_plant`` would instantiate, or ConfigError naming what is allowed."""
    if plant_name not in _REGISTRY:
        raise ConfigError(f"plant = {plant_name!r}; allowed: {', '.join(PLANT_NAMES)}")
    module, classes = _REGISTRY[plant_name]
    if kind not in classes:
        raise ConfigError(f"plant {plant_name!r}: kind = {kind!r}; allowed: {', '.join(classes)}")
    return getattr(importlib.import_module(module), classes[kind])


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
