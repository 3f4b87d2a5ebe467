"""Learning algorithms: the asymmetric TD3/DDPG agent (a policy plus a learner) and its configuration.

Imports only ``torch``/``numpy`` and :mod:`robo_asym.specs` / :mod:`robo_asym.networks`. The configuration
(:mod:`robo_asym.algorithms.config`, with the network kinds of :mod:`robo_asym.algorithms.kinds`) is torch-free
and imported eagerly; the agent, the learner and the policy are imported on first access (module
``__getattr__``), so that building a config (``robo-asym train --help``) never imports torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from robo_asym._lazy import lazy_exports
from robo_asym.algorithms.config import (
    ACTOR_KINDS,
    ACTOR_WEIGHTS,
    ALGO_KINDS,
    CORE_KINDS,
    CRITIC_KINDS,
    ENCODER_PRECISIONS,
    STRONG_AUG_MODES,
    AgentConfig,
)

if TYPE_CHECKING:
    from robo_asym.algorithms.learner import Learner
    from robo_asym.algorithms.policy import ActorPolicy
    from robo_asym.algorithms.td3 import (
        AgentHidden,
        AsymmetricAgent,
        NonFiniteLossError,
        TorchBatch,
        batch_to_torch,
    )

#: The torch-side names and the submodule each is imported from on first access.
_LAZY = {
    "Learner": "learner",
    "ActorPolicy": "policy",
    "AgentHidden": "td3",
    "AsymmetricAgent": "td3",
    "NonFiniteLossError": "td3",
    "TorchBatch": "td3",
    "batch_to_torch": "td3",
}

__all__ = [
    "ACTOR_KINDS",
    "ACTOR_WEIGHTS",
    "ALGO_KINDS",
    "CORE_KINDS",
    "CRITIC_KINDS",
    "ENCODER_PRECISIONS",
    "STRONG_AUG_MODES",
    "ActorPolicy",
    "AgentConfig",
    "AgentHidden",
    "AsymmetricAgent",
    "Learner",
    "NonFiniteLossError",
    "TorchBatch",
    "batch_to_torch",
]


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, __all__)
