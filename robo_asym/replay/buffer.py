"""Episode replay for sequence (recurrent / world-model) training.

Whole episodes are stored in fixed-size slots. Each slot holds the ``T + 1`` observations
``o_0 .. o_T`` of one episode and its ``T`` actions, so every frame is stored exactly once:
there is no separate next-observation array, a transition ``i`` is ``(o_i, a_i, o_{i+1})``.
Slots form a ring: when all are used the oldest episode is overwritten, except that episodes
added as demonstrations (``add_episode(..., demo=True)``) are never overwritten (Nair et al.
2018 keep demonstrations in their own buffer for the whole run; here they keep their slots).

Because a sampled window is always cut out of a single slot, it can never cross an episode
boundary or the ring's wrap point.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from robo_asym.io import atomic_write
from robo_asym.specs import ACHIEVED_GOAL, ObsSpec

__all__ = ["EpisodeReplay", "SequenceSample"]

_LENGTH_DTYPE = np.dtype(np.int64)
_ACTION_DTYPE = np.dtype(np.float32)
_STATE_FORMAT_VERSION = 1


class SequenceSample(NamedTuple):
    """A batch of fixed-length windows cut from stored episodes.

    With ``S = burn_in + seq_len`` and ``M = max_episode_steps``:

    Attributes:
        obs: key -> ``(B, S + 1, ...)`` copies of observations, e.g. ``image`` uint8
            ``(B, S + 1, H, W, 3)``, ``proprio`` float32 ``(B, S + 1, P)``. Frame ``j`` is
            episode step ``start - burn_in + j``; frames before step 0 repeat frame 0.
        action: float32 ``(B, S, A)``; action ``j`` is taken at frame ``j``; zeros where padded.
        is_first: bool ``(B, S + 1)``; True exactly at the real frame that is episode step 0.
        valid: bool ``(B, S + 1)``; False on padding frames (before the episode start).
        train_mask: bool ``(B, S)``; True on the last ``seq_len`` transitions (the ones losses
            use), False on burn-in transitions. All True transitions are real.
        episode_index: int64 ``(B,)`` slot ids the windows came from.
        start: int64 ``(B,)`` episode step ``t0`` of the first trained transition.
        length: int64 ``(B,)`` number of transitions ``T`` of the sampled episode.
        future_achieved_goal: float32 ``(B, M + 1, 3)`` achieved goals of the whole sampled
            episode (rows beyond ``T`` repeat row ``T``), for hindsight relabelling.
        demo: bool ``(B,)``; True where the window comes from a demonstration episode.
    """

    obs: dict[str, np.ndarray]
    action: np.ndarray
    is_first: np.ndarray
    valid: np.ndarray
    train_mask: np.ndarray
    episode_index: np.ndarray
    start: np.ndarray
    length: np.ndarray
    future_achieved_goal: np.ndarray
    demo: np.ndarray


def _check_int(name: str, value: Any, minimum: int) -> int:
    """Return ``value`` as an int, raising ValueError if it is not an integer >= ``minimum``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value}")
    return int(value)


