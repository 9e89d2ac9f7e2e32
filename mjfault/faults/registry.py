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
COMMON_KEYS = frozenset({"name", "port", "kind", "start", "end", "plants", "episode", "enabled", "shift", "scale",
                         "trigger"})

# port -> fault kind -> class
PORTS: dict[str, Registry] = {port: Registry(f"{port} fault kind") for port in ("actuator", "sensor", "parameter")}


def register_fault(port: str, kind: str):
    """Class decorator: ``cls`` is fault ``kind`` on ``port``.

    An actuator or sensor kind is a :class:`~mjfault.faults.actuator.ChannelFault` subclass with
    ``keys`` (its own table keys), ``required`` (those it needs), ``uses_weights`` and
    ``_act(signal, t) -> true value`` (the formula, in place on its channels of ``signal``); a
    parameter kind a :class:`~mjfault.faults.parameter.ParameterFault` subclass with
    ``value_key`` and ``_new_value(original)``. What is missing is a one-line error here, at
    registration, not at a run. A kind that keeps state from its onset (``lock`` holds the value
    it saw there) forgets it in ``restart()``, which a re-armed trigger calls at each new episode.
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


def _base(cls, module: str, name: str):
    """The class ``module.name`` among ``cls``'s bases, or None (by name: this table is below the
    modules that define the fault classes and imports none of them)."""
    return next((c for c in getattr(cls, "__mro__", ()) if c.__module__ == module and c.__name__ == name), None)


def _defines(cls, attribute: str, base) -> bool:
    """Whether ``cls`` or a class between it and ``base`` defines ``attribute``."""
    for c in cls.__mro__:
        if c is base:
            return False
        if attribute in vars(c):
            return True
    return False


def _check_fault_class(port: str, kind: str, cls) -> None:
    base_name, module = (("ParameterFault", "mjfault.faults.parameter") if port == "parameter"
                         else ("ChannelFault", "mjfault.faults.actuator"))
    where = f"register_fault({port!r}, {kind!r})"
    base = _base(cls, module, base_name) if isinstance(cls, type) else None
    if base is None:
        raise ValueError(f"{where}: {cls!r} is not a subclass of mjfault.faults.{base_name}")
    keys = cls.keys
    if not isinstance(keys, frozenset) or not all(isinstance(k, str) for k in keys):
        raise ValueError(f"{where}: {cls.__name__}.keys = {keys!r}; allowed: a frozenset of key names")
    taken = keys & (COMMON_KEYS | {"channels", "weights"})
    if taken:
        raise ValueError(f"{where}: {cls.__name__}.keys {sorted(taken)} are every fault's own keys")
    missing = [k for k in cls.required if k not in keys]
    if missing:
        raise ValueError(f"{where}: {cls.__name__}.required {missing} are not among its keys {sorted(keys)}")
    # (ChannelFault.__init_subclass__ gives every subclass one of its two apply templates: a kind
    # writes _act, or an apply of its own)
    own_apply = port != "parameter" and cls.apply not in (base.apply, base._apply_recording)
    if port != "parameter" and not (_defines(cls, "_act", base) or own_apply):
        raise ValueError(f"{where}: {cls.__name__} defines no _act(signal, t) (its formula)")
    if port == "parameter" and (not cls.value_key or not _defines(cls, "_new_value", base)):
        raise ValueError(f"{where}: {cls.__name__} needs value_key and _new_value(original)")
