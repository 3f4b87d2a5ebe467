"""Goal-conditioned Q-ensembles for asymmetric actor-critic.

Three critic kinds (``Critic.kind``), each an ensemble of ``num_q`` MLP heads (2 for TD3's
clipped double-Q, Fujimoto et al. 2018; 1 for DDPG, Lillicrap et al. 2016):

``"state"``  Q_j(s_t, g, a) - Pinto et al. 2018, "Asymmetric Actor Critic for Image-Based
    Robot Learning".  Input ``[s_t, g, a]`` ``(..., D + G + A)``; no image, no history.
``"history-state"``  Q_j(h_t, s_t, g, a) - Baisero & Amato 2022, "Unbiased Asymmetric
    Reinforcement Learning under Partial Observability": conditioning on the state alone is
    biased when the actor is history-based; conditioning on (history, state) is unbiased.
    Input ``[c_t, s_t, g, a]``.
``"history"``  Q_j(h_t, g, a) - the symmetric memory-based baseline (Ni et al. 2022).
    Input ``[c_t, g, a]``.

``c_t`` is the output of the critic's own :class:`HistoryEncoder` (Ni et al. 2022 found
separate actor/critic history encoders best):

    z_t = CNN_Q(image_t)                 (B, T, F)    [or the actor's CNN, detached]
    c_t = RNN_Q([z_t, proprio_t, first_t ? 0 : a_{t-1}], first_t ? 0 : c_{t-1})   (B, T, H)

The goal enters only the heads, so HER relabelling never changes ``c_t``.  All heads share
one history encoder (as DrQ-v2's twin heads share one image encoder).

A kind is defined by which inputs its heads read (:data:`CRITIC_READS`); everything else (the
agent config's checks, which observations a learner prepares, the image counts) follows from
that table.  Adding a kind that reads a combination of ``c_t`` and ``s_t`` is one entry in
:data:`CriticKind` and one row in :data:`CRITIC_READS`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from robo_asym.algorithms.kinds import CRITIC_KINDS, CRITIC_READS, CoreKind, CriticKind, EncoderHead
from robo_asym.algorithms.kinds import HISTORY_CRITIC_KINDS as HISTORY_CRITIC_KINDS
from robo_asym.algorithms.kinds import CriticReads as CriticReads
from robo_asym.networks.encoders import ConvEncoder, mlp
from robo_asym.networks.recurrent import RecurrentCore, RecurrentState


class HistoryEncoder(nn.Module):
    """Critic-side history summary ``c_t`` from pixels, proprio and previous actions.

    With ``image_shape`` given it owns a CNN and ``forward`` takes uint8 images
    ``(B, T, H, W, 3)``; with ``image_shape=None`` it takes precomputed image features
    ``(B, T, feature_dim)`` (the actor's CNN output), which it detaches.
    """

    def __init__(
        self,
        image_shape: tuple[int, int, int] | None,
        proprio_dim: int,
        action_dim: int,
        core: CoreKind = "gru",
        rnn_hidden_dim: int = 128,
        encoder_channels: int = 32,
        encoder_strides: Sequence[int] = (2, 2, 1, 1),
        feature_dim: int = 64,
        encoder_head: EncoderHead = "flatten",
    ) -> None:
        super().__init__()
        self.proprio_dim, self.action_dim, self.feature_dim = proprio_dim, action_dim, feature_dim
        self.encoder: ConvEncoder | None = (
            ConvEncoder(image_shape, encoder_channels, encoder_strides, feature_dim, encoder_head)
            if image_shape is not None
            else None
        )
        self.core = RecurrentCore(core, feature_dim + proprio_dim + action_dim, rnn_hidden_dim)
        self.out_dim = rnn_hidden_dim

    @property
    def owns_encoder(self) -> bool:
        """True when this encoder has its own CNN (takes images, not features)."""
        return self.encoder is not None

    def initial_state(self, batch_size: int, device: torch.device | None = None) -> RecurrentState:
        """Zero recurrent state, each ``(B, H)``."""
        return self.core.initial_state(batch_size, device)

    def forward(
        self,
        pixels: Tensor,
        proprio: Tensor,
        prev_action: Tensor,
        state: RecurrentState,
        first: Tensor,
    ) -> tuple[Tensor, RecurrentState]:
        """``pixels``: uint8 ``(B, T, H, W, 3)`` (own CNN) or features ``(B, T, F)``;
        ``proprio`` ``(B, T, P)`` normalised; ``prev_action`` ``(B, T, A)``; ``first``
        ``(B, T)``.  Returns ``c`` ``(B, T, H)`` and the final recurrent state."""
        if self.encoder is not None:
            if pixels.dtype != torch.uint8:
                raise ValueError(f"this history encoder owns a CNN and takes uint8 images, got {pixels.dtype}")
            z = self.encoder(pixels)
        else:
            if pixels.shape[-1] != self.feature_dim or pixels.dim() != 3:
                raise ValueError(
                    f"expected shared image features (B, T, {self.feature_dim}), got {tuple(pixels.shape)}"
                )
            z = pixels.detach()
        prev = prev_action * (~first).to(prev_action.dtype).unsqueeze(-1)
        return self.core(torch.cat([z, proprio, prev], dim=-1), state, first)


class Critic(nn.Module):
    """``num_q`` Q-heads of one ``kind``; ``forward(...) -> (..., num_q)``."""

    def __init__(
        self,
        kind: CriticKind,
        num_q: int,
        state_dim: int,
        goal_dim: int,
        action_dim: int,
        mlp_hidden: Sequence[int] = (256, 256),
        history: HistoryEncoder | None = None,
    ) -> None:
        super().__init__()
        if kind not in CRITIC_KINDS:
            raise ValueError(f"unknown critic kind {kind!r}; choose one of {CRITIC_KINDS}")
        if num_q < 1:
            raise ValueError(f"num_q must be >= 1, got {num_q}")
        reads = CRITIC_READS[kind]
        if reads.history != (history is not None):
            raise ValueError(f"critic {kind!r} {'needs a' if reads.history else 'takes no'} history encoder")
        self.kind = kind
        self.num_q = int(num_q)
        self.uses_state = reads.state
        self.history = history
        in_dim = goal_dim + action_dim
        if self.uses_state:
            in_dim += state_dim
        if history is not None:
            in_dim += history.out_dim
        self.in_dim = in_dim
        self.heads = nn.ModuleList(mlp(in_dim, mlp_hidden, 1) for _ in range(num_q))

    def forward(
        self,
        history_features: Tensor | None,
        state: Tensor | None,
        desired_goal: Tensor,
        action: Tensor,
    ) -> Tensor:
        """Q-values ``(..., num_q)`` from ``c_t`` ``(..., H)`` (history kinds only), normalised
        ``s_t`` ``(..., D)`` (state kinds only), normalised ``g`` ``(..., G)`` and ``a``
        ``(..., A)``.  Passing an input the kind does not use is a ``ValueError``."""
        parts: list[Tensor] = []
        if self.history is not None:
            if history_features is None:
                raise ValueError(f"critic {self.kind!r} needs history features")
            parts.append(history_features)
        elif history_features is not None:
            raise ValueError(f"critic {self.kind!r} takes no history/image features")
        if self.uses_state:
            if state is None:
                raise ValueError(f"critic {self.kind!r} needs the state")
            parts.append(state)
        elif state is not None:
            raise ValueError(f"critic {self.kind!r} takes no state")
        x = torch.cat(parts + [desired_goal, action], dim=-1)
        return torch.cat([head(x) for head in self.heads], dim=-1)
