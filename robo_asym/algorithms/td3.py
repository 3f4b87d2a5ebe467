r"""Asymmetric TD3 / DDPG with memory-based actors and privileged critics.

One agent class, :class:`AsymmetricAgent`; the actor kind, critic kind and update rule are
configuration (:class:`robo_asym.algorithms.config.AgentConfig`).  The agent is the composition
of two parts, each usable on its own:

* :class:`~robo_asym.algorithms.policy.ActorPolicy` (``agent.policy``): the actor, its Polyak
  target, the normalisers, ``act`` (with exploration), the sequence unroll and the export.  It
  holds no critic, so a distilled student and the RL actor are the same type.
* :class:`~robo_asym.algorithms.learner.Learner` (``agent.learner``): the critics and their
  targets, the optimisers, ``update_critic`` / ``update_actor`` / ``update``; the TD target and
  the losses, with their equations, are pure functions in :mod:`robo_asym.algorithms.learner`.

Randomness comes only from the generator given to the agent (shared by both parts): network
initialisation (actor, then critic, then auxiliary head), and per update the random shift, the
random convolution and the target smoothing noise; per exploring ``act`` the Gaussian noise and
the ``random_eps`` draws.

Checkpoints (:meth:`AsymmetricAgent.state_dict`, format :data:`CHECKPOINT_FORMAT`) hold the
config, the obs spec, both parts' networks, the optimisers and the counters.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from torch import nn

from robo_asym.algorithms.config import AgentConfig
from robo_asym.algorithms.learner import Learner, NonFiniteLossError, TorchBatch, batch_to_torch
from robo_asym.algorithms.policy import ActorPolicy, AgentHidden
from robo_asym.networks import Critic, ExportedPixelActor, RunningNormalizer, SequenceActor
from robo_asym.specs import ObsSpec

__all__ = [
    "CHECKPOINT_FORMAT",
    "AgentHidden",
    "AsymmetricAgent",
    "NonFiniteLossError",
    "TorchBatch",
    "batch_to_torch",
]

CHECKPOINT_FORMAT = 1
#: The keys of an agent checkpoint, in the order :meth:`AsymmetricAgent.state_dict` writes them.
CHECKPOINT_KEYS: tuple[str, ...] = (
    "format", "config", "obs_spec", "actor", "actor_target", "critic", "critic_target", "aux_head",
    "normalizers", "actor_opt", "critic_opt", "num_updates", "num_actor_updates",
)


class AsymmetricAgent:
    """Goal-conditioned TD3/DDPG agent with pixel (or state) actors and asymmetric critics.

    Args:
        cfg: hyper-parameters and kinds (validated; a mismatch with ``obs_spec`` raises
            ``ValueError``).
        obs_spec: observation shapes (``image_shape=None`` for state-only environments).
        device: where networks live and updates run.
        generator: the only source of randomness (initialisation, augmentation, target and
            exploration noise).  Its device may differ from ``device``.
    """

    def __init__(self, cfg: AgentConfig, obs_spec: ObsSpec, device: torch.device, generator: torch.Generator) -> None:
        self.policy = ActorPolicy(cfg, obs_spec, device, generator)
        self.learner = Learner(cfg, self.policy)

    # ------------------------------------------------------------------ the parts' attributes
    @property
    def cfg(self) -> AgentConfig:
        return self.learner.cfg

    @property
    def obs_spec(self) -> ObsSpec:
        return self.policy.obs_spec

    @property
    def device(self) -> torch.device:
        return self.policy.device

    @property
    def generator(self) -> torch.Generator:
        return self.policy.generator

    @property
    def actor(self) -> SequenceActor:
        return self.policy.actor

    @property
    def actor_target(self) -> SequenceActor:
        return self.policy.actor_target

    @property
    def normalizers(self) -> nn.ModuleDict:
        return self.policy.normalizers

    @property
    def proprio_norm(self) -> RunningNormalizer:
        return self.policy.proprio_norm

    @property
    def goal_norm(self) -> RunningNormalizer:
        return self.policy.goal_norm

    @property
    def state_norm(self) -> RunningNormalizer:
        return self.policy.state_norm

    @property
    def critic(self) -> Critic:
        return self.learner.critic

    @property
    def critic_target(self) -> Critic:
        return self.learner.critic_target

    @property
    def aux_head(self) -> nn.Linear | None:
        return self.learner.aux_head

    @property
    def actor_opt(self) -> torch.optim.Optimizer:
        return self.learner.actor_opt

    @property
    def critic_opt(self) -> torch.optim.Optimizer:
        return self.learner.critic_opt

    @property
    def num_q(self) -> int:
        return self.learner.num_q

    @property
    def policy_delay(self) -> int:
        return self.learner.policy_delay

    @property
    def target_noise(self) -> float:
        return self.learner.target_noise

    @property
    def num_updates(self) -> int:
        return self.learner.num_updates

    @property
    def num_actor_updates(self) -> int:
        return self.learner.num_actor_updates

    # ------------------------------------------------------------------ acting (the policy)
    def update_normalizers(self, episode_obs: Mapping[str, np.ndarray], actor_frozen: bool = False) -> None:
        """See :meth:`ActorPolicy.update_normalizers`."""
        self.policy.update_normalizers(episode_obs, actor_frozen)

    def initial_hidden(self, batch_size: int) -> AgentHidden:
        """Memory for ``batch_size`` parallel episodes before their first step."""
        return self.policy.initial_hidden(batch_size)

    def act(
        self,
        obs: Mapping[str, np.ndarray],
        hidden: AgentHidden,
        first: np.ndarray,
        explore: bool,
        weights: str = "online",
    ) -> tuple[np.ndarray, AgentHidden]:
        """One step for ``B`` parallel episodes; see :meth:`ActorPolicy.act`."""
        return self.policy.act(obs, hidden, first, explore, weights=weights)

    def actor_for_export(self, weights: str = "online") -> ExportedPixelActor:
        """A standalone CPU copy of the pixel actor with its normalisers; see :meth:`ActorPolicy.actor_for_export`."""
        return self.policy.actor_for_export(weights)

    def use_encoder_precision(self, precision: str) -> None:
        """Run every conv stack (online and target) in ``precision`` from now on, e.g. float32 to
        evaluate a bfloat16-trained agent on a CPU without native bfloat16. Weights are unchanged."""
        self.policy.use_encoder_precision(precision)
        self.learner.use_encoder_precision(precision)

    # ------------------------------------------------------------------ learning (the learner)
    def update(self, batch: Any, update_actor: bool, actor_frozen: bool = False) -> dict[str, float]:
        """One critic update, plus an actor update and target soft-update if ``update_actor`` (only the
        critic's target with ``actor_frozen``); see :meth:`Learner.update`."""
        return self.learner.update(batch, update_actor, actor_frozen)

    def critic_value(self, obs_seq: Mapping[str, np.ndarray], actions: np.ndarray) -> np.ndarray:
        """The first critic head's ``Q(c_t, g, a_t)`` along one episode; see :meth:`Learner.critic_value`."""
        return self.learner.critic_value(obs_seq, actions)

    def encoder_images_per_update(
        self, batch_size: int, num_frames: int, burn_in: int, update_actor: bool
    ) -> dict[str, int]:
        """CNN images of one update; see :meth:`Learner.encoder_images_per_update`."""
        return self.learner.encoder_images_per_update(batch_size, num_frames, burn_in, update_actor)

    def num_parameters(self) -> dict[str, int]:
        """Trainable parameter counts: ``actor``, ``critic``, ``aux_head`` and ``total``."""
        counts = {"actor": self.policy.num_parameters(), **self.learner.num_parameters()}
        counts["total"] = sum(counts.values())
        return counts

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Networks, targets, optimisers, normalisers, counters, config and obs spec.

        The generator is not included (it belongs to the caller).
        """
        parts = {
            "format": CHECKPOINT_FORMAT,
            "config": self.cfg.to_dict(),
            "obs_spec": self.obs_spec.to_dict(),
            **self.policy.state_dict(),
            **self.learner.state_dict(),
        }
        return {key: parts[key] for key in CHECKPOINT_KEYS}

    def load_state_dict(self, d: Mapping[str, Any], strict_config: bool = True) -> None:
        """Restore :meth:`state_dict` output.

        With ``strict_config`` (default) every config field must match, otherwise
        ``ValueError`` lists the differing fields (a field the checkpoint predates counts as its
        default); with ``strict_config=False`` only the tensors have to fit (e.g. to resume with a
        different learning rate).
        """
        if d.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"checkpoint format {d.get('format')!r} is not {CHECKPOINT_FORMAT}")
        if ObsSpec.from_dict(d["obs_spec"]) != self.obs_spec:
            raise ValueError(f"checkpoint obs_spec {d['obs_spec']} != agent's {self.obs_spec.to_dict()}")
        if strict_config:
            mine = self.cfg.to_dict()
            theirs = AgentConfig.from_dict(d["config"]).to_dict()
            diff = sorted(k for k in set(mine) | set(theirs) if mine.get(k) != theirs.get(k))
            if diff:
                raise ValueError(f"checkpoint config differs in fields {diff}; pass strict_config=False to ignore")
        self.policy.load_state_dict(d)
        self.learner.load_state_dict(d)
