"""``robo-asym train --collector ray --num-envs K``: K Ray actors step whole episodes with the
current actor weights while the learner, in the driver, updates.

Each round the driver collects the K episodes in flight, at once sends out the next round (with
the newest weights when ``broadcast_every`` updates have passed since the last broadcast) and then
does the round's updates, so collection and learning overlap; the actors' weights are at most one
round plus ``broadcast_every`` updates old, and that lag is logged (``collect/weight_lag_updates``).

A worker that dies (node lost, ``ray.kill``, out of memory) is replaced by a fresh one with the
newest weights; its partial episode is dropped, never written to the replay, and training goes on
(``collect/workers_replaced``). A worker that cannot start stops the run with its error, as do
deaths in several rounds in a row.

Seeds: worker ``i`` of generation ``g`` (0 at the start, +1 each time a worker is replaced or the run
resumes) seeds its env, exploration and warm-up generators from children of ``SeedSequence([seed, g, i])``,
where ``seed`` derives from the run seed. A resumed run therefore continues with new streams
rather than the exact ones (the in-process collector resumes exactly).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from robo_asym import specs
from robo_asym.envs.config import EnvConfig
from robo_asym.envs.tasks import get_task

MODES = ("demo", "warmup", "actor")
MAX_CONSECUTIVE_REPLACEMENTS = 3
"""Rounds in a row in which a worker had to be replaced before the run stops (a worker that cannot
start, or a cluster losing nodes, would otherwise loop without collecting)."""


def worker_seed(seed: int, generation: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, generation, index]).generate_state(1, dtype=np.uint32)[0])


class _CollectWorker:
    """One env, a CPU copy of the actor, the task's scripted expert and a warm-up generator."""

    def __init__(self, env: EnvConfig, agent_cfg: dict[str, Any], obs_spec: dict[str, Any], seed: int,
                 demo_noise: float) -> None:
        import torch

        import robo_asym
        from robo_asym.algorithms.config import AgentConfig
        from robo_asym.algorithms.policy import ActorPolicy
        from robo_asym.evaluation.core import ExpertPolicy
        from robo_asym.networks.encoders import native_bfloat16

        # independent streams for the env (layouts, domains), warm-up/demo-noise actions, exploration
        env_ss, act_ss, torch_ss = np.random.SeedSequence(seed).spawn(3)
        self.env = robo_asym.make(env)
        self.task = get_task(env.task)
        self.reset_seed: int | None = int(env_ss.generate_state(1, dtype=np.uint32)[0])
        self.rng = np.random.default_rng(act_ss)
        torch_seed = int(torch_ss.generate_state(1, dtype=np.uint32)[0])
        cfg = AgentConfig.from_dict(agent_cfg)
        self.policy = ActorPolicy(cfg, specs.ObsSpec.from_dict(obs_spec), torch.device("cpu"),
                                  torch.Generator().manual_seed(torch_seed))
        if cfg.encoder_precision == "bfloat16" and not native_bfloat16(torch.device("cpu")):
            self.policy.use_encoder_precision("float32")  # a GPU learner's bf16 would be emulated here
        self.expert = ExpertPolicy(env.task)
        self.demo_noise = demo_noise
        self.version = -1

    def pid(self) -> int:
        import os

        return os.getpid()

    def set_weights(self, state: Mapping[str, Any], version: int) -> int:
        self.policy.load_state_dict(state)
        self.version = version
        return version

    def episode(self, mode: str) -> dict[str, Any]:
        """One whole episode: ``obs`` key -> (T+1, ...), ``action`` (T, A), ``success``, ``version``."""
        obs, _ = self.env.reset(seed=self.reset_seed)
        self.reset_seed = None
        seq = {k: [v] for k, v in obs.items()}
        actions = []
        hidden = self.policy.initial_hidden(1)
        first = np.ones(1, dtype=bool)
        if mode == "demo":
            self.expert.reset(1)
        info: dict[str, Any] = {}
        for _ in range(self.task.max_episode_steps):
            batch = {k: v[None] for k, v in obs.items()}
            if mode == "demo":
                action = self.expert.act(batch, first)[0]
                if self.demo_noise > 0:
                    action = action + self.demo_noise * self.rng.standard_normal(action.shape)
                action = np.clip(action, -1.0, 1.0)
                self.expert.executed(action[None])
            elif mode == "warmup":
                action = self.rng.uniform(-1, 1, size=self.policy.obs_spec.action_dim).astype(np.float32)
            else:
                a, hidden = self.policy.act(batch, hidden, first, explore=True)
                action = a[0]
            obs, _, term, trunc, info = self.env.step(action)
            actions.append(np.asarray(action, dtype=np.float32))
            for k, v in obs.items():
                seq[k].append(v)
            first[:] = False
            if term or trunc:
                break
        return {"obs": {k: np.stack(v) for k, v in seq.items()}, "action": np.stack(actions),
                "success": float(info.get("is_success", 0.0)), "version": self.version}


