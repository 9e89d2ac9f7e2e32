"""Where each fault kind registers itself: one table per port (``actuator``, ``sensor``,
``parameter``), filled by :func:`register_fault` in the module that defines the kind.

A fault class may serve several kinds and ports (``Bias`` is an actuator and a sensor bias;
``Freeze`` is the actuator ``lock`` and the sensor ``stuck``).
"""

from __future__ import annotations

from mjfault.registry import Registry

__all__ = ["PORTS", "register_fault"]

# port -> fault kind -> class
PORTS: dict[str, Registry] = {port: Registry(f"{port} fault kind") for port in ("actuator", "sensor", "parameter")}


def register_fault(port: str, kind: str):
    """Class decorator: ``cls`` is fault ``kind`` on ``port``."""
    if port not in PORTS:
        raise ValueError(f"fault port {port!r}; allowed: {', '.join(PORTS)}")
    return PORTS[port].register(kind)
