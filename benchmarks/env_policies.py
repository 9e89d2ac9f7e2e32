"""Mean returns of the fixed baseline policies on every registered env (issue 29's reward test).

    .venv/bin/python benchmarks/env_policies.py [--plant mujoco] [--seeds 0 1]

Per env, per policy of ``mjfault.envs.baselines.BASELINES``: the mean return over the seeds (each
seed draws the episode's fault from the env's distribution) and the episode lengths. The
scenario's controller should come out best and ``leave`` (the full action) worst; the README's
"Environments" quotes this table.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np

import mjfault.envs
from mjfault.envs.baselines import BASELINES, episode_return


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plant", default="mujoco", choices=("mujoco", "nominal"))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    args = parser.parse_args()
    print(f"| env | cap | {' | '.join(BASELINES)} |")
    print("|---|---|" + "---|" * len(BASELINES))
    for name in mjfault.envs.ENVS:
        env = gym.make(f"mjfault/{name}", plant=args.plant)
        cells = []
        for policy in BASELINES:
            got = [episode_return(env, policy, seed) for seed in args.seeds]
            mean = float(np.mean([r for r, _ in got]))
            cells.append(f"{mean:.4g} ({'/'.join(str(n) for _, n in got)} steps)")
        print(f"| {name} | {env.unwrapped.error_cap:g} | {' | '.join(cells)} |")
        env.close()


if __name__ == "__main__":
    main()
