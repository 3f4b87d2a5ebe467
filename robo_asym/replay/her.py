"""Hindsight experience replay (Andrychowicz et al., 2017) for sequence samples.

Pure, vectorised functions over a :class:`~robo_asym.replay.buffer.SequenceSample`: no
environment, no callbacks other than a vectorised ``reward_fn``.

Each sequence gets ONE goal, shared by every step, so a recurrent policy/critic sees a
constant goal over its window, as it would in a real episode.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from robo_asym.replay.buffer import SequenceSample
from robo_asym.specs import ACHIEVED_GOAL, DESIRED_GOAL

__all__ = ["HER_STRATEGIES", "HerBatch", "relabel", "relabel_probability"]

#: Goal-selection strategies accepted by :func:`relabel`.
HER_STRATEGIES: tuple[str, ...] = ("future", "final", "episode", "none")

RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


class HerBatch(NamedTuple):
    """A relabelled training batch. ``S = burn_in + seq_len``.

    Attributes:
        obs: key -> ``(B, S + 1, ...)``; the sample's observations, except ``desired_goal``
            which is replaced by :attr:`goal` broadcast to float32 ``(B, S + 1, 3)``.
        goal: float32 ``(B, 3)`` the single goal of each sequence.
        action: float32 ``(B, S, A)``.
        reward: float32 ``(B, S)``; ``reward_fn(achieved_goal[:, i + 1], goal)``, 0 on padding.
        is_first: bool ``(B, S + 1)``.
        valid: bool ``(B, S + 1)``.
        train_mask: bool ``(B, S)``.
        relabelled: bool ``(B,)``; True where the goal was replaced by an achieved goal.
        demo: bool ``(B,)``; True where the sequence comes from a demonstration episode.
    """

    obs: dict[str, np.ndarray]
    goal: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    is_first: np.ndarray
    valid: np.ndarray
    train_mask: np.ndarray
    relabelled: np.ndarray
    demo: np.ndarray


def _check_k(k: int) -> int:
    """Validate the HER ratio ``k`` (relabelled : original goals)."""
    if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 0:
        raise ValueError(f"k must be an integer >= 0 (e.g. 4 for an 80% relabel rate), got {k!r}")
    return int(k)


def relabel_probability(k: int) -> float:
    """Probability of replacing a goal when relabelled goals outnumber originals ``k : 1``.

    ``1 - 1 / (1 + k)``; ``k = 4`` gives 0.8 (Andrychowicz et al., 2017), ``k = 0`` gives 0.

    Raises:
        ValueError: if ``k`` is not an integer >= 0.
    """
    return 1.0 - 1.0 / (1.0 + _check_k(k))


def relabel(
    sample: SequenceSample,
    strategy: str,
    k: int,
    rng: np.random.Generator,
    reward_fn: RewardFn,
) -> HerBatch:
    """Give each sequence one goal (possibly a hindsight one) and recompute all rewards.

    With probability :func:`relabel_probability` ``(k)`` per sequence, the goal becomes an
    achieved goal of the same episode at index ``g`` (``T`` = episode length, ``t0`` =
    ``sample.start``, window transitions ``t0 - burn_in .. t0 + seq_len - 1``):

    - ``"future"``: ``g`` uniform in ``[t0 + seq_len, T]``. The lower bound is the window's
      LAST next-observation, so the goal lies at or after the outcome of EVERY step of the
      sequence (never in the past of any step). This is stricter than per-transition HER
      (which draws from after each step separately) because the goal is shared by the whole
      sequence.
    - ``"final"``: ``g = T``.
    - ``"episode"``: ``g`` uniform in ``[0, T]``.
    - ``"none"``: never relabel (``rng`` is not used).

    Otherwise the stored desired goal ``sample.obs["desired_goal"][:, -1]`` is kept.

    Args:
        sample: windows from :meth:`EpisodeReplay.sample`; not modified.
        strategy: one of :data:`HER_STRATEGIES`.
        k: relabelled-to-original goal ratio (>= 0).
        rng: the only source of randomness.
        reward_fn: ``reward_fn(achieved (..., 3), desired (..., 3)) -> (...)`` reward,
            vectorised over leading dims; called once with ``(B, S, 3)`` arrays.

    Returns:
        A :class:`HerBatch`.

    Raises:
        ValueError: on an unknown strategy, bad ``k``, a non-Generator ``rng``, or a
            ``reward_fn`` that does not return shape ``(B, S)``.
    """
    p = _check_relabel_args(strategy, k, rng)
    desired = np.asarray(sample.obs[DESIRED_GOAL])
    achieved = np.asarray(sample.obs[ACHIEVED_GOAL])
    b, s_plus_1 = desired.shape[:2]
    train_mask = _checked_train_mask(sample, b, s_plus_1 - 1)
    goal, relabelled = _choose_goals(sample, desired, train_mask, strategy, p, rng)
    reward = _window_rewards(sample, achieved, goal, reward_fn, (b, s_plus_1 - 1))
    obs = dict(sample.obs)
    obs[DESIRED_GOAL] = np.repeat(goal[:, None, :], s_plus_1, axis=1)
    return HerBatch(
        obs=obs,
        goal=goal,
        action=sample.action,
        reward=reward,
        is_first=sample.is_first,
        valid=sample.valid,
        train_mask=sample.train_mask,
        relabelled=relabelled,
        demo=np.asarray(sample.demo, dtype=bool),
    )


def _check_relabel_args(strategy: str, k: int, rng: np.random.Generator) -> float:
    """Validate :func:`relabel`'s strategy, ``k`` and ``rng``; return the relabel probability."""
    if strategy not in HER_STRATEGIES:
        raise ValueError(f"unknown HER strategy {strategy!r}; valid choices: {HER_STRATEGIES}")
    p = relabel_probability(k)
    if strategy != "none" and not isinstance(rng, np.random.Generator):
        raise ValueError(
            f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got "
            f"{type(rng).__name__}"
        )
    return p


