"""A PI policy over faulted episodes of the hydraulic slider: the return and the faults seen.

    .venv/bin/python examples/pi_episodes.py [--episodes 5] [--plant mujoco|nominal]

Each episode draws its fault from the environment's distribution (README, "Environments"):
a healthy episode, or one actuator / position-sensor / velocity-sensor fault, abrupt or
incipient, of random size and onset. The policy is a plain PI on the measured position
against the reference (in the observation with ``observe_reference=True``), the gains of the
scenario's own PID (``mjfault/scenarios/hydraulic-slider-combined.toml``), so it knows
nothing of the faults: a sensor fault biases what it tracks.
"""

import argparse

import gymnasium as gym
import numpy as np

import mjfault.envs  # noqa: F401  (registers the mjfault/ ids)

KP, KI = 2.4e8, 4.8e8  # Pa/m, Pa/(m s)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--plant", default="mujoco", choices=["mujoco", "nominal"])
    args = parser.parse_args()
    env = gym.make("mjfault/HydraulicSlider-v0", plant=args.plant, observe_reference=True)
    names = env.unwrapped.observation_names
    position, reference = names.index("y/position"), names.index("reference/position")
    dt = env.unwrapped.control_dt
    for episode in range(args.episodes):
        obs, info = env.reset(seed=episode)
        integral, total, alarms = 0.0, 0.0, set()
        while True:
            error = obs[reference] - obs[position]
            integral += error * dt
            obs, reward, terminated, truncated, info = env.step(np.array([KP * error + KI * integral]))
            total += reward
            alarms |= {key for key, on in info["alarms"].items() if on}
            if terminated or truncated:
                break
        seen = ", ".join(f"{f['name']} ({f['profile']['kind']} {f['profile']['value']:.3g} from t = {f['start']:.2f} s)"
                         for f in env.unwrapped.episode_faults) or "none (healthy)"
        end = info.get("reason", "truncated at the scenario's duration")
        print(f"episode {episode}: return {total:10.4f}  faults: {seen}  alarms: {sorted(alarms) or 'none'}  [{end}]")


if __name__ == "__main__":
    main()
