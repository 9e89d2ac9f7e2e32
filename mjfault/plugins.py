"""A researcher's own code as plugins: modules that register plants, observers, controllers and
fault kinds through the same registration as the shipped ones (:mod:`mjfault.registry`).

A plugin is a Python file (``my_observer.py``) or an importable module name (``mylab.observers``),
given with ``--plugin`` to ``mjfault run | sweep | calibrate | design`` or to :func:`load`, or an
installed distribution's entry point in the group ``mjfault.plugins`` (loaded by every command).
A sweep's workers (the process pool, Ray) load the same plugins before their cells; the code
fingerprint of each cell includes every loaded plugin's source, so a cell computed by another
version of a plugin runs again. A file plugin is loaded by its absolute path: a Ray cluster of
several machines needs the file at the same path on each.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import sys
from dataclasses import dataclass
from pathlib import Path

from mjfault.errors import ConfigError

__all__ = ["Plugin", "ENTRY_POINT_GROUP", "load", "load_entry_points", "loaded", "fingerprint"]

ENTRY_POINT_GROUP = "mjfault.plugins"


@dataclass(frozen=True)
class Plugin:
    spec: str  # what was asked for: an absolute file path or a module name
    module: str  # the module it was imported as
    source_hash: str  # sha256 of its source file ("" where it has none)


_LOADED: dict[str, Plugin] = {}
_ENTRY_POINTS_LOADED = False


def _source_hash(module) -> str:
    try:
        path = inspect.getsourcefile(module)
    except TypeError:  # a built-in or namespace module
        path = None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest() if path else ""


def _import_file(path: Path) -> str:
    name = f"mjfault_plugin_{path.stem}_{hashlib.sha256(str(path).encode()).hexdigest()[:8]}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"plugin {str(path)!r}: not a Python file")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # (its classes pickle by this name: the workers import it so too)
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return name


def _load_one(spec: str) -> Plugin:
    if not isinstance(spec, str) or not spec.strip():
        raise ConfigError(f"plugin {spec!r}; allowed: a .py file or an importable module name")
    is_file = spec.endswith(".py") or "/" in spec or "\\" in spec
    key = str(Path(spec).resolve()) if is_file else spec
    if key in _LOADED:
        return _LOADED[key]
    try:
        if is_file:
            path = Path(key)
            if not path.is_file():
                raise ConfigError(f"plugin {spec!r}: no such file")
            name = _import_file(path)
        else:
            name = importlib.import_module(spec).__name__
    except ConfigError:
        raise
    except ModuleNotFoundError as exc:
        raise ConfigError(f"plugin {spec!r}: {exc}; allowed: a .py file or an importable module name") from None
    except Exception as exc:  # the plugin's own error, or a second registration of a name
        detail = (str(exc).splitlines() or [""])[0][:300]
        raise ConfigError(f"plugin {spec!r}: {type(exc).__name__}: {detail}") from None
    plugin = Plugin(key, name, _source_hash(sys.modules[name]))
    _LOADED[key] = plugin
    return plugin


def load(specs) -> tuple[Plugin, ...]:
    """Import each plugin once (a file by its absolute path, a module by its name): its
    registrations take effect. One ConfigError naming the plugin for a missing file, an import
    error or a registration the registries refuse."""
    return tuple(_load_one(s) for s in specs)


def load_entry_points() -> tuple[Plugin, ...]:
    """Load the installed distributions' plugins (entry point group ``mjfault.plugins``), once."""
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return ()
    _ENTRY_POINTS_LOADED = True
    out = []
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as exc:
            detail = (str(exc).splitlines() or [""])[0][:300]
            raise ConfigError(f"plugin entry point {ep.name!r} ({ep.value}): {type(exc).__name__}: {detail}") from None
        module = ep.value.partition(":")[0]
        plugin = Plugin(module, module, _source_hash(sys.modules[module]))
        _LOADED.setdefault(module, plugin)
        out.append(plugin)
    return tuple(out)


def loaded() -> tuple[str, ...]:
    """The specs of every plugin loaded in this process, in load order (what a sweep hands its
    workers)."""
    return tuple(_LOADED)


def fingerprint() -> str:
    """A hash of the loaded plugins' names and sources ("" for none): part of a cell's code
    fingerprint."""
    if not _LOADED:
        return ""
    h = hashlib.sha256()
    for key in sorted(_LOADED):
        h.update(f"{key}\0{_LOADED[key].source_hash}\0".encode())
    return h.hexdigest()[:16]
