"""Content hashes: one exact encoding of numbers, arrays, containers and dataclasses.

A leaf shared by the design cache (synthesis), the run ids and code fingerprints (pipeline) and
the threshold files (thresholds). Floats are hashed by their hex form, so two values hash
equal exactly when they are the same double.
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

__all__ = ["fingerprint"]


def _canon(obj, h) -> None:
    """Feed an unambiguous encoding of ``obj`` to the hash ``h``."""
    if obj is None or isinstance(obj, (bool, str)):
        h.update(repr((type(obj).__name__, obj)).encode())
    elif isinstance(obj, (int, np.integer)):
        h.update(f"i{int(obj)};".encode())
    elif isinstance(obj, (float, np.floating)):
        h.update(f"f{float(obj).hex()};".encode())
    elif isinstance(obj, complex):
        h.update(f"c{obj.real.hex()},{obj.imag.hex()};".encode())
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        if a.dtype == object:
            raise TypeError("object arrays cannot be fingerprinted")
        h.update(f"a{a.dtype.str}{a.shape};".encode())
        h.update(a.tobytes())
    elif isinstance(obj, (tuple, list)):
        h.update(f"{type(obj).__name__}{len(obj)}(".encode())
        for item in obj:
            _canon(item, h)
        h.update(b")")
    elif isinstance(obj, dict):
        h.update(f"d{len(obj)}(".encode())
        for key in sorted(obj, key=repr):
            _canon(key, h)
            _canon(obj[key], h)
        h.update(b")")
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(f"D{type(obj).__module__}.{type(obj).__qualname__}(".encode())
        for f in dataclasses.fields(obj):
            h.update(f.name.encode())
            _canon(getattr(obj, f.name), h)
        h.update(b")")
    else:
        raise TypeError(f"cannot fingerprint a {type(obj).__name__}")


def fingerprint(*objs) -> str:
    """SHA-256 (hex) of an exact encoding of numbers, arrays, containers and dataclasses."""
    h = hashlib.sha256()
    for obj in objs:
        _canon(obj, h)
    return h.hexdigest()
