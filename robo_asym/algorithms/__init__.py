"""Learning algorithms: the asymmetric TD3/DDPG agent and its configuration.

Imports only ``torch``/``numpy`` and :mod:`robo_asym.specs` / :mod:`robo_asym.networks`.
"""

from robo_asym.algorithms.config import (
    ACTOR_KINDS,
    ACTOR_WEIGHTS,
    ALGO_KINDS,
    CORE_KINDS,
    CRITIC_KINDS,
    ENCODER_PRECISIONS,
    AgentConfig,
)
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
    "AgentConfig",
    "AgentHidden",
    "AsymmetricAgent",
    "NonFiniteLossError",
    "TorchBatch",
    "batch_to_torch",
]
