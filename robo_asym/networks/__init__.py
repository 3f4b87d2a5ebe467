"""Neural network building blocks: pixel encoder, recurrent cores, actors, critics, normalisers.

This package imports only ``torch`` and ``numpy`` (no simulator, no gym, no viewer). The kinds
(:data:`ACTOR_KINDS`, :data:`CRITIC_KINDS`, ...) are defined, without torch, in :mod:`robo_asym.algorithms.kinds`
and re-exported here.

:func:`init_weights_` re-initialises every parameter from an explicit ``torch.Generator``
(orthogonal weights as in DrQ-v2, Yarats et al. 2021; PyTorch's default uniform
``U(-1/sqrt(H), 1/sqrt(H))`` for recurrent cells), so that network initialisation never
depends on the global RNG.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from robo_asym.algorithms.kinds import (
    ACTOR_KINDS,
    ACTOR_READS,
    CORE_KINDS,
    CRITIC_KINDS,
    CRITIC_READS,
    ENCODER_HEADS,
    ENCODER_PRECISIONS,
    HISTORY_CRITIC_KINDS,
    MAX_TILT_DEG,
    PERCEPT_ACTOR_KINDS,
    PIXEL_ACTOR_KINDS,
    TILT_FOVY_DEG,
    ActorKind,
    ActorReads,
    CoreKind,
    CriticKind,
    CriticReads,
    EncoderHead,
    EncoderPrecision,
)
from robo_asym.networks.actors import (
    ACTOR_CLASSES,
    ActorHidden,
    ActorOutput,
    ExportedPixelActor,
    FrameStackPixelActor,
    PixelActor,
    RecurrentPerceptActor,
    RecurrentPixelActor,
    SequenceActor,
    SequenceInputs,
    StateActor,
)
from robo_asym.networks.critics import Critic, HistoryEncoder
from robo_asym.networks.encoders import (
    ConvEncoder,
    SpatialSoftmax,
    apply_random_conv,
    colour_jitter,
    conv_output_hw,
    draw_random_conv,
    mlp,
    native_bfloat16,
    random_affine,
    random_conv,
    random_shift,
    set_encoder_precision,
    view_grid,
)
from robo_asym.networks.normalizer import RunningNormalizer
from robo_asym.networks.recurrent import RecurrentCore, RecurrentState

__all__ = [
    "ACTOR_CLASSES",
    "ACTOR_KINDS",
    "ACTOR_READS",
    "ActorHidden",
    "ActorKind",
    "ActorOutput",
    "ActorReads",
    "CORE_KINDS",
    "CRITIC_KINDS",
    "CRITIC_READS",
    "ConvEncoder",
    "CoreKind",
    "ENCODER_HEADS",
    "ENCODER_PRECISIONS",
    "EncoderHead",
    "EncoderPrecision",
    "Critic",
    "CriticKind",
    "CriticReads",
    "ExportedPixelActor",
    "FrameStackPixelActor",
    "HISTORY_CRITIC_KINDS",
    "HistoryEncoder",
    "PERCEPT_ACTOR_KINDS",
    "PIXEL_ACTOR_KINDS",
    "PixelActor",
    "RecurrentCore",
    "RecurrentPerceptActor",
    "RecurrentPixelActor",
    "RecurrentState",
    "RunningNormalizer",
    "SequenceActor",
    "SequenceInputs",
    "SpatialSoftmax",
    "MAX_TILT_DEG",
    "StateActor",
    "TILT_FOVY_DEG",
    "apply_random_conv",
    "colour_jitter",
    "conv_output_hw",
    "draw_random_conv",
    "init_weights_",
    "mlp",
    "native_bfloat16",
    "random_affine",
    "random_conv",
    "random_shift",
    "set_encoder_precision",
    "view_grid",
]

# Modules without parameters of their own, or whose parameters have a deterministic reset.
_NO_RANDOM_PARAMS = (nn.Sequential, nn.ModuleList, nn.ModuleDict, nn.ReLU, nn.Tanh, RunningNormalizer)


def _fill_(param: torch.Tensor, sample: torch.Tensor) -> None:
    param.copy_(sample.to(device=param.device, dtype=param.dtype))


@torch.no_grad()
def init_weights_(module: nn.Module, generator: torch.Generator) -> nn.Module:
    """Deterministically (re-)initialise all parameters of ``module`` from ``generator``.

    * ``Linear``: orthogonal weight (gain 1), zero bias.
    * ``Conv2d``: orthogonal weight on the ``(out, in * k * k)`` matrix, gain
      ``sqrt(2)`` (ReLU), zero bias.
    * ``GRUCell`` / ``LSTMCell``: every tensor ``U(-1/sqrt(H), 1/sqrt(H))``.
    * ``LayerNorm``: weight 1, bias 0.
    * ``SpatialSoftmax``: temperature 1.

    Samples are drawn on ``generator.device`` and copied, so a CPU generator initialises
    networks on any device.  A module type not listed above that owns parameters raises
    ``ValueError`` (rather than silently keeping a global-RNG initialisation).
    """
    gdev = generator.device
    for name, m in module.named_modules():
        if isinstance(m, (nn.Linear, nn.Conv2d)):
            gain = math.sqrt(2.0) if isinstance(m, nn.Conv2d) else 1.0
            w = torch.empty(m.weight.shape, device=gdev)
            nn.init.orthogonal_(w, gain=gain, generator=generator)
            _fill_(m.weight, w)
            if m.bias is not None:
                m.bias.zero_()
        elif isinstance(m, (nn.GRUCell, nn.LSTMCell)):
            bound = 1.0 / math.sqrt(m.hidden_size)
            for p in m.parameters(recurse=False):
                w = torch.empty(p.shape, device=gdev)
                nn.init.uniform_(w, -bound, bound, generator=generator)
                _fill_(p, w)
        elif isinstance(m, nn.LayerNorm):
            m.reset_parameters()
        elif isinstance(m, SpatialSoftmax):
            m.log_temperature.zero_()  # temperature 1
        elif any(True for _ in m.parameters(recurse=False)) and not isinstance(m, _NO_RANDOM_PARAMS):
            raise ValueError(
                f"init_weights_: no deterministic initialiser for {type(m).__name__} at {name!r}; "
                "supported: Linear, Conv2d, GRUCell, LSTMCell, LayerNorm, SpatialSoftmax"
            )
    return module
