"""``robo-asym eval --backend ray``: the episodes of each split (and sweep level) spread over Ray
actors. Each actor is its own process with its own env and renderer (a GL context is never
shared), loads the policy once, and runs the episodes it is given with the same per-episode seeds
as the serial backend, so the figures are identical."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym

from robo_asym.distributed.session import require_ray
from robo_asym.envs.config import EnvConfig


class _Kept(gym.Wrapper):
    """A worker's kept env as ``evaluate`` sees it: ``evaluate`` closes its env, and this one outlives the call.
    It adds the seconds spent in ``step`` (physics and rendering) and ``reset`` to the worker's ``times``."""

    def __init__(self, env: Any, times: dict[str, float]) -> None:
        super().__init__(env)
        self._times = times

    def step(self, action: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.env.step(action)
        finally:
            self._times["env_step_s"] += time.perf_counter() - t0

    def reset(self, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.env.reset(**kwargs)
        finally:
            self._times["env_reset_s"] += time.perf_counter() - t0

    def close(self) -> None:
        pass


class _TimedPolicy:
    """A rollout policy that adds the seconds spent acting (the network's forward) to ``times``."""

    def __init__(self, policy: Any, times: dict[str, float]) -> None:
        self.policy, self._times = policy, times

    def reset(self, batch_size: int) -> None:
        self.policy.reset(batch_size)

    def act(self, obs: Any, first: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return self.policy.act(obs, first)
        finally:
            self._times["policy_s"] += time.perf_counter() - t0


class _EvalWorker:
    """One worker process: a policy (loaded here, from the checkpoint path) and the env of the world it was
    last asked for, kept across calls (a world's blocks of episodes reuse one model and GL context)."""

    def __init__(self, target: Any, expert: str | None) -> None:
        import robo_asym  # noqa: F401  (GL backend before mujoco)
        from robo_asym.evaluation.cli import _policy_for

        self.times = dict.fromkeys(("busy_s", "env_step_s", "env_reset_s", "policy_s", "episodes"), 0.0)
        self.policy = _TimedPolicy(_policy_for(target, expert), self.times)
        self._world: str | None = None
        self._env: Any = None

    def _env_for(self, env: EnvConfig) -> Any:
        import robo_asym

        world = json.dumps(env.to_dict(), sort_keys=True)
        if world != self._world:
            self.close()
            self._env, self._world = robo_asym.make(env), world
        return _Kept(self._env, self.times)

    def episodes(self, env: EnvConfig, seed: int, start: int, count: int) -> list[dict[str, Any]]:
        """Rows of episodes ``start .. start+count`` (env seeds ``seed + start ..``)."""
        from robo_asym.evaluation.core import evaluate

        t0 = time.perf_counter()
        kept = self._env_for(env)
        rows = evaluate(self.policy, env, episodes=count, seed=seed + start, per_episode=True,
                        make_env=lambda: kept)["per_episode"]
        self.times["busy_s"] += time.perf_counter() - t0
        self.times["episodes"] += count
        return rows

    def stats(self) -> dict[str, Any]:
        """Where this worker's time went (eval/ray_bench.py): seconds inside ``episodes`` calls, in env steps
        (physics and rendering), resets and the policy's forward, the episodes run, this process's CPU
        seconds (all its threads), and the thread settings that decide how it shares the cores."""
        import os

        import torch

        cpu = os.times()
        return {**self.times, "cpu_s": cpu.user + cpu.system, "torch_threads": torch.get_num_threads(),
                "pid": os.getpid(),
                "env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS",
                                                       "MUJOCO_GL")}}

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
        self._env, self._world = None, None

    def pid(self) -> int:
        import os

        return os.getpid()


#: Blocks of episodes per worker and call: enough to even out the workers' finishing times, few enough that
#: the per-call cost (a Ray task, an env reset to the block's seed) stays small.
BLOCKS_PER_WORKER = 4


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

    def pids(self) -> list[int]:
        """The process ids of the live workers (those of the last policy evaluated)."""
        return self.ray.get([a.pid.remote() for actors in self._actors.values() for a in actors])

    def episodes(self, key: str, target: Any, expert: str | None, env: EnvConfig, episodes: int,
                 seed: int) -> list[dict[str, Any]]:
        """Per-episode rows, in episode order, of ``episodes`` episodes from env seed ``seed``."""
        # a split registered or built in this process only (run time, attribution swaps) travels whole
        env = env.replace(randomization=env.split)
        if target is not None:  # workers may run in another directory (a cluster's raylet's)
            target = target._replace(path=str(Path(target.path).resolve()))
            key = f"{key}|{target.path}|{target.weights}"
        actors = self.actors(key, target, expert)
        # Small blocks handed out as workers free up (not one block per worker): a worker that started late
        # or drew slow episodes no longer leaves the others idle at the end.
        blocks = chunks(episodes, len(actors) * BLOCKS_PER_WORKER)
        parts: list[list[dict[str, Any]] | None] = [None] * len(blocks)
        todo = iter(range(len(blocks)))
        pending: dict[Any, tuple[int, Any]] = {}

        def submit(actor: Any) -> None:
            i = next(todo, None)
            if i is not None:
                pending[actor.episodes.remote(env, seed, *blocks[i])] = (i, actor)

        for actor in actors:
            submit(actor)
        while pending:
            (ref,), _ = self.ray.wait(list(pending), num_returns=1)
            i, actor = pending.pop(ref)
            parts[i] = self.ray.get(ref)
            submit(actor)
        return [row for part in parts for row in part]

    def close(self) -> None:
        for actors in self._actors.values():
            try:  # their renderers first (EGL complains about contexts left open at exit)
                self.ray.get([a.close.remote() for a in actors], timeout=30)
            except Exception:  # noqa: BLE001 - a dead or stuck worker is killed below all the same
                pass
            for a in actors:
                self.ray.kill(a)
        self._actors.clear()
