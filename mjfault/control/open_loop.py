"""Open-loop excitation: each input channel follows a time profile.

Seed 004 does not say how its robot link was driven; an excitation keeps the
observer comparison free of a feedback loop that would hide estimation errors
(the estimates never act on the plant).

Scenario table::

    [controller]
    kind = "open_loop"
    [controller.inputs.motor]          # one table per commanded input channel
    kind = "expression"                # any profile of mjfault.faults.profiles
    expr = "2*sin(1.3*t) + 1.5*sin(3.1*t)"

Channels that are not listed are commanded 0. ``kind = "none"`` commands 0 on
every channel.
"""

from __future__ import annotations

import numpy as np

from mjfault.control.base import Controller, register_controller
from mjfault.errors import ConfigError


class OpenLoop(Controller):
    def __init__(self, spec: dict, where: str, input_names: tuple[str, ...]):
        from mjfault.faults.profiles import make_profile

        allowed = {"kind", "inputs"}
        unknown = sorted(set(spec) - allowed)
        if unknown:
            raise ConfigError(f"{where}: unknown key 'controller.{unknown[0]}'; allowed: inputs, kind")
        inputs = spec.get("inputs", {})
        if not isinstance(inputs, dict):
            raise ConfigError(f"{where}: 'controller.inputs' must be a table of profiles")
        self._profiles = []
        for channel, profile in inputs.items():
            if channel not in input_names:
                raise ConfigError(
                    f"{where}: controller.inputs.{channel}: unknown input channel {channel!r}; "
                    f"available: {', '.join(input_names)}"
                )
            self._profiles.append(
                (input_names.index(channel), make_profile(profile, f"{where}: controller.inputs.{channel}"))
            )
        self.nu = len(input_names)

    def command(self, t: float, y: np.ndarray, estimates, out: np.ndarray) -> None:
        out[:] = 0.0
        for index, profile in self._profiles:
            out[index] = profile(t)

    @classmethod
    def rows(cls, controllers, times):
        return OpenLoopRows(controllers, times)


class OpenLoopRows:
    """N runs' open-loop inputs: each profile sampled once over the run's instants."""

    def __init__(self, controllers, times):
        c0 = controllers[0]
        index = [i for i, _ in c0._profiles]
        if any([i for i, _ in c._profiles] != index for c in controllers):
            raise ConfigError("OpenLoop rows: the runs' controllers drive different inputs")
        self.index = index
        self.table = np.stack([np.stack([p.sample(times) for _, p in c._profiles], axis=1)
                               if c._profiles else np.zeros((len(times), 0)) for c in controllers], axis=1)
        self.signals = {}

    def command(self, k: int, t: float, Y, estimates, out) -> None:
        out[:] = 0.0
        for j, i in enumerate(self.index):
            out[:, i] = self.table[k, :, j]


@register_controller("none")
def _none(spec, where, context):
    unknown = sorted(set(spec) - {"kind"})
    if unknown:
        raise ConfigError(f"{where}: unknown key 'controller.{unknown[0]}' for kind 'none'; "
                          "allowed: kind")
    return OpenLoop({"kind": "none"}, where, context.input_names)


@register_controller("open_loop")
def _open_loop(spec, where, context):
    return OpenLoop(spec, where, context.input_names)
