"""Fault models at the three ports: actuator, sensor, parameter.

A fault table in a scenario (``[[faults]]``) becomes one fault object through
:func:`make_fault`; :class:`FaultInjector` holds all of a run's faults and is
what the runner calls once per control step. The kinds, their keys and
formulas are documented in the modules:

* :mod:`mjfault.faults.profiles` -- time profiles f(t) (step, ramp, sine,
  expression, piecewise, ...)
* :mod:`mjfault.faults.actuator` -- actuator kinds and the shared base classes
* :mod:`mjfault.faults.sensor` -- sensor kinds (noise is a sensor fault)
* :mod:`mjfault.faults.parameter` -- model fields changed at a time
* :mod:`mjfault.faults.injector` -- the common keys, random streams, the injector
* :mod:`mjfault.faults.registry` -- where each kind registers (``register_fault(port, kind)``)
"""

from .actuator import ACTUATOR_KINDS, ChannelFault, Fault
from .injector import PLANT_KINDS, PORTS, FaultInjector, make_fault
from .parameter import PARAMETER_KINDS, ParameterAccess, ParameterFault
from .profiles import PROFILE_KINDS, Profile, compile_expression, make_profile
from .registry import register_fault
from .sensor import SENSOR_KINDS

__all__ = [
    "ACTUATOR_KINDS", "SENSOR_KINDS", "PARAMETER_KINDS", "PROFILE_KINDS",
    "PORTS", "PLANT_KINDS", "Fault", "ChannelFault", "ParameterFault", "ParameterAccess",
    "Profile", "FaultInjector", "make_fault", "make_profile", "compile_expression", "register_fault",
]
