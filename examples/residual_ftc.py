"""An outside fault-tolerant policy that reads the observers' residuals from ``info``.

    .venv/bin/python examples/residual_ftc.py [--episodes 5] [--plant mujoco|nominal]

The hydraulic slider's PI (examples/pi_episodes.py) with the compensation of seed 000, done
outside the environment: while the SMO's residual ``smo/fa`` is above its threshold
(``info["alarms"]``), the command is reduced by the SMO's estimate of the actuator fault;
while only the UIO's position-sensor residual ``uio/fp`` is (an actuator fault leaks into
it), the PI tracks the measured position less the UIO's estimate of the sensor fault (the estimates are in the observation with
``observer_outputs=True``). The same episodes (same seeds, same faults) run with the PI alone
and with the compensation; each line prints both returns and the faults seen.

What it shows (nominal plant, seeds 0-7, measured): the compensation does not pay here. It
costs 0.1-2.6 % of the return in 6 of 8 episodes, changes nothing in the healthy one and gains
2 % in one. The PI's integral action already rejects a constant actuator bias, so subtracting
the SMO's estimate adds only its noise and the switching transients; and the position-sensor
faults the env draws (2-6 mm) mostly stay below uio/fp's 3.3 mm threshold, so the sensor
compensation seldom engages. A fault the loop does not reject by itself, or a lower, calibrated
threshold, is where such a policy could earn its keep: a negative result worth knowing before
training an FTC agent on this env.
"""

import argparse

import gymnasium as gym
import numpy as np

import mjfault.envs  # noqa: F401  (registers the mjfault/ ids)

KP, KI = 2.4e8, 4.8e8  # Pa/m, Pa/(m s): the scenario's PID gains


def episode(env, seed: int, compensate: bool) -> float:
    names = env.unwrapped.observation_names
    at = {n: names.index(n) for n in ("y/position", "reference/position", "fault_estimate/uio/fp",
                                      "fault_estimate/smo/fa")}
    dt = env.unwrapped.control_dt
    obs, info = env.reset(seed=seed)
    integral, total = 0.0, 0.0
    alarms = {"uio/fp": False, "smo/fa": False}
    while True:
        position = obs[at["y/position"]]
        # an actuator fault leaks into the UIO's f̂p (README, hydraulic slider): a uio/fp alarm
        # counts as a sensor fault only while smo/fa is quiet (a simple isolation logic)
        if compensate and alarms["uio/fp"] and not alarms["smo/fa"]:
            position -= obs[at["fault_estimate/uio/fp"]]
        error = obs[at["reference/position"]] - position
        integral += error * dt
        u = KP * error + KI * integral
        if compensate and alarms["smo/fa"]:
            u -= obs[at["fault_estimate/smo/fa"]]
        obs, reward, terminated, truncated, info = env.step(np.array([u]))
        total += reward
        alarms = {key: info["alarms"][key] for key in alarms}
        if terminated or truncated:
            return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=5)
    parser.add_argument("--plant", default="nominal", choices=["mujoco", "nominal"])
    args = parser.parse_args()
    env = gym.make("mjfault/HydraulicSlider-v0", plant=args.plant, observer_outputs=True, observe_reference=True)
    for seed in range(args.episodes):
        alone = episode(env, seed, compensate=False)
        ftc = episode(env, seed, compensate=True)
        seen = ", ".join(f"{f['name']} {f['profile']['value']:.3g} from {f['start']:.2f} s"
                         for f in env.unwrapped.episode_faults) or "healthy"
        print(f"episode {seed}: return PI alone {alone:.6g}, PI + residual-switched FTC {ftc:.6g}  ({seen})")


if __name__ == "__main__":
    main()
