"""Where each fault kind registers itself: one table per port (``actuator``, ``sensor``,
``parameter``), filled by :func:`register_fault` in the module that defines the kind.

A fault class may serve several kinds and ports (``Bias`` is an actuator and a sensor bias;
``Freeze`` is the actuator ``lock`` and the sensor ``stuck``).
"""

from __future__ import annotations

from mjfault.registry import Registry

__all__ = ["COMMON_KEYS", "PORTS", "register_fault"]

# the keys every fault table has (mjfault.faults.injector; a channel kind also has channels and,
# where it uses them, weights); a kind's own keys are the rest
COMMON_KEYS = frozenset({"name", "port", "kind", "start", "end", "plants", "episode", "enabled", "shift", "scale"})

# port -> fault kind -> class
PORTS: dict[str, Registry] = {port: Registry(f"{port} fault kind") for port in ("actuator", "sensor", "parameter")}


def register_fault(port: str, kind: str):
    """Class decorator: ``cls`` is fault ``kind`` on ``port``.

    An actuator or sensor kind is a :class:`~mjfault.faults.actuator.ChannelFault` subclass with
    ``keys`` (its own table keys), ``required`` (those it needs), ``uses_weights`` and
    ``_act(signal, t) -> true value`` (the formula, in place on its channels of ``signal``); a
    parameter kind a :class:`~mjfault.faults.parameter.ParameterFault` subclass with
    ``value_key`` and ``_new_value(original)``. What is missing is a one-line error here, at
    registration, not at a run.
    """
    if port not in PORTS:
        raise ValueError(f"register_fault: port = {port!r}; allowed: {', '.join(PORTS)}")
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"register_fault({port!r}): kind = {kind!r}; allowed: a non-empty name")

    def register(cls):
        _check_fault_class(port, kind, cls)
        PORTS[port].add(kind, cls)
        return cls

    return register


def _check_fault_class(port: str, kind: str, cls) -> None:
    from .actuator import ChannelFault
    from .parameter import ParameterFault

    base = ParameterFault if port == "parameter" else ChannelFault
    where = f"register_fault({port!r}, {kind!r})"
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ValueError(f"{where}: {cls!r} is not a subclass of mjfault.faults.{base.__name__}")
    keys = cls.keys
    if not isinstance(keys, frozenset) or not all(isinstance(k, str) for k in keys):
        raise ValueError(f"{where}: {cls.__name__}.keys = {keys!r}; allowed: a frozenset of key names")
    taken = keys & (COMMON_KEYS | {"channels", "weights"})
    if taken:
        raise ValueError(f"{where}: {cls.__name__}.keys {sorted(taken)} are every fault's own keys")
    missing = [k for k in cls.required if k not in keys]
    if missing:
        raise ValueError(f"{where}: {cls.__name__}.required {missing} are not among its keys {sorted(keys)}")
    if base is ChannelFault and cls._act is ChannelFault._act and cls.apply in (ChannelFault.apply,
                                                                               ChannelFault._apply_recording):
        raise ValueError(f"{where}: {cls.__name__} defines no _act(signal, t) (its formula)")
    if base is ParameterFault and (not cls.value_key or cls._new_value is ParameterFault._new_value):
        raise ValueError(f"{where}: {cls.__name__} needs value_key and _new_value(original)")