class RayCollector:
    """The K workers of one run and the round in flight (see the module docstring)."""

    def __init__(self, env: EnvConfig, num_workers: int, seed: int, agent_cfg: dict[str, Any],
                 obs_spec: specs.ObsSpec, *, broadcast_every: int, demo_noise: float = 0.0,
                 address: str | None = None, generation: int = 0) -> None:
        from robo_asym.distributed.session import ray_session

        if num_workers < 1:
            raise ValueError(f"--num-envs must be >= 1 with --collector ray, got {num_workers}")
        if broadcast_every < 1:
            raise ValueError(f"--broadcast-every must be >= 1 update, got {broadcast_every}")
        self._session = ray_session(address)
        self.ray = self._session.__enter__()
        # the resolved Split travels, so a split registered in this process is known in the workers
        self.env = env.replace(randomization=env.split)
        self.num_envs = num_workers
        self.seed = seed
        self.agent_cfg = agent_cfg
        self.obs_spec = obs_spec
        self.broadcast_every = broadcast_every
        self.demo_noise = demo_noise
        self.generation = generation
        self._cls = self.ray.remote(num_cpus=1, max_restarts=0)(_CollectWorker)
        self.actors = [self._spawn(i) for i in range(num_workers)]
        self._weights: tuple[Any, int] | None = None
        self._last_broadcast = -(10 ** 9)
        self._in_flight: list[Any] = []
        self.replaced = 0
        self.dropped = 0
        self.last_dropped = 0
        self._bad_rounds = 0
        total = self.ray.cluster_resources().get("CPU", 0)
        if num_workers > total:
            raise ValueError(f"--num-envs {num_workers} Ray workers need {num_workers} CPUs, but the Ray cluster has "
                             f"{total:g}; lower --num-envs or add nodes")

    def _spawn(self, index: int) -> Any:
        return self._cls.remote(self.env, self.agent_cfg, self.obs_spec.to_dict(),
                                worker_seed(self.seed, self.generation, index), self.demo_noise)

    def broadcast(self, state: Mapping[str, Any], version: int, *, force: bool = False) -> bool:
        """Send ``state`` (the actor policy's, on the CPU) to every worker when due (or ``force``)."""
        if not force and version - self._last_broadcast < self.broadcast_every:
            return False
        ref = self.ray.put(dict(state))
        self._weights = (ref, version)
        self._last_broadcast = version
        for a in self.actors:
            a.set_weights.remote(ref, version)
        return True

    def launch(self, mode: str) -> None:
        """Start one episode on every worker (``demo``, ``warmup`` or ``actor`` actions)."""
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if self._in_flight:
            raise RuntimeError("a round is already in flight")
        self._in_flight = [(i, a.episode.remote(mode)) for i, a in enumerate(self.actors)]

    def gather(self) -> list[dict[str, Any]]:
        """The whole episodes of the round in flight; a dead worker's is dropped and the worker replaced.

        Raises RuntimeError when a worker cannot even start (its constructor failed: that would fail
        again) or when workers had to be replaced in MAX_CONSECUTIVE_REPLACEMENTS rounds in a row."""
        import sys

        from ray.exceptions import ObjectLostError, RayActorError

        out, lost = [], 0
        for i, ref in self._in_flight:
            try:
                out.append(self.ray.get(ref))
            except (RayActorError, ObjectLostError) as exc:
                if getattr(exc, "actor_init_failed", False):
                    raise RuntimeError(f"Ray collection worker {i} failed to start: {exc}") from exc
                lost += 1
                print(f"robo-asym train: collection worker {i} died ({type(exc).__name__}); its episode is "
                      "dropped and a new worker takes over", file=sys.stderr)
                try:
                    self.ray.kill(self.actors[i])
                except Exception:  # noqa: BLE001  (already gone)
                    pass
                self.generation += 1
                self.actors[i] = self._spawn(i)
                if self._weights is not None:
                    self.actors[i].set_weights.remote(*self._weights)
        self._in_flight = []
        self.dropped += lost
        self.replaced += lost
        self._bad_rounds = self._bad_rounds + 1 if lost else 0
        if self._bad_rounds >= MAX_CONSECUTIVE_REPLACEMENTS:
            raise RuntimeError(f"Ray collection workers died in {self._bad_rounds} rounds in a row; stopping")
        self.last_dropped = lost
        return out

    def rng_states(self) -> list[dict[str, Any]]:
        """What a checkpoint keeps: the generation, so a resume starts the next one (new streams)."""
        return [{"ray_generation": self.generation + 1} for _ in range(self.num_envs)]

    def set_rng_states(self, states: list[dict[str, Any]]) -> None:
        gens = [s.get("ray_generation") for s in states if isinstance(s, Mapping)]
        if len(gens) != len(states) or None in gens:
            raise ValueError("this checkpoint was written by the in-process collector; resume it without "
                             "--collector ray (the collector is part of the run's config)")
        self.generation = max(gens)
        for a in self.actors:
            self.ray.kill(a)
        self.actors = [self._spawn(i) for i in range(self.num_envs)]

    def close(self) -> None:
        for a in self.actors:
            try:
                self.ray.kill(a)
            except Exception:  # noqa: BLE001  (already gone)
                pass
        self.actors = []
        self._session.__exit__(None, None, None)
