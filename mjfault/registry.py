"""The one way a kind of thing is registered: plants, observers, controllers, faults and envs.

A :class:`Registry` is a name -> entry table filled where each entry is defined (a decorator or
``add`` in the defining module). ``load()`` imports every module of the registry's package once,
so the built-in entries are there on the first lookup; an entry defined elsewhere (a user's
module, ``tests/``) registers when its module is imported. Registering a name twice is an
error, never a silent replacement. A leaf: it imports nothing of mjfault.
"""

from __future__ import annotations

import importlib
import pkgutil
from typing import Any

__all__ = ["Registry"]


class Registry(dict):
    """``what`` names the kind of entry in messages ("controller kind"); ``package`` is the
    dotted package whose modules hold the built-in entries (None: nothing to load)."""

    def __init__(self, what: str, package: str | None = None):
        super().__init__()
        self.what = what
        self.package = package
        self._loaded = package is None

    def add(self, name: Any, entry: Any) -> Any:
        if dict.__contains__(self, name):
            raise ValueError(f"{self.what} {name!r} is registered twice")
        dict.__setitem__(self, name, entry)
        return entry

    def register(self, name: Any, make=None):
        """Decorator: registers ``make(obj)`` (default: the object itself) under ``name``."""
        def register(obj):
            self.add(name, obj if make is None else make(obj))
            return obj

        return register

    def load(self) -> "Registry":
        """Import the package's modules (once): the built-in entries register themselves."""
        if not self._loaded:
            self._loaded = True
            package = importlib.import_module(self.package)
            for info in pkgutil.iter_modules(package.__path__):
                importlib.import_module(f"{self.package}.{info.name}")
        return self