def _checked_train_mask(sample: SequenceSample, b: int, s: int) -> np.ndarray:
    """``sample.train_mask`` as an array, checked to have shape ``(b, s)``."""
    train_mask = np.asarray(sample.train_mask)
    if train_mask.shape != (b, s):
        raise ValueError(
            f"sample.train_mask must have shape (B, S) = {(b, s)}, got {train_mask.shape}"
        )
    return train_mask


def _choose_goals(
    sample: SequenceSample,
    desired: np.ndarray,
    train_mask: np.ndarray,
    strategy: str,
    p: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """float32 ``(B, 3)`` goal per sequence and bool ``(B,)`` flags of the relabelled ones."""
    start = np.asarray(sample.start, dtype=np.int64)
    length = np.asarray(sample.length, dtype=np.int64)
    future_ag = np.asarray(sample.future_achieved_goal)
    b = desired.shape[0]
    goal = desired[:, -1].astype(np.float32, copy=True)
    relabelled = np.zeros((b,), dtype=bool)
    if strategy != "none" and p > 0.0:
        relabelled = rng.random(b) < p
        g_idx = _goal_index(strategy, start, length, train_mask, rng)
        hindsight = future_ag[np.arange(b), g_idx].astype(np.float32, copy=False)
        goal[relabelled] = hindsight[relabelled]
    return goal, relabelled


def _goal_index(
    strategy: str,
    start: np.ndarray,
    length: np.ndarray,
    train_mask: np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """Index into ``future_achieved_goal`` of each sequence's hindsight goal (see :func:`relabel`)."""
    if strategy == "future":
        seq_len = train_mask.sum(axis=1).astype(np.int64)
        low = start + seq_len  # index of the window's last next-observation
        if np.any(low > length):
            raise ValueError(
                "sample windows end after their episode (start + seq_len > length); "
                "was the sample built by EpisodeReplay.sample?"
            )
        return rng.integers(low, length + 1)
    if strategy == "final":
        return length
    return rng.integers(0, length + 1)  # "episode"


def _window_rewards(
    sample: SequenceSample,
    achieved: np.ndarray,
    goal: np.ndarray,
    reward_fn: RewardFn,
    shape: tuple[int, int],
) -> np.ndarray:
    """float32 ``shape = (B, S)`` ``reward_fn(achieved[:, i + 1], goal)``, 0 on padding transitions."""
    next_achieved = achieved[:, 1:]
    goal_steps = np.broadcast_to(goal[:, None, :], next_achieved.shape)
    reward = np.asarray(reward_fn(next_achieved, goal_steps), dtype=np.float32)
    if reward.shape != shape:
        raise ValueError(
            f"reward_fn must return one reward per transition, shape (B, S) = {shape}, got "
            f"{reward.shape}"
        )
    # Transition i is padding exactly when the frame it starts from is padding.
    return np.where(np.asarray(sample.valid)[:, :-1], reward, np.float32(0.0)).astype(np.float32)
