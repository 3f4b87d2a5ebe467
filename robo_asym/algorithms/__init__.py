"""Learning algorithms: the asymmetric TD3/DDPG agent (a policy plus a learner) and its configuration.

Imports only ``torch``/``numpy`` and :mod:`robo_asym.specs` / :mod:`robo_asym.networks`.
"""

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
from robo_asym.algorithms.learner import Learner
from robo_asym.algorithms.policy import ActorPolicy
from robo_asym.algorithms.td3 import (
    AgentHidden,
    AsymmetricAgent,
    NonFiniteLossError,
    TorchBatch,
    batch_to_torch,
)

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
