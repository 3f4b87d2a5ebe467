"""``robo-asym eval --backend ray``: the episodes of each split (and sweep level) spread over Ray
actors. Each actor is its own process with its own env and renderer (a GL context is never
shared), loads the policy once, and runs the episodes it is given with the same per-episode seeds
as the serial backend, so the figures are identical."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from robo_asym.distributed.session import require_ray
from robo_asym.envs.config import EnvConfig


class _EvalWorker:
    """One worker process: a policy (loaded here, from the checkpoint path) and, per call, one env."""

    def __init__(self, target: Any, expert: str | None) -> None:
        import robo_asym  # noqa: F401  (GL backend before mujoco)
        from robo_asym.evaluation.cli import _policy_for

        self.policy = _policy_for(target, expert)

    def episodes(self, env: EnvConfig, seed: int, start: int, count: int) -> list[dict[str, Any]]:
        """Rows of episodes ``start .. start+count`` (env seeds ``seed + start ..``)."""
        from robo_asym.evaluation.core import evaluate

        return evaluate(self.policy, env, episodes=count, seed=seed + start, per_episode=True)["per_episode"]

    def pid(self) -> int:
        import os

        return os.getpid()


def chunks(episodes: int, workers: int) -> list[tuple[int, int]]:
    """``(start, count)`` blocks covering ``range(episodes)``, as even as possible, at most ``workers``."""
    workers = max(1, min(workers, episodes))
    base, extra = divmod(episodes, workers)
    out, start = [], 0
    for i in range(workers):
        count = base + (i < extra)
        out.append((start, count))
        start += count
    return out


class RayEvaluator:
    """``num_workers`` Ray actors for the policy being evaluated, created on first use and kept while
    its rows run (so a checkpoint is loaded once per worker, not once per split or sweep level)."""

    def __init__(self, num_workers: int, cpus_per_worker: float = 1.0) -> None:
        if num_workers < 1:
            raise ValueError(f"--num-workers must be >= 1, got {num_workers}")
        self.ray = require_ray()
        total = self.ray.cluster_resources().get("CPU", 0)
        if num_workers * cpus_per_worker > total:
            raise ValueError(f"--num-workers {num_workers} needs {num_workers * cpus_per_worker:g} CPUs, but the Ray "
                             f"cluster has {total:g}; lower --num-workers or add nodes")
        self.num_workers = num_workers
        self._cls = self.ray.remote(num_cpus=cpus_per_worker)(_EvalWorker)
        self._actors: dict[str, list[Any]] = {}

    def actors(self, key: str, target: Any, expert: str | None) -> list[Any]:
        """The workers of policy ``key``. Those of the previous policy are released first: actors hold
        their CPUs while they live, and the report evaluates one policy's rows after another."""
        if key not in self._actors:
            self.close()
            self._actors[key] = [self._cls.remote(target, expert) for _ in range(self.num_workers)]
        return self._actors[key]

    def episodes(self, key: str, target: Any, expert: str | None, env: EnvConfig, episodes: int,
                 seed: int) -> list[dict[str, Any]]:
        """Per-episode rows, in episode order, of ``episodes`` episodes from env seed ``seed``."""
        # a split registered or built in this process only (run time, attribution swaps) travels whole
        env = env.replace(randomization=env.split)
        if target is not None:  # workers may run in another directory (a cluster's raylet's)
            target = target._replace(path=str(Path(target.path).resolve()))
            key = f"{key}|{target.path}|{target.weights}"
        actors = self.actors(key, target, expert)
        refs = [a.episodes.remote(env, seed, s, c) for a, (s, c) in zip(actors, chunks(episodes, len(actors)))]
        return [row for part in self.ray.get(refs) for row in part]

    def close(self) -> None:
        for actors in self._actors.values():
            for a in actors:
                self.ray.kill(a)
        self._actors.clear()
