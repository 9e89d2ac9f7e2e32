"""A PI policy over faulted episodes of the hydraulic slider: the return and the faults seen.

    .venv/bin/python examples/pi_episodes.py [--episodes 5] [--plant mujoco|nominal]

Each episode draws its fault from the environment's distribution (README, "Environments"):
a healthy episode, or one actuator / position-sensor / velocity-sensor fault, abrupt or
incipient, of random size and onset. The policy is a plain PI on the measured position
against the reference (in the observation with ``observe_reference=True``), the gains of the
scenario's own PID (``mjfault/scenarios/hydraulic-slider-combined.toml``), so it knows
nothing of the faults: a sensor fault biases what it tracks.

The alarms are the observers' residuals against the calibrated thresholds (``thresholds =
"calibrated"``: each residual's at a 1 % false-alarm rate on healthy runs of that plant kind,
``mjfault/thresholds/``), not the scenario file's, which were set on the nominal plant: on MuJoCo
the healthy residuals cross those (the scenario's comment says why), so every episode, a
healthy one too, would raise every alarm. The calibrated thresholds' default rule bounds the
*rate* of false-alarm samples (1 %), so a healthy episode of 7000 samples still has some. Each
line gives, inside the scenario's metrics window (the observers' start-up transient before it is
no evidence either way), the residuals that alarmed while a fault was active and each
residual's false-alarm rate over the samples with none. Measured on MuJoCo, seeds 0-4: 5-8 % on
smo/fa and uio/fv, 0 % on uio/fp, not the 1 % of the calibration: those thresholds were set on
runs of the scenario's own PID with its fault compensation, and this plain PI changes what the
residuals see. A threshold's guarantee holds for runs drawn like its calibration runs.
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
    env = gym.make("mjfault/HydraulicSlider-v0", plant=args.plant, observe_reference=True,
                   overrides={"thresholds": "calibrated"})
    names = env.unwrapped.observation_names
    position, reference = names.index("y/position"), names.index("reference/position")
    dt = env.unwrapped.control_dt
    # alarms count inside the metrics window, after the observers' start-up (as the thresholds do)
    start = env.unwrapped.scenario.resolved()["metrics"]["window"][0]
    for episode in range(args.episodes):
        obs, info = env.reset(seed=episode)
        integral, total, alarms = 0.0, 0.0, set()
        free, false = 0, {}
        while True:
            error = obs[reference] - obs[position]
            integral += error * dt
            obs, reward, terminated, truncated, info = env.step(np.array([KP * error + KI * integral]))
            total += reward
            if info["t"] >= start:
                raised = {key for key, on in info["alarms"].items() if on}
                if any(info["faults_active"][f["name"]] for f in env.unwrapped.episode_faults):
                    alarms |= raised
                else:
                    free += 1
                    for key in info["alarms"]:
                        false[key] = false.get(key, 0) + (key in raised)
            if terminated or truncated:
                break
        seen = ", ".join(f"{f['name']} ({f['profile']['kind']} {f['profile']['value']:.3g} from t = {f['start']:.2f} s)"
                         for f in env.unwrapped.episode_faults) or "none (healthy)"
        end = info.get("reason", "truncated at the scenario's duration")
        rates = ", ".join(f"{key} {100 * n / free:.1f} %" for key, n in sorted(false.items())) if free else "-"
        print(f"episode {episode}: return {total:10.4f}  faults: {seen}  alarms while faulty: "
              f"{sorted(alarms) or 'none'}  false-alarm rate: {rates}  [{end}]")


if __name__ == "__main__":
    main()
