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

from mjfault.errors import ConfigError


class OpenLoop:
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

    def bind(self, control_dt: float) -> None:
        pass

    def check_references(self, observers) -> None:
        pass

    def reset(self) -> None:
        pass

    def command(self, t: float, y: np.ndarray, estimates, out: np.ndarray) -> None:
        out[:] = 0.0
        for index, profile in self._profiles:
            out[index] = profile(t)


def make_controller(spec: dict, where: str, input_names: tuple[str, ...],
                    output_names: tuple[str, ...] = (), ftc="none", plant_kind: str = "mujoco"):
    """The scenario's controller; ``ftc`` is the scenario's top-level FTC mode; ``plant_kind``
    resolves values given per plant kind (kind 'car_4ws': its diagnosis thresholds)."""
    kinds = "none, open_loop, pid, uav_smc, lane_keeping, car_4ws"
    if "kind" not in spec:
        raise ConfigError(f"{where}: key 'controller.kind' is missing; allowed: {kinds}")
    kind = spec["kind"]
    if isinstance(ftc, bool) and kind != "lane_keeping":
        raise ConfigError(f"{where}: ftc = {str(ftc).lower()}: true/false is the switch of kind "
                          f"'lane_keeping'; kind {kind!r} takes a mode name")
    if kind in ("none", "open_loop") and ftc != "none":
        raise ConfigError(f"{where}: key 'ftc' = {ftc!r}: controller kind {kind!r} has no FTC modes; "
                          "allowed: 'none' (or a controller that takes the mode)")
    if kind == "none":
        unknown = sorted(set(spec) - {"kind"})
        if unknown:
            raise ConfigError(f"{where}: unknown key 'controller.{unknown[0]}' for kind 'none'; "
                              "allowed: kind")
        return OpenLoop({"kind": "none"}, where, input_names)
    if kind == "open_loop":
        return OpenLoop(spec, where, input_names)
    if kind == "pid":
        from mjfault.control.pid import PID

        return PID(spec, where, tuple(input_names), tuple(output_names), ftc=ftc)
    if kind == "uav_smc":
        from mjfault.control.uav_smc import UavSMC

        return UavSMC(spec, where, tuple(input_names), tuple(output_names), ftc=ftc)
    if kind == "lane_keeping":
        from mjfault.control.lane_keeping import LaneKeepingController

        return LaneKeepingController(spec, where, tuple(input_names), tuple(output_names), ftc=ftc)
    if kind == "car_4ws":
        from mjfault.control.car_4ws import Car4WSController

        return Car4WSController(spec, where, tuple(input_names), tuple(output_names), ftc=ftc,
                                plant_kind=plant_kind)
    raise ConfigError(f"{where}: key 'controller.kind' = {kind!r}; allowed: {kinds}")
