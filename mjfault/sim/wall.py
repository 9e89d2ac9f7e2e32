"""The run-time half of the wall: nothing an observer or a controller holds reaches the true plant.

The import half is a test (``tests/test_wall.py``): no module of ``observers/``, ``synthesis/``,
``control/`` or ``design_models/`` can import a plant or mujoco. What it cannot see is an object
handed over at run time (a context, an option, a measurement) that carries a plant inside: the
way safe-control-gym's controllers once used the true mass. So every Session walks what its
observers and its controller hold once they are built (their attributes, containers, closures,
bound methods, partials), and refuses a plant object, an ``MjModel`` or an ``MjData`` anywhere
in it, naming the path.

The walk does not follow a function's globals, classes or modules (code, not data handed over)
nor numba's dispatchers; numeric arrays end it.
"""

from __future__ import annotations

import dataclasses
import functools
import types

import numpy as np

from mjfault.errors import ConfigError

__all__ = ["check_wall", "reaching"]

_LEAVES = (type(None), bool, int, float, complex, str, bytes, bytearray, range, np.generic,
           types.ModuleType, type, types.BuiltinFunctionType, types.CodeType)
_MAX_OBJECTS = 200_000  # a guard against pathological graphs; the shipped observers hold ~1e3


def _forbidden() -> tuple[type, ...]:
    import mujoco

    from mjfault.plants.base import Plant

    return (Plant, mujoco.MjModel, mujoco.MjData)


def _children(obj):
    """(label suffix, child) pairs of ``obj``: what it holds as data."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield f"[{k!r}]", k
            yield f"[{k!r}]", v
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield f"[{i}]", v
    elif isinstance(obj, (set, frozenset)):
        for v in obj:
            yield "{...}", v
    elif isinstance(obj, np.ndarray):
        if obj.dtype == object:
            for i, v in enumerate(obj.reshape(-1)):
                yield f".flat[{i}]", v
    elif isinstance(obj, types.FunctionType):
        for i, cell in enumerate(obj.__closure__ or ()):
            try:
                yield f".__closure__[{i}]", cell.cell_contents
            except ValueError:  # an empty cell
                pass
        yield ".__defaults__", obj.__defaults__
        yield ".__kwdefaults__", obj.__kwdefaults__
    elif isinstance(obj, types.MethodType):
        yield ".__self__", obj.__self__
        yield ".__func__", obj.__func__
    elif isinstance(obj, functools.partial):
        yield ".func", obj.func
        yield ".args", obj.args
        yield ".keywords", obj.keywords
    else:
        if dataclasses.is_dataclass(obj) and not hasattr(obj, "__dict__"):
            for f in dataclasses.fields(obj):
                yield f".{f.name}", getattr(obj, f.name, None)
        for name, v in getattr(obj, "__dict__", {}).items():
            yield f".{name}", v
        for cls in type(obj).__mro__:
            for name in getattr(cls, "__slots__", ()):
                if name not in ("__dict__", "__weakref__") and hasattr(obj, name):
                    yield f".{name}", getattr(obj, name)


def reaching(obj, label: str) -> str | None:
    """The path (``label`` then attributes and keys) from ``obj`` to a true plant, an MjModel
    or an MjData, or None when nothing it holds reaches one."""
    forbidden = _forbidden()
    seen: set[int] = set()
    stack = [(label, obj)]
    while stack:
        path, here = stack.pop()
        if isinstance(here, forbidden):
            return path
        if isinstance(here, _LEAVES) or id(here) in seen or type(here).__module__.startswith("numba"):
            continue
        seen.add(id(here))
        if len(seen) > _MAX_OBJECTS:
            raise ConfigError(f"{label}: holds more than {_MAX_OBJECTS} objects; the wall check cannot walk it")
        stack.extend((path + suffix, child) for suffix, child in reversed(list(_children(here))))
    return None


def check_wall(obj, label: str) -> None:
    """ConfigError when ``obj`` reaches the true plant (:func:`reaching`)."""
    path = reaching(obj, label)
    if path is not None:
        raise ConfigError(f"{path} reaches the true plant (a {type(_at(obj, label, path)).__name__}); "
                          "observers and controllers may know the design model and the measurements only")


def _at(obj, label: str, path: str):
    """The object at ``path`` (for the error's type name): walked again, cheaply, to it."""
    stack = [(label, obj)]
    seen: set[int] = set()
    while stack:
        here_path, here = stack.pop()
        if here_path == path:
            return here
        if isinstance(here, _LEAVES) or id(here) in seen or not path.startswith(here_path):
            continue
        seen.add(id(here))
        stack.extend((here_path + s, c) for s, c in _children(here))
    return None