class EpisodeReplay:
    """Slot-based ring buffer of whole episodes with sequence sampling.

    Storage (preallocated with ``np.empty`` so pages are committed lazily as slots fill),
    with ``N = capacity_steps // max_episode_steps`` slots and ``M = max_episode_steps``:

    - per observation key: ``(N, M + 1, *shape)`` of the spec's dtype;
    - actions: float32 ``(N, M, A)``;
    - lengths: int64 ``(N,)`` (``T`` of each stored episode, 0 for an empty slot);
    - demo flags: bool ``(N,)`` (True for a demonstration episode, which is never overwritten).

    Args:
        obs_spec: shapes of the environment's observation (see :class:`ObsSpec`).
        capacity_steps: total transitions the buffer is sized for; must be >=
            ``max_episode_steps``. Rounded down to a whole number of slots.
        max_episode_steps: the longest episode (``T``) that can be stored.

    Raises:
        ValueError: on a non-integer or too small ``capacity_steps`` / ``max_episode_steps``.
    """

    def __init__(self, obs_spec: ObsSpec, capacity_steps: int, max_episode_steps: int = 50) -> None:
        n_slots = self._n_slots(obs_spec, capacity_steps, max_episode_steps)
        self._spec = obs_spec
        self._shapes = obs_spec.shapes()
        self._max_steps = int(max_episode_steps)
        self._capacity_steps = int(capacity_steps)
        self._n_slots_ = n_slots
        m = self._max_steps
        self._obs: dict[str, np.ndarray] = {
            key: np.empty((n_slots, m + 1, *shape), dtype=dtype)
            for key, (shape, dtype) in self._shapes.items()
        }
        self._action = np.empty((n_slots, m, obs_spec.action_dim), dtype=_ACTION_DTYPE)
        self._length = np.zeros((n_slots,), dtype=_LENGTH_DTYPE)
        self._demo = np.zeros((n_slots,), dtype=bool)
        self._next_slot = 0  # slot the next episode is written to
        self._num_filled = 0  # slots 0 .. _num_filled - 1 hold episodes
        self._total_added = 0  # episodes ever added (including overwritten ones)

    # ------------------------------------------------------------------ sizing
    @staticmethod
    def _n_slots(obs_spec: ObsSpec, capacity_steps: int, max_episode_steps: int) -> int:
        """Validate the sizing arguments and return the number of slots."""
        if not isinstance(obs_spec, ObsSpec):
            raise ValueError(f"obs_spec must be an ObsSpec, got {type(obs_spec).__name__}")
        m = _check_int("max_episode_steps", max_episode_steps, 1)
        cap = _check_int("capacity_steps", capacity_steps, 1)
        if cap < m:
            raise ValueError(
                f"capacity_steps ({cap}) must be >= max_episode_steps ({m}) so at least one "
                "episode fits"
            )
        if obs_spec.action_dim < 1:
            raise ValueError(f"obs_spec.action_dim must be >= 1, got {obs_spec.action_dim}")
        return cap // m

    @staticmethod
    def bytes_needed(obs_spec: ObsSpec, capacity_steps: int, max_episode_steps: int = 50) -> int:
        """Bytes the buffer's arrays will occupy once full, computed without allocating.

        Equals :attr:`nbytes` of ``EpisodeReplay(obs_spec, capacity_steps, max_episode_steps)``.

        Raises:
            ValueError: on the same bad arguments as the constructor.
        """
        n_slots = EpisodeReplay._n_slots(obs_spec, capacity_steps, max_episode_steps)
        m = int(max_episode_steps)
        frame = sum(
            int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
            for shape, dtype in obs_spec.shapes().values()
        )
        per_slot = (
            (m + 1) * frame
            + m * obs_spec.action_dim * _ACTION_DTYPE.itemsize
            + _LENGTH_DTYPE.itemsize
            + 1  # demo flag
        )
        return int(n_slots) * int(per_slot)

    @property
    def nbytes(self) -> int:
        """Bytes of all allocated arrays (observations, actions, lengths, demo flags)."""
        return (
            sum(int(a.nbytes) for a in self._obs.values())
            + int(self._action.nbytes)
            + int(self._length.nbytes)
            + int(self._demo.nbytes)
        )

    # ------------------------------------------------------------------ info
    @property
    def obs_spec(self) -> ObsSpec:
        """The observation spec the buffer was built for."""
        return self._spec

    @property
    def n_slots(self) -> int:
        """Number of episode slots (``capacity_steps // max_episode_steps``)."""
        return self._n_slots_

    @property
    def max_episode_steps(self) -> int:
        """Longest storable episode (number of transitions ``T``)."""
        return self._max_steps

    @property
    def capacity_steps(self) -> int:
        """The ``capacity_steps`` the buffer was constructed with."""
        return self._capacity_steps

    @property
    def num_episodes(self) -> int:
        """Episodes currently stored (at most :attr:`n_slots`)."""
        return self._num_filled

    @property
    def num_steps(self) -> int:
        """Transitions currently stored (sum of stored episodes' ``T``)."""
        return int(self._length[: self._num_filled].sum())

    @property
    def total_episodes_added(self) -> int:
        """Episodes ever added, including ones since overwritten."""
        return self._total_added

    @property
    def num_demo_episodes(self) -> int:
        """Demonstration episodes currently stored."""
        return int(self._demo[: self._num_filled].sum())

    def __len__(self) -> int:
        """Number of stored transitions (same as :attr:`num_steps`)."""
        return self.num_steps

    # ------------------------------------------------------------------ adding
    def _validate_episode(self, episode: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """Check an episode against the spec; return (obs arrays, action array)."""
        if not isinstance(episode, Mapping) or "obs" not in episode or "action" not in episode:
            raise ValueError(
                "episode must be a mapping with keys 'obs' (dict key -> (T+1, ...)) and "
                "'action' ((T, A) float32)"
            )
        action = np.asarray(episode["action"])
        a_dim = self._spec.action_dim
        if action.ndim != 2 or action.shape[1] != a_dim:
            raise ValueError(f"episode['action'] must have shape (T, {a_dim}), got {action.shape}")
        if action.dtype != _ACTION_DTYPE:
            raise ValueError(f"episode['action'] must be float32, got {action.dtype}")
        t = action.shape[0]
        if t < 1:
            raise ValueError("episode must have at least one transition (T >= 1), got T = 0")
        if t > self._max_steps:
            raise ValueError(
                f"episode has T = {t} transitions, more than max_episode_steps = {self._max_steps}"
            )
        obs_in = episode["obs"]
        if not isinstance(obs_in, Mapping):
            raise ValueError(f"episode['obs'] must be a dict key -> array, got {type(obs_in).__name__}")
        expected = set(self._shapes)
        got = set(obs_in)
        if got != expected:
            raise ValueError(
                f"episode['obs'] keys {sorted(got)} do not match the ObsSpec keys "
                f"{sorted(expected)} (missing {sorted(expected - got)}, unexpected "
                f"{sorted(got - expected)})"
            )
        obs: dict[str, np.ndarray] = {}
        for key, (shape, dtype) in self._shapes.items():
            arr = np.asarray(obs_in[key])
            want = (t + 1, *shape)
            if arr.shape != want:
                raise ValueError(
                    f"episode['obs'][{key!r}] must have shape (T+1, ...) = {want} for T = {t} "
                    f"actions, got {arr.shape}"
                )
            if arr.dtype != dtype:
                raise ValueError(f"episode['obs'][{key!r}] must have dtype {dtype}, got {arr.dtype}")
            obs[key] = arr
        return obs, action

    def add_episode(self, episode: Mapping[str, Any], demo: bool = False) -> int:
        """Store one episode, overwriting the oldest non-demonstration one when the ring is full.

        Args:
            episode: ``{"obs": {key: (T+1, ...)}, "action": float32 (T, A)}`` with the keys,
                per-frame shapes and dtypes of the ObsSpec and ``1 <= T <= max_episode_steps``.
            demo: mark the episode as a demonstration: it is never overwritten and
                ``sample(demo_fraction=...)`` can draw from it on purpose.

        Returns:
            The slot id the episode was written to.

        Raises:
            ValueError: on missing/unexpected keys, wrong shapes or dtypes, or a bad ``T``;
                or when the ring is full and every slot holds a demonstration.
        """
        obs, action = self._validate_episode(episode)
        t = action.shape[0]
        slot = self._next_slot
        if self._num_filled == self._n_slots_:
            if bool(self._demo.all()):
                raise ValueError(
                    f"the replay's {self._n_slots_} slots all hold demonstrations, which are never "
                    "overwritten; raise replay_capacity or add fewer demonstration episodes"
                )
            while self._demo[slot]:
                slot = (slot + 1) % self._n_slots_
        for key, arr in obs.items():
            dst = self._obs[key][slot]
            dst[: t + 1] = arr
            # Rows past T repeat the final frame so the slot never holds stale data.
            dst[t + 1 :] = arr[t]
        self._action[slot, :t] = action
        self._action[slot, t:] = 0.0
        self._length[slot] = t
        self._demo[slot] = bool(demo)
        self._next_slot = (slot + 1) % self._n_slots_
        self._num_filled = min(self._num_filled + 1, self._n_slots_)
        self._total_added += 1
        return slot

    # ------------------------------------------------------------------ sampling
    def sample(
        self,
        batch_size: int,
        seq_len: int,
        rng: np.random.Generator,
        burn_in: int = 0,
        demo_fraction: float = 0.0,
    ) -> SequenceSample:
        """Sample ``batch_size`` windows of ``burn_in + seq_len`` transitions.

        Episodes with ``T >= seq_len`` are eligible; one is drawn with probability
        proportional to its ``T`` (so every stored transition of an eligible episode is
        equally likely to pick its episode), then ``t0`` is uniform in ``[0, T - seq_len]``.
        The window holds observations of steps ``t0 - burn_in .. t0 + seq_len`` and actions
        of steps ``t0 - burn_in .. t0 + seq_len - 1``; steps before 0 are padding (frame 0
        repeated, zero actions, ``valid = False``).

        With ``demo_fraction > 0`` the first ``round(batch_size * demo_fraction)`` windows are
        drawn (the same way) from the demonstration episodes only, the rest from all episodes,
        as Nair et al. 2018 draw a fixed share of each batch from their demonstration buffer.

        Args:
            batch_size: ``B >= 1``.
            seq_len: trained transitions per window, ``1 <= seq_len <= max_episode_steps``.
            rng: the only source of randomness.
            burn_in: extra leading transitions for warming up recurrent state (>= 0).
            demo_fraction: share of the batch drawn from demonstration episodes, in [0, 1].

        Returns:
            A :class:`SequenceSample` of copies (never views into the buffer).

        Raises:
            ValueError: on bad arguments, when no stored episode has ``T >= seq_len``, or
                when ``demo_fraction`` asks for demonstrations and none is eligible.
        """
        b, sl, bi = self._check_sample_args(batch_size, seq_len, rng, burn_in, demo_fraction)
        ep = self._draw_episodes(b, sl, rng, demo_fraction)
        ep_len = self._length[ep]
        start = rng.integers(0, ep_len - sl + 1).astype(np.int64)  # inclusive of T - seq_len
        return self._cut_windows(ep, ep_len, start, sl, bi)

    def _check_sample_args(
        self, batch_size: Any, seq_len: Any, rng: Any, burn_in: Any, demo_fraction: Any
    ) -> tuple[int, int, int]:
        """Validate :meth:`sample`'s arguments; return ``(batch_size, seq_len, burn_in)`` as ints."""
        b = _check_int("batch_size", batch_size, 1)
        sl = _check_int("seq_len", seq_len, 1)
        bi = _check_int("burn_in", burn_in, 0)
        if sl > self._max_steps:
            raise ValueError(f"seq_len ({sl}) must be <= max_episode_steps ({self._max_steps})")
        if not isinstance(rng, np.random.Generator):
            raise ValueError(
                f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got "
                f"{type(rng).__name__}"
            )
        if not (isinstance(demo_fraction, (int, float, np.floating)) and 0.0 <= demo_fraction <= 1.0):
            raise ValueError(f"demo_fraction must be a number in [0, 1], got {demo_fraction!r}")
        return b, sl, bi

    def _draw_episodes(
        self, b: int, sl: int, rng: np.random.Generator, demo_fraction: float
    ) -> np.ndarray:
        """Slot ids of ``b`` windows, drawn proportionally to ``T`` among episodes with ``T >= sl``.

        The first ``round(b * demo_fraction)`` come from demonstration episodes only.
        """
        weights = self._eligible_weights(sl)
        total = weights.sum()
        n_demo = int(round(b * float(demo_fraction)))
        ep = np.empty((b,), dtype=np.int64)
        if n_demo > 0:
            demo_p = self._demo_probabilities(weights, n_demo, sl, demo_fraction)
            ep[:n_demo] = rng.choice(self._num_filled, size=n_demo, p=demo_p)
        ep[n_demo:] = rng.choice(self._num_filled, size=b - n_demo, p=weights / total)
        return ep

    def _eligible_weights(self, sl: int) -> np.ndarray:
        """Per filled slot: ``T`` where ``T >= sl``, else 0 (float64); raises if all are 0."""
        lengths = self._length[: self._num_filled]
        weights = np.where(lengths >= sl, lengths, 0).astype(np.float64)
        if weights.sum() <= 0:
            raise ValueError(
                f"no stored episode has at least seq_len = {sl} transitions "
                f"({self._num_filled} episodes stored, longest T = "
                f"{int(lengths.max()) if lengths.size else 0}); add episodes or lower seq_len"
            )
        return weights

    def _demo_probabilities(
        self, weights: np.ndarray, n_demo: int, sl: int, demo_fraction: float
    ) -> np.ndarray:
        """``weights`` restricted to demonstration slots and normalised; raises if none is eligible."""
        demo_weights = np.where(self._demo[: self._num_filled], weights, 0.0)
        demo_total = demo_weights.sum()
        if demo_total <= 0:
            raise ValueError(
                f"demo_fraction = {demo_fraction} asks for {n_demo} demonstration windows but the "
                f"replay holds no demonstration episode with T >= seq_len = {sl} "
                f"({self.num_demo_episodes} demonstrations stored); add some or set demo_fraction=0"
            )
        return demo_weights / demo_total

    def _cut_windows(
        self, ep: np.ndarray, ep_len: np.ndarray, start: np.ndarray, sl: int, bi: int
    ) -> SequenceSample:
        """Copy the windows of slots ``ep`` whose first trained transition is step ``start``."""
        b = ep.shape[0]
        s = bi + sl
        steps = start[:, None] - bi + np.arange(s + 1, dtype=np.int64)[None, :]  # (B, S+1)
        valid = steps >= 0
        frame_idx = np.maximum(steps, 0)
        rows = ep[:, None]
        obs = {key: arr[rows, frame_idx] for key, arr in self._obs.items()}  # fancy index: copies
        action = self._action[rows, frame_idx[:, :-1]]
        action[~valid[:, :-1]] = 0.0
        train_mask = np.zeros((b, s), dtype=bool)
        train_mask[:, bi:] = True
        return SequenceSample(
            obs=obs,
            action=action,
            is_first=steps == 0,
            valid=valid,
            train_mask=train_mask,
            episode_index=ep,
            start=start,
            length=ep_len.astype(np.int64, copy=True),
            future_achieved_goal=self._episode_achieved_goals(ep, ep_len),
            demo=self._demo[ep],  # fancy index: a copy
        )

    def _episode_achieved_goals(self, ep: np.ndarray, ep_len: np.ndarray) -> np.ndarray:
        """float32 ``(B, M + 1, 3)`` achieved goals of slots ``ep``; rows past ``T`` repeat row ``T``."""
        goal_idx = np.minimum(
            np.arange(self._max_steps + 1, dtype=np.int64)[None, :], ep_len[:, None]
        )
        return self._obs[ACHIEVED_GOAL][ep[:, None], goal_idx].astype(np.float32, copy=False)

    # ------------------------------------------------------------------ checkpointing
    def _config_arrays(self) -> dict[str, np.ndarray]:
        """Arrays describing the buffer's layout, used to validate a loaded state."""
        return {
            "meta.version": np.asarray(_STATE_FORMAT_VERSION, dtype=np.int64),
            "meta.capacity_steps": np.asarray(self._capacity_steps, dtype=np.int64),
            "meta.max_episode_steps": np.asarray(self._max_steps, dtype=np.int64),
            "meta.action_dim": np.asarray(self._spec.action_dim, dtype=np.int64),
        }

    def state_dict(self) -> dict[str, np.ndarray]:
        """The buffer's contents as flat ``str -> np.ndarray`` (ready for ``np.savez``).

        Only the filled slots are included. To avoid doubling RAM for large image buffers,
        the data arrays are READ-ONLY VIEWS of the buffer: save them before adding more
        episodes (or ``.copy()`` them).

        Keys: ``obs.<key>`` ``(n_filled, M + 1, ...)``, ``action`` ``(n_filled, M, A)``,
        ``length`` ``(n_filled,)``, ``demo`` bool ``(n_filled,)``, plus scalar ``ring.*``
        counters and ``meta.*`` layout.
        """
        n = self._num_filled
        out: dict[str, np.ndarray] = self._config_arrays()
        data: dict[str, np.ndarray] = {f"obs.{k}": v[:n] for k, v in self._obs.items()}
        data["action"] = self._action[:n]
        data["length"] = self._length[:n]
        data["demo"] = self._demo[:n]
        for key, view in data.items():
            view = view.view()
            view.flags.writeable = False
            out[key] = view
        out["ring.next_slot"] = np.asarray(self._next_slot, dtype=np.int64)
        out["ring.num_filled"] = np.asarray(n, dtype=np.int64)
        out["ring.total_added"] = np.asarray(self._total_added, dtype=np.int64)
        return out

    def load_state_dict(self, d: Mapping[str, np.ndarray]) -> None:
        """Restore contents saved by :meth:`state_dict` (data is copied into this buffer).

        A state saved before demonstration flags existed (no ``demo`` key) loads with every
        episode marked as a non-demonstration.

        Raises:
            ValueError: if ``d`` lacks keys or was saved from a buffer with a different
                layout (capacity, episode length, observation keys/shapes/dtypes).
        """
        self._check_state_layout(d)
        n, next_slot, total = self._check_state_ring(d)
        self._check_state_shapes(d, n)
        demo = self._checked_state_demo(d, n)
        lengths = self._checked_state_lengths(d, n)
        for k, v in self._obs.items():
            _copy_into(v[:n], d[f"obs.{k}"])
        _copy_into(self._action[:n], d["action"])
        self._length[:] = 0
        self._length[:n] = lengths
        self._demo[:] = False
        self._demo[:n] = demo
        self._num_filled = n
        self._next_slot = next_slot
        self._total_added = total

    def _check_state_layout(self, d: Mapping[str, np.ndarray]) -> None:
        """Check a state's keys and ``meta.*`` layout against this buffer."""
        required = (
            list(self._config_arrays())
            + [f"obs.{k}" for k in self._obs]
            + ["action", "length", "ring.next_slot", "ring.num_filled", "ring.total_added"]
        )
        missing = [k for k in required if k not in d]
        if missing:
            raise ValueError(f"replay state_dict is missing keys {missing}")
        for key, want in self._config_arrays().items():
            got = int(np.asarray(d[key]))
            if got != int(want):
                raise ValueError(
                    f"replay state_dict has {key} = {got} but this buffer has {int(want)}"
                )
        saved_obs = {k[len("obs."):] for k in d if k.startswith("obs.")}
        if saved_obs != set(self._obs):
            raise ValueError(
                f"replay state_dict has observation keys {sorted(saved_obs)}, this buffer "
                f"expects {sorted(self._obs)}"
            )

    def _check_state_ring(self, d: Mapping[str, np.ndarray]) -> tuple[int, int, int]:
        """Return a state's ``(num_filled, next_slot, total_added)`` after checking they agree."""
        n = int(np.asarray(d["ring.num_filled"]))
        next_slot = int(np.asarray(d["ring.next_slot"]))
        total = int(np.asarray(d["ring.total_added"]))
        if (
            not 0 <= n <= self._n_slots_
            or not 0 <= next_slot < self._n_slots_
            or total < n
            or (n < self._n_slots_ and next_slot != n)
        ):
            raise ValueError(
                f"replay state_dict ring counters are inconsistent: num_filled={n}, "
                f"next_slot={next_slot}, total_added={total}, n_slots={self._n_slots_}"
            )
        return n, next_slot, total

    def _check_state_shapes(self, d: Mapping[str, np.ndarray], n: int) -> None:
        """Check the shapes and dtypes of a state's observation, action and length arrays."""
        checks = {f"obs.{k}": (v.shape[1:], v.dtype) for k, v in self._obs.items()}
        checks["action"] = (self._action.shape[1:], self._action.dtype)
        checks["length"] = ((), self._length.dtype)
        for key, (tail, dtype) in checks.items():
            arr = d[key]  # an ndarray or, from load(), a _StoredArray: only its shape and dtype are read here
            if tuple(arr.shape) != (n, *tail) or arr.dtype != dtype:
                raise ValueError(
                    f"replay state_dict[{key!r}] has shape {tuple(arr.shape)} dtype {arr.dtype}, "
                    f"expected {(n, *tail)} {dtype}"
                )

    @staticmethod
    def _checked_state_demo(d: Mapping[str, np.ndarray], n: int) -> np.ndarray:
        """A state's demo flags (all False when it has none), checked to be bool ``(n,)``."""
        demo = np.asarray(d["demo"]) if "demo" in d else np.zeros((n,), dtype=bool)
        if demo.shape != (n,) or demo.dtype != np.bool_:
            raise ValueError(f"replay state_dict['demo'] has shape {demo.shape} dtype {demo.dtype}, "
                             f"expected {(n,)} bool")
        return demo

    def _checked_state_lengths(self, d: Mapping[str, np.ndarray], n: int) -> np.ndarray:
        """A state's episode lengths, checked to lie in ``[1, max_episode_steps]``."""
        lengths = np.asarray(d["length"])
        if n and (lengths.min() < 1 or lengths.max() > self._max_steps):
            raise ValueError(
                f"replay state_dict lengths must lie in [1, {self._max_steps}], got "
                f"[{lengths.min()}, {lengths.max()}]"
            )
        return lengths

    def save(self, path: str | Path) -> Path:
        """Write :meth:`state_dict` to an ``.npz`` file atomically (write, fsync, rename)."""
        state = self.state_dict()
        return atomic_write(path, lambda f: np.savez(f, **state))

    def load(self, path: str | Path) -> None:
        """Restore a file written by :meth:`save` (or ``np.savez(f, **state_dict())``).

        The large arrays are streamed from the file into this buffer's own memory, so a resume
        needs the buffer's RAM plus a few MiB, not twice the replay (``np.load(...)[key]`` would
        first materialise each array). Validation (layout, shapes, dtypes, counters) reads only
        the small arrays and the array headers, so a mismatched file changes nothing.
        """
        path = Path(path)
        with _open_replay(path) as zf:
            self.load_state_dict(_NpzMembers(zf, path))


# ---------------------------------------------------------------------------- streaming .npz reads
def _open_replay(path: Path) -> zipfile.ZipFile:
    """The replay ``.npz`` at ``path`` opened as a zip; ValueError naming the file when it cannot be."""
    try:
        return zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as exc:
        raise ValueError(f"replay file {path} is unreadable: {exc}") from exc


_EAGER_BYTES = 16 * 2**20  # members up to this size are read whole; larger ones are streamed
_CHUNK_BYTES = 64 * 2**20


def _read_npy_header(f: Any) -> tuple[tuple[int, ...], bool, np.dtype]:
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(f)
    if version in ((2, 0), (3, 0)):
        return np.lib.format.read_array_header_2_0(f)
    raise ValueError(f"unsupported .npy format version {version}")


class _StoredArray:
    """A large array still in the file: ``shape`` and ``dtype`` from its header, data on demand."""

    def __init__(self, zf: zipfile.ZipFile, member: str, shape: tuple[int, ...], dtype: np.dtype) -> None:
        self._zf, self._member, self.shape, self.dtype = zf, member, shape, dtype

    def read_into(self, dest: np.ndarray) -> None:
        if dest.shape != self.shape or dest.dtype != self.dtype or not dest.flags.c_contiguous:
            raise ValueError(f"cannot stream {self._member} {self.shape} {self.dtype} into "
                             f"{dest.shape} {dest.dtype} (contiguous: {dest.flags.c_contiguous})")
        out = memoryview(dest.reshape(-1).view(np.uint8))
        try:
            with self._zf.open(self._member) as f:
                _read_npy_header(f)
                pos = 0
                while pos < len(out):
                    got = f.readinto(out[pos:pos + _CHUNK_BYTES])
                    if not got:
                        raise ValueError(f"it ends after {pos} of {len(out)} bytes")
                    pos += got
        except (OSError, zipfile.BadZipFile) as exc:  # a corrupt member fails its CRC check here
            raise ValueError(f"cannot read {self._member}: {exc}") from exc


class _NpzMembers(Mapping):
    """``key -> ndarray | _StoredArray`` over an open ``.npz`` (see :meth:`EpisodeReplay.load`)."""

    def __init__(self, zf: zipfile.ZipFile, path: Path) -> None:
        self._zf, self._path = zf, path
        self._members = {n[: -len(".npy")]: n for n in zf.namelist() if n.endswith(".npy")}

    def __iter__(self) -> Iterator[str]:
        return iter(self._members)

    def __len__(self) -> int:
        return len(self._members)

    def __contains__(self, key: object) -> bool:  # Mapping's default would read the member to find out
        return key in self._members

    def __getitem__(self, key: str) -> np.ndarray | _StoredArray:
        member = self._members[key]
        try:
            with self._zf.open(member) as f:
                shape, fortran, dtype = _read_npy_header(f)
                if fortran:
                    raise ValueError("Fortran-ordered arrays are not supported")
                if int(np.prod(shape, dtype=np.int64)) * dtype.itemsize > _EAGER_BYTES:
                    return _StoredArray(self._zf, member, tuple(shape), dtype)
            with self._zf.open(member) as f:
                return np.lib.format.read_array(f, allow_pickle=False)
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise ValueError(f"replay file {self._path}: cannot read {key!r}: {exc}") from exc


def npz_rows(path: str | Path, key: str) -> Iterator[np.ndarray]:
    """The rows (axis 0) of array ``key`` in a replay file written by :meth:`EpisodeReplay.save`, one at a
    time and streamed: a reader that keeps a few frames of a many-GiB image replay holds one episode in RAM,
    not the file. Each row is a fresh array. ValueError naming the problem for a missing key or bad file."""
    path = Path(path)
    with _open_replay(path) as zf:
        members = _NpzMembers(zf, path)
        if key not in members:
            raise ValueError(f"replay file {path} has no {key!r}; it has {sorted(members)}")
        try:
            with zf.open(members._members[key]) as f:
                shape, fortran, dtype = _read_npy_header(f)
                if fortran:
                    raise ValueError("Fortran-ordered arrays are not supported")
                row_shape = tuple(shape[1:])
                row_bytes = int(np.prod(row_shape, dtype=np.int64)) * dtype.itemsize
                for _ in range(shape[0]):
                    row = np.empty(row_shape, dtype)
                    out, pos = memoryview(row.reshape(-1).view(np.uint8)), 0
                    while pos < row_bytes:
                        got = f.readinto(out[pos:])
                        if not got:
                            raise ValueError("the array ends early")
                        pos += got
                    yield row
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise ValueError(f"replay file {path}: cannot read {key!r}: {exc}") from exc


def _copy_into(dest: np.ndarray, src: np.ndarray | _StoredArray) -> None:
    if isinstance(src, _StoredArray):
        src.read_into(dest)
    else:
        dest[...] = src
