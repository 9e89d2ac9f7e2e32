"""A few hundred PPO steps (stable-baselines3, CPU torch) on an env: the training loop of
benchmarks/rl_training.py runs end to end, the env passes SB3's own checker, and a trained
policy's actions go back into the env. (The benchmark itself is too slow for the suite.)"""

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3", reason="the rl extra (stable-baselines3, torch) is not installed")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402

import mjfault.envs  # noqa: E402,F401


# the spaces are float64 on purpose: the env's numbers are the runs', bit for bit
@pytest.mark.filterwarnings("ignore:Your action space has dtype float64")
def test_sb3_checks_the_env_and_ppo_trains_a_few_hundred_steps():
    torch.set_num_threads(1)
    kwargs = {"plant": "mujoco", "normalize": True, "observe_reference": True}
    check_env(gym.make("mjfault/Car4WS-v0", **kwargs).unwrapped)
    venv = make_vec_env("mjfault/Car4WS-v0", n_envs=2, seed=0, env_kwargs=kwargs)
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    env = gym.make("mjfault/Car4WS-v0", **kwargs)
    obs, _ = env.reset(seed=3)
    total = 0.0
    for _ in range(50):
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(np.asarray(action, dtype=np.float64))
        obs, reward, terminated, truncated, _ = env.step(np.asarray(action, dtype=np.float64))
        total += reward
        if terminated or truncated:
            break
    assert np.isfinite(total)
