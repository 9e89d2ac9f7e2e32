"""Record every episode of an environment as a run: ``.rrd`` (the same blueprint as
``mjfault run``), ``.npz`` and ``.json``."""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym

__all__ = ["RecordEpisodes"]


class RecordEpisodes(gym.Wrapper):
    """Write each episode of a :class:`~mjfault.envs.env.FaultEnv` when it ends (terminated,
    truncated, or reset early) into ``out_dir`` as ``<scenario>.<plant>.episode<NNNN>.{rrd,npz,json}``
    (:func:`mjfault.record.write_run`, so ``mjfault inspect`` and ``mjfault plot`` read them).
    ``paths`` lists what was written."""

    def __init__(self, env: gym.Env, out_dir: str | os.PathLike):
        super().__init__(env)
        self.out_dir = Path(out_dir)
        self.episode = 0
        self.paths: list[dict[str, Path]] = []
        self._open = False

    def reset(self, **kwargs):
        if self._open:
            self._write()
        out = self.env.reset(**kwargs)
        self._open = True
        return out

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            self._write()
        return obs, reward, terminated, truncated, info

    def close(self):
        if self._open:
            self._write()
        super().close()

    def _write(self) -> None:
        from mjfault.pipeline import run_document, run_id
        from mjfault.record import write_run

        env = self.env.unwrapped
        session = env.session
        result = env.episode_result()
        result.run_id = run_id(session.scenario, session.plant_kind, session.seed)
        stem = f"{result.scenario}.{result.plant}.episode{self.episode:04d}"
        self.paths.append(write_run(result, run_document(result), self.out_dir, stem))
        self.episode += 1
        self._open = False
