"""Goal-conditioned reward functions shared by the environment and hindsight relabelling.

Pure numpy, vectorised over any leading batch shape, so the same function can score one
environment step or a whole ``(B, S)`` batch of relabelled transitions.
"""

from __future__ import annotations

import numpy as np

__all__ = ["sparse_goal_reward"]


def sparse_goal_reward(
    achieved: np.ndarray, desired: np.ndarray, threshold: float = 0.05
) -> np.ndarray:
    """Sparse goal reward ``-(||achieved - desired|| > threshold)``.

    Args:
        achieved: achieved goals, shape ``(..., G)`` (``G = 3`` for Fetch tasks).
        desired: desired goals, shape ``(..., G)``, broadcastable against ``achieved``.
        threshold: success radius in the goal's units (metres for Fetch); must be > 0.

    Returns:
        float32 array of the broadcast leading shape ``(...)``: ``0.0`` where the goal is
        reached (distance <= threshold) and ``-1.0`` elsewhere.

    Raises:
        ValueError: if the trailing (goal) dimensions differ, the leading shapes do not
            broadcast, or ``threshold`` is not a positive finite number.
    """
    a = np.asarray(achieved, dtype=np.float64)
    d = np.asarray(desired, dtype=np.float64)
    if a.ndim < 1 or d.ndim < 1:
        raise ValueError(
            "achieved and desired must have a trailing goal dimension, got shapes "
            f"{a.shape} and {d.shape}"
        )
    if a.shape[-1] != d.shape[-1]:
        raise ValueError(
            f"achieved and desired goal dimensions differ: {a.shape[-1]} vs {d.shape[-1]} "
            f"(shapes {a.shape} and {d.shape})"
        )
    if not (np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a positive finite number, got {threshold!r}")
    try:
        diff = a - d
    except ValueError as exc:
        raise ValueError(
            f"achieved {a.shape} and desired {d.shape} leading shapes do not broadcast"
        ) from exc
    dist = np.linalg.norm(diff, axis=-1)
    return -(dist > threshold).astype(np.float32)
