"""K environments stepped in lockstep, producing whole episodes.

Fetch episodes all last exactly ``max_episode_steps`` (time limit only), so K envs started
together end together: the pool resets them all at once (no autoreset bookkeeping, no final-
observation juggling). ``num_envs == 1`` steps in-process; more use gymnasium's
``AsyncVectorEnv`` (shared memory, forkserver: no GL context crosses a fork, and each worker
creates its renderer lazily).
"""

from __future__ import annotations

import functools
import signal
from collections.abc import Mapping
from typing import Any

import numpy as np

from robo_asym import specs
from robo_asym.envs.config import EnvConfig
from robo_asym.envs.tasks import get_task


def _make_env(config: EnvConfig):
    import robo_asym

    return robo_asym.make(config)


def _make_worker_env(config: EnvConfig):
    """In an env worker process: ignore SIGINT, so that a Ctrl-C at the terminal (sent to the whole
    process group) reaches only the trainer, which finishes the episode with the workers alive."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return _make_env(config)


class EnvPool:
    """``num_envs`` randomised Fetch envs of one :class:`~robo_asym.envs.EnvConfig`, with batched
    (K, ...) observations. The config travels whole to each worker process (split spec included)."""

    def __init__(self, config: EnvConfig, num_envs: int, seed: int) -> None:
        self.config = config
        self.num_envs = num_envs
        self.seed = seed
        self._seeded = False
        task = get_task(config.task)
        self.obs_spec = task.obs_spec_for_mode(config.obs_mode, config.image_size)
        self.max_episode_steps = task.max_episode_steps
        if num_envs == 1:
            self._env = _make_env(config)
            self._vec = None
        else:
            import gymnasium as gym

            # the resolved Split travels, so a split registered in this process is known in the workers
            worker_config = config.replace(randomization=config.split)
            fns = [functools.partial(_make_worker_env, worker_config) for _ in range(num_envs)]
            self._vec = gym.vector.AsyncVectorEnv(
                fns, shared_memory=True, context="forkserver", autoreset_mode=gym.vector.AutoresetMode.DISABLED
            )
            self._env = None

    def reset(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset all envs. The first call seeds env i with ``seed + i``; later calls continue each env's stream."""
        seeds = [self.seed + i for i in range(self.num_envs)] if not self._seeded else None
        self._seeded = True
        if self._vec is None:
            obs, info = self._env.reset(seed=None if seeds is None else seeds[0])
            return {k: v[None] for k, v in obs.items()}, _batch_info([info])
        obs, info = self._vec.reset(seed=seeds)
        return dict(obs), _vector_info(info, self.num_envs)

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, dict[str, Any]]:
        if self._vec is None:
            obs, r, term, trunc, info = self._env.step(actions[0])
            return {k: v[None] for k, v in obs.items()}, np.array([r]), np.array([term or trunc]), _batch_info([info])
        obs, r, term, trunc, info = self._vec.step(actions)
        return dict(obs), np.asarray(r), np.logical_or(term, trunc), _vector_info(info, self.num_envs)

    def set_strength(self, strength: float) -> None:
        """Every env's randomisation strength from its next reset on (``FetchEnv.set_strength``)."""
        self.config = self.config.replace(strength=strength)
        if self._vec is None:
            self._env.unwrapped.set_strength(strength)
        else:
            self._vec.call("set_strength", strength)

    def rng_states(self) -> list[dict]:
        """Each env's generator state (to resume exactly at an episode boundary)."""
        if self._vec is None:
            return [self._env.np_random.bit_generator.state]
        return [g.bit_generator.state for g in self._vec.get_attr("np_random")]

    def set_rng_states(self, states: list[dict]) -> None:
        if len(states) != self.num_envs:
            raise ValueError(f"checkpoint has {len(states)} env RNG states, this run has num_envs={self.num_envs}")
        gens = []
        for st in states:
            g = np.random.default_rng()
            g.bit_generator.state = st
            gens.append(g)
        if self._vec is None:
            self._env.np_random = gens[0]
        else:
            self._vec.set_attr("np_random", gens)
        self._seeded = True

    def close(self) -> None:
        if self._vec is not None:
            self._vec.close()
        else:
            self._env.close()


class ModulePerceptPool(EnvPool):
    """An :class:`EnvPool` whose envs render the camera image and whose observations carry ``module``'s
    (:class:`robo_asym.deploy.export.PerceptionModule`) estimate of the block as ``percept``
    (TrainConfig.percept_module). Its ``obs_spec`` is the percept actor's, so an :class:`EpisodeBuffer`
    keeps the estimate and drops the image. ``config`` is the run's (percept) world."""

    def __init__(self, config: EnvConfig, num_envs: int, seed: int, module: Any) -> None:
        super().__init__(config.replace(obs_mode="pixels"), num_envs, seed)
        self.module = module
        self.obs_spec = get_task(config.task).obs_spec_for_mode("percept", config.image_size)

    def reset(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        obs, info = super().reset()
        return self.module.with_percept(obs), info

    def step(self, actions: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, dict[str, Any]]:
        obs, reward, done, info = super().step(actions)
        return self.module.with_percept(obs), reward, done, info


def _batch_info(infos: list[Mapping[str, Any]]) -> dict[str, Any]:
    return {
        "is_success": np.array([i["is_success"] for i in infos], dtype=np.float32),
        "domain": [i["domain"] for i in infos],
    }


def _vector_info(info: Mapping[str, Any], n: int) -> dict[str, Any]:
    succ = np.asarray(info.get("is_success", np.zeros(n)), dtype=np.float32)
    dom = info.get("domain")
    domains: list[dict] = [{} for _ in range(n)]
    if isinstance(dom, dict):  # gymnasium batches nested dicts key by key
        for k, v in dom.items():
            if k.startswith("_"):
                continue
            for i in range(n):
                domains[i][k] = v[i].item() if hasattr(v[i], "item") else v[i]
    return {"is_success": succ, "domain": domains}


class EpisodeBuffer:
    """Preallocated (K, T+1, ...) arrays for the episodes in flight; emits replay-ready episodes."""

    def __init__(self, obs_spec: specs.ObsSpec, num_envs: int, max_steps: int) -> None:
        self.t = 0
        self.max_steps = max_steps
        self.obs = {
            k: np.zeros((num_envs, max_steps + 1, *shape), dtype=dtype)
            for k, (shape, dtype) in obs_spec.shapes().items()
        }
        self.action = np.zeros((num_envs, max_steps, obs_spec.action_dim), dtype=np.float32)
        self.reward = np.zeros((num_envs, max_steps), dtype=np.float32)

    def start(self, obs: Mapping[str, np.ndarray]) -> None:
        self.t = 0
        for k, arr in self.obs.items():
            arr[:, 0] = obs[k]

    def add(self, action: np.ndarray, reward: np.ndarray, next_obs: Mapping[str, np.ndarray]) -> None:
        if self.t >= self.max_steps:
            raise RuntimeError("episode longer than max_episode_steps")
        self.action[:, self.t] = action
        self.reward[:, self.t] = reward
        self.t += 1
        for k, arr in self.obs.items():
            arr[:, self.t] = next_obs[k]

    def episodes(self) -> list[dict[str, Any]]:
        T = self.t
        return [
            {"obs": {k: v[i, : T + 1].copy() for k, v in self.obs.items()}, "action": self.action[i, :T].copy(),
             "reward": self.reward[i, :T].copy()}
            for i in range(self.action.shape[0])
        ]
