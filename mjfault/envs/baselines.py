"""Fixed policies to score a learned one against: what an agent could settle on without learning.

``zero`` (no command), ``random`` (uniform in the action box, from the env's action space seeded
with the episode's seed), ``controller`` (the scenario's own controller from outside,
:class:`~mjfault.envs.env.ScenarioController`) and ``leave`` (the box's upper bound: on every
registered env it leaves the operating envelope within a second). The reward is built so that
``controller`` has the best expected return of the four and ``leave`` the worst
(``tests/test_envs.py``; ``benchmarks/env_policies.py`` prints the table).
"""

from __future__ import annotations

import numpy as np

from .env import ScenarioController

__all__ = ["BASELINES", "baseline_policy", "episode_return"]

BASELINES = ("zero", "random", "controller", "leave")


def baseline_policy(name: str, env, seed: int):
    """Policy ``name`` of ``BASELINES`` as ``policy(obs, info) -> action``, for the episode just
    reset with ``seed``."""
    space = env.action_space
    if name == "controller":
        controller = ScenarioController(env)
        controller.reset()
        return controller
    if name == "random":
        space.seed(seed)
        return lambda obs, info: space.sample()
    if name == "zero":
        return lambda obs, info: np.zeros(space.shape)
    if name == "leave":
        return lambda obs, info: space.high.copy()
    from mjfault.errors import ConfigError

    raise ConfigError(f"baseline_policy: name = {name!r}; allowed: {', '.join(BASELINES)}")


def episode_return(env, name: str, seed: int) -> tuple[float, int]:
    """(return, steps) of one episode of ``env`` reset with ``seed`` under baseline ``name``."""
    obs, info = env.reset(seed=seed)
    policy = baseline_policy(name, env, seed)
    total, steps, done = 0.0, 0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs, info))
        total, steps, done = total + reward, steps + 1, terminated or truncated
    return total, steps
