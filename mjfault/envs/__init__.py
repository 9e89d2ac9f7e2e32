"""gymnasium environments: one per plant, registered under ``mjfault/`` on import.

>>> import gymnasium as gym
>>> import mjfault.envs  # registers the ids below
>>> env = gym.make("mjfault/HydraulicSlider-v0", plant="nominal", observer_outputs=True)

Each id is a :class:`~mjfault.envs.env.FaultEnv` of a shipped scenario with a fault
distribution (:mod:`mjfault.envs.faults`), a tracking objective and a safe set (the scenario's
operating envelope, :mod:`mjfault.envelope`); every keyword
of ``FaultEnv`` can be passed to ``gym.make`` (``faults="scenario"`` runs the scenario's own
faults). ``gym.make_vec(id, n, vectorization_mode="vector_entry_point")`` (or
:class:`FaultVectorEnv`) runs n episodes on the batched engine. ``ENVS`` holds the table the
README prints.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym

from mjfault.errors import ConfigError
from mjfault.registry import Registry

from .env import FaultEnv, ScenarioController, Tracking
from .faults import FaultCandidate, FaultDistribution
from .recording import RecordEpisodes
from .vector import FaultVectorEnv

__all__ = ["ENVS", "FaultEnv", "FaultCandidate", "FaultDistribution", "FaultVectorEnv", "RecordEpisodes",
           "ScenarioController", "Tracking", "register_env", "register_envs", "make_env", "make_vector_env"]


@dataclass(frozen=True)
class EnvSpec:
    scenario: str
    faults: FaultDistribution
    tracking: Tracking | None  # None: the scenario's metrics.tracking
    outputs: tuple[str, ...] | None = None  # the sensors observed (None: all the plant's)


# Magnitudes: the ranges of the scenario's own faults (each scenario file gives their source);
# onsets inside each scenario's run, after its observers' start-up transients.
ENVS = Registry("environment id")


def register_env(env_id: str, spec: EnvSpec) -> EnvSpec:
    """Add ``mjfault/<env_id>`` (the table ``ENVS``, gymnasium's registry at ``register_envs``)."""
    return ENVS.add(env_id, spec)


register_env("HydraulicSlider-v0", EnvSpec(
    "hydraulic-slider-combined",
    FaultDistribution((FaultCandidate("fa", "actuator", ("load_pressure",), 5e3, 2.5e4),
                       FaultCandidate("fp", "sensor", ("position",), 2e-3, 6e-3),
                       FaultCandidate("fv", "sensor", ("velocity",), 2e-3, 6e-3)), onset=(1.0, 12.0)),
    None))
register_env("FlexibleLink-v0", EnvSpec(
    "flexible-link-paper",
    FaultDistribution((FaultCandidate("fa", "actuator", {"mujoco": ("motor",), "nominal": ("fault_input",)},
                                      0.2, 2.0),
                       FaultCandidate("fs", "sensor", {"mujoco": ("theta_m", "omega_l"),
                                                       "nominal": ("omega_m", "omega_l")}, 0.5, 1.5,
                                      weights=(0.1, 0.2))), onset=(1.0, 15.0)),
    Tracking("state", "theta_l", "healthy")))
register_env("Car4WS-v0", EnvSpec(
    "car-4ws-faults-apart-dry",
    FaultDistribution((FaultCandidate("f_front", "actuator", ("steer_front",), 0.005, 0.02),
                       FaultCandidate("f_rear", "actuator", ("steer_rear",), 0.003, 0.01)), onset=(1.0, 7.0)),
    None, ("yaw_rate", "side_slip")))  # seed 002 measures these two only
register_env("CarLaneKeeping-v0", EnvSpec(
    "car-lane-keeping-sensor-faults",
    FaultDistribution((FaultCandidate("f_psiL", "sensor", ("psi_L",), 0.3, 1.0),
                       FaultCandidate("f_yL", "sensor", ("y_L",), 0.2, 0.6)), onset=(0.5, 10.0)),
    None, ("side_slip", "yaw_rate", "psi_L", "y_L")))  # seed 001's measured outputs
register_env("UAVLongitudinal-v0", EnvSpec(
    "uav-model-1",
    FaultDistribution((FaultCandidate("F", "actuator", ("elevator",), 0.5, 2.0),), onset=(5.0, 20.0)),
    Tracking("output", "pitch", "healthy")))


def table_rows() -> list[str]:
    """The README's environment table, one markdown row per id (``tests/test_envs.py`` holds the
    README to it)."""
    rows = []
    for name, spec in ENVS.items():
        env = make_env(name)
        unit = env.units.get(env.tracking.name, "?")
        reference = {"controller": "the controller's reference", "zero": "0",
                     "healthy": "the fault-free run's"}[env.tracking.reference]
        actions = ", ".join(f"{a} [{lo:g}, {hi:g}] {env.units.get(a, '')}".rstrip()
                            for a, lo, hi in zip(env.action_names, env.action_space.low, env.action_space.high))
        rows.append(f"| `mjfault/{name}` | `{spec.scenario}` | {', '.join(env.observed_outputs)} | {actions} | "
                    f"{env.tracking.signal} {env.tracking.name} [{unit}] - {reference}; cap {env.error_cap:g} | "
                    f"{spec.faults.describe(env.units)} | {env.envelope.describe(env.units)} |")
        env.close()
    return rows


def make_env(env_id: str, **kwargs) -> FaultEnv:
    """The env ``mjfault/<env_id>`` (gymnasium's entry point ``"mjfault.envs:make_env"``, with
    ``env_id`` in the spec's kwargs: a string entry point, so the spec serialises and pickles)."""
    if env_id not in ENVS:
        raise ConfigError(f"make_env: env_id = {env_id!r}; allowed: {', '.join(ENVS)}")
    spec = ENVS[env_id]
    kwargs.setdefault("faults", spec.faults)
    kwargs.setdefault("tracking", spec.tracking)
    kwargs.setdefault("outputs", spec.outputs)
    return FaultEnv(spec.scenario, **kwargs)


def make_vector_env(env_id: str, num_envs: int = 1, max_episode_steps=None, **kwargs):
    """The native vector env of ``mjfault/<env_id>`` (the vector entry point; gymnasium passes
    the spec's ``max_episode_steps``, which the episodes' own truncation already is)."""
    from .vector import FaultVectorEnv

    return FaultVectorEnv(f"mjfault/{env_id}", num_envs, **kwargs)


def episode_steps(env_id: str) -> int:
    """Steps in an episode of ``mjfault/<env_id>``: its scenario's control instants less one (the
    last instant takes no action), gymnasium's ``max_episode_steps``."""
    from mjfault.config import load_scenario

    scenario = load_scenario(ENVS[env_id].scenario)
    return int(round(scenario["duration"] / scenario["control_dt"]))


def register_envs() -> None:
    """Register every id of ``ENVS`` as ``mjfault/<id>`` (again: no-op); ``gym.make_vec(id, n,
    vectorization_mode="vector_entry_point")`` gives the native vector env on the batched engine.
    ``max_episode_steps`` is the scenario's: an env made with another ``duration`` or
    ``control_dt`` (``overrides``) truncates at its own last instant, and one with more steps
    needs ``max_episode_steps=`` in ``gym.make`` too (gymnasium's time limit would cut it)."""
    for env_id in ENVS:
        full = f"mjfault/{env_id}"
        if full not in gym.registry:
            gym.register(full, entry_point="mjfault.envs:make_env", vector_entry_point="mjfault.envs:make_vector_env",
                         kwargs={"env_id": env_id}, max_episode_steps=episode_steps(env_id))


register_envs()
