"""The two plant kinds every scenario runs on, and values given per kind. A leaf module."""

from collections.abc import Mapping

PLANT_KINDS = ("mujoco", "nominal")


def per_plant_value(value, plant_kind: str):
    """A scenario value given once, or as a table {mujoco = ..., nominal = ...} (a detection
    threshold set by each plant's own healthy runs): the value for ``plant_kind``."""
    return value[plant_kind] if isinstance(value, Mapping) else value


def mode_label(mode) -> str:
    """An FTC mode as a JSON key: names as they are, booleans as "true"/"false"."""
    return str(mode).lower() if isinstance(mode, bool) else str(mode)
