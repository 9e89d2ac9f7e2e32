"""PPO on the envs for a fixed budget, against the fixed baselines, and vector-env speeds (issue 29).

Run from the repository root, with the ``rl`` extra installed (``make install`` installs it)::

    .venv/bin/python benchmarks/rl_training.py [--steps 100000] [--envs Car4WS-v0 CarLaneKeeping-v0]
        [--n-envs 8] [--eval-seeds 5] [--sizes 8 16 64] [--vector-steps 200] [--out benchmarks/results]

1. **Training**: stable-baselines3's PPO (``MlpPolicy``, its default hyperparameters but
   ``n_steps = 256`` per sub-env, so a rollout is 2048 steps), CPU torch on one thread, on each env
   with ``normalize=True`` and the reference observed (MuJoCo plant, the env's fault
   distribution), ``n_envs`` copies in SB3's ``DummyVecEnv``, ``steps`` environment steps. The
   learning curve is the mean return of the episodes finished in each rollout.
2. **Evaluation**: the learned policy (deterministic) against the baselines of
   :mod:`mjfault.envs.baselines` (the scenario's controller, random, zero) on the same episodes,
   seeds 1000 .. 1000 + eval_seeds - 1 (paired: each policy meets the same drawn faults).
3. **Vector speed**: control steps per second over all sub-envs of the native vector env
   (:class:`mjfault.envs.FaultVectorEnv`, the batched engine), gymnasium's ``SyncVectorEnv`` and
   ``AsyncVectorEnv`` (forkserver), at each N of ``sizes``, the same small random actions (5 % of
   the box, so no episode ends in the timed steps), measured side by side in one run (Car4WS-v0;
   each timed after its reset).

Writes ``<out>/rl_training.json`` and ``<out>/rl_training.png`` (learning curves with the
baselines' returns as lines).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import mjfault.envs  # noqa: F401  (registers the mjfault/ ids)
from mjfault.envs.baselines import baseline_policy

ROOT = Path(__file__).resolve().parents[1]
KWARGS = {"plant": "mujoco", "normalize": True, "observe_reference": True}


def train(env_id: str, steps: int, n_envs: int, seed: int):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)

    class Curve(BaseCallback):
        """The returns of the episodes that ended in each rollout (SB3's Monitor puts an ended
        episode's return in its step's info)."""

        def __init__(self):
            super().__init__()
            self.points, self._returns = [], []

        def _on_step(self) -> bool:
            self._returns += [info["episode"]["r"] for info in self.locals["infos"] if "episode" in info]
            return True

        def _on_rollout_end(self) -> None:
            if self._returns:
                self.points.append((self.num_timesteps, float(np.mean(self._returns)), len(self._returns)))
            self._returns = []

    venv = make_vec_env(f"mjfault/{env_id}", n_envs=n_envs, seed=seed, env_kwargs=KWARGS)
    model = PPO("MlpPolicy", venv, n_steps=256, seed=seed, device="cpu", verbose=0)
    curve = Curve()
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, callback=curve)
    return model, curve.points, time.perf_counter() - t0


def evaluate(env_id: str, model, seeds) -> dict:
    env = gym.make(f"mjfault/{env_id}", **KWARGS)
    out = {}
    for name in ("learned", "controller", "random", "zero"):
        returns = []
        for seed in seeds:
            obs, info = env.reset(seed=seed)
            if name == "learned":
                policy = lambda o, i: np.asarray(model.predict(o, deterministic=True)[0], dtype=np.float64)  # noqa: E731
            else:
                policy = baseline_policy(name, env, seed)
            total, done = 0.0, False
            while not done:
                obs, reward, terminated, truncated, info = env.step(policy(obs, info))
                total, done = total + reward, terminated or truncated
            returns.append(total)
        out[name] = {"mean": float(np.mean(returns)), "returns": returns}
    env.close()
    return out


def vector_speed(env_id: str, sizes, steps: int) -> list[dict]:
    rows = []
    for N in sizes:
        rng = np.random.default_rng(0)
        single = gym.make(f"mjfault/{env_id}", plant="mujoco").action_space
        # small random actions: episodes that stay in their envelope (a sub-env that ends restarts
        # in a cohort of its own, which the timing would then measure instead)
        actions = [rng.uniform(0.05 * single.low, 0.05 * single.high, (N,) + single.shape) for _ in range(steps)]
        row = {"N": N}
        makers = {
            "native": lambda: gym.make_vec(f"mjfault/{env_id}", N, plant="mujoco"),
            "sync": lambda: gym.vector.SyncVectorEnv([lambda: gym.make(f"mjfault/{env_id}", plant="mujoco")] * N),
            "async": lambda: gym.vector.AsyncVectorEnv([lambda: gym.make(f"mjfault/{env_id}", plant="mujoco")] * N,
                                                       context="forkserver"),
        }
        for name, make in makers.items():
            envs = make()
            envs.reset(seed=0)
            t0 = time.perf_counter()
            for a in actions:
                envs.step(a)
            row[name] = N * steps / (time.perf_counter() - t0)
            envs.close()
        row["native/sync"], row["native/async"] = row["native"] / row["sync"], row["native"] / row["async"]
        rows.append(row)
        print(f"  N = {N}: native {row['native']:.0f}, sync {row['sync']:.0f}, async {row['async']:.0f} steps/s "
              f"(native / sync {row['native/sync']:.2f}, native / async {row['native/async']:.2f})", flush=True)
    return rows


def figure(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 3.8), squeeze=False)
    for ax, (env_id, r) in zip(axes[0], results.items()):
        x = [p[0] for p in r["curve"]]
        y = [p[1] for p in r["curve"]]
        ax.plot(x, y, color="tab:blue", label="PPO (episodes ended per rollout)")
        for name, style in (("controller", "k-"), ("random", "r--"), ("zero", "g:")):
            ax.axhline(r["evaluation"][name]["mean"], linestyle=style[1:], color=style[0],
                       label=f"{name} (eval mean)")
        ax.axhline(r["evaluation"]["learned"]["mean"], color="tab:blue", linestyle="-.", label="PPO, eval mean")
        ax.set_title(env_id)
        ax.set_xlabel("environment steps")
        env = gym.make(f"mjfault/{env_id}").unwrapped
        ax.set_ylabel(f"return [{env.units.get(env.tracking.name, '')} s]")
        ax.set_yscale("symlog", linthresh=0.1)
        ax.set_ylim(top=0.0)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=5, frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--envs", nargs="+", default=["Car4WS-v0", "CarLaneKeeping-v0"])
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--eval-seeds", type=int, default=5)
    parser.add_argument("--sizes", type=int, nargs="*", default=[8, 16, 64])
    parser.add_argument("--vector-steps", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    args = parser.parse_args()
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("rl_training: stable-baselines3 is not installed (pip install -e '.[rl]')", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for env_id in args.envs:
        print(f"{env_id}: PPO, {args.steps} steps on {args.n_envs} envs", flush=True)
        model, curve, wall = train(env_id, args.steps, args.n_envs, args.seed)
        evaluation = evaluate(env_id, model, range(1000, 1000 + args.eval_seeds))
        results[env_id] = {"curve": curve, "train_wall_s": wall, "steps_per_s": args.steps / wall,
                           "evaluation": evaluation}
        print(f"  trained in {wall:.0f} s ({args.steps / wall:.0f} steps/s); eval mean returns: "
              + ", ".join(f"{k} {v['mean']:.4g}" for k, v in evaluation.items()), flush=True)
    print("vector envs, Car4WS-v0, random actions:", flush=True)
    speed = vector_speed("Car4WS-v0", args.sizes, args.vector_steps) if args.sizes else []
    doc = {"date": time.strftime("%Y-%m-%d"), "args": {k: str(v) for k, v in vars(args).items()},
           "training": results, "vector_speed": speed}
    (args.out / "rl_training.json").write_text(json.dumps(doc, indent=1))
    figure(results, args.out / "rl_training.png")
    print(f"wrote {args.out / 'rl_training.json'} and {args.out / 'rl_training.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
