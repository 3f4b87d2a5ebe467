"""Recurrent cores with an explicit hidden state that resets at episode starts.

A history ``h_t = (o_0, a_0, ..., a_{t-1}, o_t)`` is summarised by a recurrent cell

    c_t = f_theta(x_t, first_t ? 0 : c_{t-1}),        x_t = [phi(o_t), a_{t-1}],

where ``first_t`` marks step 0 of an episode.  The reset is applied *inside* the step, at
every step, so a batch of sequences that cross episode boundaries, a single rollout step and
a traced export all obey the same rule.  Cells: GRU (Cho et al. 2014) or LSTM (Hochreiter &
Schmidhuber 1997), as used for memory-based RL by Ni et al. 2022, "Recurrent Model-Free RL
Can Be a Strong Baseline for Many POMDPs" (pomdp-baselines).

Hidden state: a tuple of tensors, ``(h,)`` for GRU and ``(h, c)`` for LSTM, each ``(B, H)``.
Training sequences use R2D2's zero-state-with-burn-in recipe (Kapturowski et al. 2019,
"Recurrent Experience Replay in Distributed RL"): the caller runs the first ``burn_in``
steps under ``torch.no_grad`` and continues from the (detached) state it returns.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from robo_asym.algorithms.kinds import CORE_KINDS, CoreKind

RecurrentState = tuple[Tensor, ...]


class RecurrentCore(nn.Module):
    """GRU or LSTM cell unrolled over ``(B, T, input_dim)`` with resets at ``first``."""

    def __init__(self, kind: CoreKind, input_dim: int, hidden_dim: int) -> None:
        super().__init__()
        if kind not in CORE_KINDS:
            raise ValueError(f"unknown recurrent core {kind!r}; choose one of {CORE_KINDS}")
        if input_dim <= 0 or hidden_dim <= 0:
            raise ValueError(f"dims must be positive, got input={input_dim}, hidden={hidden_dim}")
        self.kind = kind
        self.input_dim = int(input_dim)
        self.hidden_dim = int(hidden_dim)
        self.cell: nn.Module = (
            nn.GRUCell(input_dim, hidden_dim) if kind == "gru" else nn.LSTMCell(input_dim, hidden_dim)
        )

    @property
    def num_state_tensors(self) -> int:
        """1 for GRU ``(h,)``, 2 for LSTM ``(h, c)``."""
        return 1 if self.kind == "gru" else 2

    def initial_state(self, batch_size: int, device: torch.device | None = None) -> RecurrentState:
        """Zeros: ``num_state_tensors`` tensors of shape ``(B, hidden_dim)``."""
        dev = device if device is not None else self.cell.weight_ih.device
        return tuple(
            torch.zeros(batch_size, self.hidden_dim, device=dev)
            for _ in range(self.num_state_tensors)
        )

    def forward(self, x: Tensor, state: RecurrentState, first: Tensor) -> tuple[Tensor, RecurrentState]:
        """Unroll over time.

        Args:
            x: ``(B, T, input_dim)`` inputs.
            state: hidden state before step 0, each ``(B, hidden_dim)``.
            first: bool ``(B, T)``; where True the state is zeroed before that step.

        Returns:
            outputs ``(B, T, hidden_dim)`` (the ``h`` of every step) and the final state.
        """
        if torch.jit.is_tracing():  # shapes are symbolic while tracing an export
            pass
        elif x.dim() != 3 or x.shape[-1] != self.input_dim:
            raise ValueError(f"expected (B, T, {self.input_dim}) inputs, got {tuple(x.shape)}")
        elif first.shape != x.shape[:2]:
            raise ValueError(f"first must be (B, T) = {tuple(x.shape[:2])}, got {tuple(first.shape)}")
        elif len(state) != self.num_state_tensors:
            raise ValueError(
                f"{self.kind} state needs {self.num_state_tensors} tensors, got {len(state)}"
            )
        keep = (~first).to(x.dtype).unsqueeze(-1)  # (B, T, 1)
        outs: list[Tensor] = []
        if self.kind == "gru":
            (h,) = state
            for t in range(x.shape[1]):
                h = self.cell(x[:, t], h * keep[:, t])
                outs.append(h)
            new_state: RecurrentState = (h,)
        else:
            h, c = state
            for t in range(x.shape[1]):
                k = keep[:, t]
                h, c = self.cell(x[:, t], (h * k, c * k))
                outs.append(h)
            new_state = (h, c)
        return torch.stack(outs, dim=1), new_state
