"""Running mean / standard-deviation normalisers for vector observations.

Andrychowicz et al. 2017, "Hindsight Experience Replay" (and the OpenAI baselines ``her``
implementation) normalise observations and goals with running statistics and clip:

    x_hat = clip((x - mu) / max(sigma, eps), -c, c),     c = 5, eps = 0.01,

where ``mu`` and ``sigma^2`` are the mean and (population) variance of every vector seen so
far.  The statistics are merged batch-wise with Chan et al.'s parallel variance formula

    n = n_a + n_b,   delta = mu_b - mu_a,   mu = mu_a + delta * n_b / n,
    M2 = M2_a + M2_b + delta^2 * n_a * n_b / n,   sigma^2 = M2 / n,

accumulated in float64 so that millions of samples do not lose precision.  Everything is a
registered buffer: it is saved in ``state_dict`` and travels with an exported actor.  The
statistics only change through :meth:`RunningNormalizer.update`, never through gradients.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor, nn


class RunningNormalizer(nn.Module):
    """Normalise vectors of size ``dim`` with running statistics, then clip.

    ``forward`` accepts any leading shape ``(..., dim)`` and returns float32 of the same shape.
    Before any :meth:`update` the normaliser is the identity followed by the clip
    (mean 0, std 1).
    """

    count: Tensor
    mean: Tensor
    m2: Tensor
    mean_f32: Tensor
    std_f32: Tensor

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 0.01) -> None:
        super().__init__()
        if dim <= 0:
            raise ValueError(f"dim must be positive, got {dim}")
        if clip <= 0 or eps <= 0:
            raise ValueError(f"clip and eps must be positive, got clip={clip}, eps={eps}")
        self.dim = int(dim)
        self.clip = float(clip)
        self.eps = float(eps)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("m2", torch.zeros(dim, dtype=torch.float64))
        # float32 copies used by forward (kept in sync by update / load_state_dict).
        self.register_buffer("mean_f32", torch.zeros(dim, dtype=torch.float32))
        self.register_buffer("std_f32", torch.ones(dim, dtype=torch.float32))

    def reset(self) -> None:
        """Forget all statistics (back to mean 0, std 1)."""
        with torch.no_grad():
            self.count.zero_()
            self.mean.zero_()
            self.m2.zero_()
            self.mean_f32.zero_()
            self.std_f32.fill_(1.0)

    @torch.no_grad()
    def update(self, x: np.ndarray | Tensor) -> None:
        """Merge the statistics of ``x`` of shape ``(..., dim)`` into the running ones.

        Non-finite rows are rejected with ``ValueError`` rather than silently poisoning the
        statistics.
        """
        arr = x.detach().cpu().numpy() if isinstance(x, Tensor) else np.asarray(x)
        if arr.shape[-1:] != (self.dim,):
            raise ValueError(f"expected (..., {self.dim}) values, got shape {arr.shape}")
        flat = arr.reshape(-1, self.dim).astype(np.float64)
        n_b = flat.shape[0]
        if n_b == 0:
            return
        if not np.isfinite(flat).all():
            raise ValueError("normaliser update received non-finite values")
        mean_b = flat.mean(axis=0)
        m2_b = ((flat - mean_b) ** 2).sum(axis=0)
        n_a = float(self.count.item())
        mean_a = self.mean.cpu().numpy()
        m2_a = self.m2.cpu().numpy()
        n = n_a + n_b
        delta = mean_b - mean_a
        mean = mean_a + delta * (n_b / n)
        m2 = m2_a + m2_b + delta**2 * (n_a * n_b / n)
        self.count.fill_(n)
        self.mean.copy_(torch.from_numpy(mean))
        self.m2.copy_(torch.from_numpy(m2))
        self._sync_f32()

    def _sync_f32(self) -> None:
        n = float(self.count.item())
        if n > 0:
            var = self.m2 / n
            std = var.clamp_min(0.0).sqrt().clamp_min(self.eps)
            self.mean_f32.copy_(self.mean.float())
            self.std_f32.copy_(std.float())
        else:
            self.mean_f32.zero_()
            self.std_f32.fill_(1.0)

    def _load_from_state_dict(self, *args: Any, **kwargs: Any) -> None:
        super()._load_from_state_dict(*args, **kwargs)
        with torch.no_grad():
            self._sync_f32()

    def forward(self, x: Tensor) -> Tensor:
        """``(..., dim)`` -> ``(..., dim)`` float32: ``clip((x - mu) / sigma, -c, c)``."""
        return ((x.float() - self.mean_f32) / self.std_f32).clamp(-self.clip, self.clip)

    def extra_repr(self) -> str:
        return f"dim={self.dim}, clip={self.clip}, eps={self.eps}"
