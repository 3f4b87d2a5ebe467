"""POMDPs as arrays and the exact belief filter (the forward algorithm)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_ATOL = 1e-9


def _check_stochastic(name: str, arr: np.ndarray) -> None:
    """Raise ValueError unless the last axis of ``arr`` holds probability distributions."""
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite entries")
    if np.any(arr < 0):
        raise ValueError(f"{name} has negative probabilities (min {arr.min():.3g})")
    sums = np.atleast_1d(arr.sum(axis=-1))
    bad = np.argwhere(np.abs(sums - 1.0) > _ATOL)
    if bad.size:
        if arr.ndim == 1:
            raise ValueError(f"{name} must sum to 1, sums to {float(sums[0]):.6g}")
        idx = tuple(int(i) for i in bad[0])
        raise ValueError(f"{name} rows must sum to 1: {name}[{idx}] sums to {float(sums[idx]):.6g}")


def _frozen(x) -> np.ndarray:
    arr = np.array(x, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class POMDP:
    """A finite discounted POMDP.

    ``T[a, s, s']`` = P(s' | s, a); ``O[a, s', o]`` = P(o | s', a) (the observation follows the action into
    ``s'``); ``R[s, a]`` the expected reward; ``b0[s]`` the initial state distribution; ``gamma`` in [0, 1).
    Arrays are copied and made read-only; construction raises ValueError on bad shapes or distributions.
    """

    T: np.ndarray
    O: np.ndarray  # noqa: E741
    R: np.ndarray
    b0: np.ndarray
    gamma: float
    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    name: str = "pomdp"

    def __post_init__(self) -> None:
        for field in ("T", "O", "R", "b0"):
            object.__setattr__(self, field, _frozen(getattr(self, field)))
        for field in ("states", "actions", "observations"):
            object.__setattr__(self, field, tuple(str(x) for x in getattr(self, field)))
        self._validate()

    def _validate(self) -> None:
        n_s, n_a, n_o = len(self.states), len(self.actions), len(self.observations)
        if min(n_s, n_a, n_o) == 0:
            raise ValueError("need at least one state, action and observation name")
        expected = {"T": (n_a, n_s, n_s), "O": (n_a, n_s, n_o), "R": (n_s, n_a), "b0": (n_s,)}
        for field, shape in expected.items():
            got = getattr(self, field).shape
            if got != shape:
                raise ValueError(f"{field} has shape {got}, expected {shape} for |A|={n_a}, |S|={n_s}, |O|={n_o}")
        _check_stochastic("T", self.T)
        _check_stochastic("O", self.O)
        _check_stochastic("b0", self.b0)
        if not np.all(np.isfinite(self.R)):
            raise ValueError("R has non-finite entries")
        if not 0.0 <= float(self.gamma) < 1.0:
            raise ValueError(f"gamma must lie in [0, 1), got {self.gamma}")
        for field in ("states", "actions", "observations"):
            names = getattr(self, field)
            if len(set(names)) != len(names):
                raise ValueError(f"{field} names must be unique: {names}")

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_actions(self) -> int:
        return len(self.actions)

    @property
    def n_obs(self) -> int:
        return len(self.observations)

    def index(self, kind: str, name: str | int) -> int:
        """Index of a state/action/observation given its name (ints pass through)."""
        if isinstance(name, int | np.integer):
            return int(name)
        names = {"state": self.states, "action": self.actions, "obs": self.observations}[kind]
        if name not in names:
            raise ValueError(f"unknown {kind} {name!r}; known: {names}")
        return names.index(name)

    def sample(self, rng: np.random.Generator, s: int, a: int) -> tuple[int, int, float]:
        """One step from state ``s`` under action ``a``: (s', o, r), drawn from ``rng``."""
        s2 = int(rng.choice(self.n_states, p=self.T[a, s]))
        o = int(rng.choice(self.n_obs, p=self.O[a, s2]))
        return s2, o, float(self.R[s, a])


def obs_likelihood(pomdp: POMDP, b: np.ndarray, a: int) -> np.ndarray:
    """P(o | b, a) for every o: sum_{s'} O[a, s', o] sum_s T[a, s, s'] b(s)."""
    return (np.asarray(b, dtype=float) @ pomdp.T[a]) @ pomdp.O[a]


def belief_update(pomdp: POMDP, b: np.ndarray, a: int | str, o: int | str) -> np.ndarray:
    """Exact Bayes filter: b'(s') ∝ O[a, s', o] sum_s T[a, s, s'] b(s). Raises ValueError if P(o | b, a) = 0."""
    a, o = pomdp.index("action", a), pomdp.index("obs", o)
    unnorm = pomdp.O[a, :, o] * (np.asarray(b, dtype=float) @ pomdp.T[a])
    z = unnorm.sum()
    if z <= 0.0:
        raise ValueError(f"observation {pomdp.observations[o]!r} has probability 0 after action {pomdp.actions[a]!r}")
    return unnorm / z


def belief_filter(pomdp: POMDP, history: Sequence[tuple[int | str, int | str]], b0=None) -> list[np.ndarray]:
    """Beliefs along a history [(a_0, o_1), (a_1, o_2), ...]: returns [b_0, b_1, ..., b_t]."""
    beliefs = [pomdp.b0.copy() if b0 is None else np.asarray(b0, dtype=float)]
    for a, o in history:
        beliefs.append(belief_update(pomdp, beliefs[-1], a, o))
    return beliefs
