"""Tests for robo_asym.replay.buffer.EpisodeReplay.

Fake episodes encode where every value came from: for episode ``e`` at step ``t``
``achieved_goal = [e, t, 0]``, ``proprio = [e, t]``, ``state = [e, t, 1000 e + t]``,
image pixels ``= (e, t, 7)`` and ``action = [e, t, 0.5, -0.5]``.
"""

from __future__ import annotations

import numpy as np
import pytest

from robo_asym.replay import EpisodeReplay, SequenceSample
from robo_asym.specs import ObsSpec

IMG_SPEC = ObsSpec(image_shape=(4, 5, 3), proprio_dim=2, state_dim=3)
STATE_SPEC = ObsSpec(image_shape=None, proprio_dim=2, state_dim=3)


def make_episode(spec: ObsSpec, ep_id: int, t_len: int) -> dict:
    """A fake episode of ``t_len`` transitions whose values encode (ep_id, step)."""
    t = np.arange(t_len + 1, dtype=np.float32)
    e = np.full_like(t, ep_id)
    obs: dict[str, np.ndarray] = {}
    if spec.image_shape is not None:
        img = np.zeros((t_len + 1, *spec.image_shape), dtype=np.uint8)
        img[..., 0] = ep_id % 256
        img[..., 1] = np.arange(t_len + 1)[:, None, None]
        img[..., 2] = 7
        obs["image"] = img
    obs["proprio"] = np.stack([e, t], axis=1)
    obs["desired_goal"] = np.tile(np.array([ep_id, -1000.0, 0.0], np.float32), (t_len + 1, 1))
    obs["achieved_goal"] = np.stack([e, t, np.zeros_like(t)], axis=1)
    obs["state"] = np.stack([e, t, 1000.0 * e + t], axis=1)
    ta = np.arange(t_len, dtype=np.float32)
    action = np.stack(
        [np.full_like(ta, ep_id), ta, np.full_like(ta, 0.5), np.full_like(ta, -0.5)], axis=1
    )
    return {"obs": obs, "action": action.astype(np.float32)}


def frame_bytes(spec: ObsSpec) -> int:
    return sum(int(np.prod(s)) * d.itemsize for s, d in spec.shapes().values())


# --------------------------------------------------------------------- storage


def test_round_trip_full_episode() -> None:
    buf = EpisodeReplay(IMG_SPEC, capacity_steps=100, max_episode_steps=10)
    ep = make_episode(IMG_SPEC, ep_id=3, t_len=10)
    buf.add_episode(ep)
    s = buf.sample(4, seq_len=10, rng=np.random.default_rng(0))
    for key, arr in ep["obs"].items():
        assert s.obs[key].shape == (4, 11, *arr.shape[1:])
        assert s.obs[key].dtype == arr.dtype
        for row in range(4):
            np.testing.assert_array_equal(s.obs[key][row], arr)
    for row in range(4):
        np.testing.assert_array_equal(s.action[row], ep["action"])
    assert s.action.dtype == np.float32
    np.testing.assert_array_equal(s.start, 0)
    np.testing.assert_array_equal(s.length, 10)
    assert s.valid.all() and s.train_mask.all()
    np.testing.assert_array_equal(s.is_first, np.arange(11)[None].repeat(4, 0) == 0)


def test_counts_and_len() -> None:
    buf = EpisodeReplay(STATE_SPEC, capacity_steps=30, max_episode_steps=10)  # 3 slots
    assert buf.n_slots == 3 and buf.num_episodes == 0 and len(buf) == 0
    for i, t in enumerate([4, 10, 7, 2]):
        buf.add_episode(make_episode(STATE_SPEC, i, t))
    # The 4th episode overwrote the first (T=4): stored Ts are 2, 10, 7.
    assert buf.num_episodes == 3
    assert buf.num_steps == len(buf) == 19
    assert buf.total_episodes_added == 4


def test_each_frame_stored_once_and_bytes_needed_matches() -> None:
    m, cap = 50, 1000
    need = EpisodeReplay.bytes_needed(IMG_SPEC, cap, m)
    n_slots = cap // m
    expected = n_slots * ((m + 1) * frame_bytes(IMG_SPEC) + m * IMG_SPEC.action_dim * 4 + 8 + 1)  # + length, demo flag
    assert need == expected  # T+1 frames per slot, no next-observation copies
    buf = EpisodeReplay(IMG_SPEC, cap, m)
    assert buf.nbytes == need
    obs_keys = {k[len("obs."):] for k in buf.state_dict() if k.startswith("obs.")}
    assert obs_keys == set(IMG_SPEC.shapes())  # no next_obs arrays


def test_bytes_needed_does_not_allocate() -> None:
    big = ObsSpec(image_shape=(84, 84, 3), proprio_dim=10, state_dim=25)
    n = EpisodeReplay.bytes_needed(big, capacity_steps=10**9, max_episode_steps=50)
    assert n > 10**13  # ~21 TB: would fail or hang if it allocated
    assert isinstance(n, int)


def test_capacity_rounds_down_to_slots() -> None:
    buf = EpisodeReplay(STATE_SPEC, capacity_steps=29, max_episode_steps=10)
    assert buf.n_slots == 2


def test_state_mode_has_no_image() -> None:
    buf = EpisodeReplay(STATE_SPEC, 50, 10)
    buf.add_episode(make_episode(STATE_SPEC, 1, 10))
    s = buf.sample(2, 3, np.random.default_rng(0))
    assert "image" not in s.obs
    assert set(s.obs) == set(STATE_SPEC.shapes())


def test_sample_returns_copies() -> None:
    buf = EpisodeReplay(IMG_SPEC, 20, 10)
    buf.add_episode(make_episode(IMG_SPEC, 1, 10))
    s = buf.sample(2, 10, np.random.default_rng(0))
    for arr in [*s.obs.values(), s.action, s.future_achieved_goal]:
        arr[...] = 99
    s2 = buf.sample(2, 10, np.random.default_rng(0))
    np.testing.assert_array_equal(s2.obs["proprio"][0, :, 1], np.arange(11))
    np.testing.assert_array_equal(s2.obs["image"][0, :, 0, 0, 1], np.arange(11))
    np.testing.assert_array_equal(s2.action[0, :, 1], np.arange(10))


def test_future_achieved_goal_is_whole_episode_padded_with_last() -> None:
    buf = EpisodeReplay(STATE_SPEC, 100, 10)
    buf.add_episode(make_episode(STATE_SPEC, 5, 6))
    s = buf.sample(3, 2, np.random.default_rng(1), burn_in=1)
    assert s.future_achieved_goal.shape == (3, 11, 3)
    assert s.future_achieved_goal.dtype == np.float32
    want_t = np.minimum(np.arange(11), 6)
    for row in range(3):
        np.testing.assert_array_equal(s.future_achieved_goal[row, :, 0], 5)
        np.testing.assert_array_equal(s.future_achieved_goal[row, :, 1], want_t)


# --------------------------------------------------------------------- windows


def _check_windows(s: SequenceSample, buf: EpisodeReplay, seq_len: int, burn_in: int) -> None:
    """Every window is contiguous inside one episode and matches its slot/start/length."""
    b, s1 = s.valid.shape
    assert s1 == burn_in + seq_len + 1
    for row in range(b):
        steps = s.start[row] - burn_in + np.arange(s1)
        v = s.valid[row]
        np.testing.assert_array_equal(v, steps >= 0)
        ep_ids = s.obs["proprio"][row, :, 0]
        assert np.all(ep_ids == ep_ids[0]), "window mixes episodes"
        np.testing.assert_array_equal(s.obs["proprio"][row, :, 1], np.maximum(steps, 0))
        np.testing.assert_array_equal(s.obs["state"][row, :, 2], 1000 * ep_ids[0] + np.maximum(steps, 0))
        np.testing.assert_array_equal(s.obs["image"][row, :, :, :, 0], ep_ids[0] % 256)
        assert s.start[row] + seq_len <= s.length[row]
        assert s.length[row] == buf._length[s.episode_index[row]]
        av = v[:-1]
        np.testing.assert_array_equal(s.action[row, av, 0], ep_ids[0])
        np.testing.assert_array_equal(s.action[row, av, 1], steps[:-1][av])
        np.testing.assert_array_equal(s.future_achieved_goal[row, :, 0], ep_ids[0])


def test_windows_never_cross_episode_or_wrap_with_varying_lengths() -> None:
    rng = np.random.default_rng(123)
    buf = EpisodeReplay(IMG_SPEC, capacity_steps=5 * 12, max_episode_steps=12)
    lengths = rng.integers(3, 13, size=13)
    for i, t in enumerate(lengths):
        buf.add_episode(make_episode(IMG_SPEC, i, int(t)))
    # 13 episodes into 5 slots: only episodes 8..12 survive.
    assert buf.num_episodes == 5
    s = buf.sample(400, seq_len=3, rng=rng, burn_in=2)
    _check_windows(s, buf, seq_len=3, burn_in=2)
    seen = set(s.obs["proprio"][:, 0, 0].astype(int).tolist())
    assert seen == set(range(8, 13))
    for row in range(400):
        e = int(s.obs["proprio"][row, 0, 0])
        assert s.length[row] == lengths[e]


def test_window_ending_at_last_frame_stays_in_episode() -> None:
    # Slot 0 holds a short episode after a long one was overwritten: stale frames must not leak.
    buf = EpisodeReplay(IMG_SPEC, capacity_steps=20, max_episode_steps=10)
    buf.add_episode(make_episode(IMG_SPEC, 0, 10))
    buf.add_episode(make_episode(IMG_SPEC, 1, 10))
    buf.add_episode(make_episode(IMG_SPEC, 2, 4))  # overwrites slot 0
    s = buf.sample(300, seq_len=4, rng=np.random.default_rng(0))
    _check_windows(s, buf, seq_len=4, burn_in=0)
    short = s.obs["proprio"][:, 0, 0] == 2
    assert short.any()
    np.testing.assert_array_equal(s.start[short], 0)
    np.testing.assert_array_equal(s.obs["proprio"][short, -1, 1], 4)


def test_burn_in_padding_and_masks() -> None:
    buf = EpisodeReplay(IMG_SPEC, 20, 10)
    buf.add_episode(make_episode(IMG_SPEC, 4, 10))
    burn_in, seq_len = 5, 3
    s = buf.sample(500, seq_len, np.random.default_rng(7), burn_in=burn_in)
    _check_windows(s, buf, seq_len, burn_in)
    S = burn_in + seq_len
    assert s.action.shape == (500, S, 4)
    assert s.train_mask.shape == (500, S)
    np.testing.assert_array_equal(s.train_mask, np.arange(S)[None].repeat(500, 0) >= burn_in)
    assert s.is_first.dtype == bool and s.valid.dtype == bool and s.train_mask.dtype == bool
    starts = set(s.start.tolist())
    assert starts == set(range(0, 8))  # t0 uniform over [0, T - seq_len]
    row = int(np.flatnonzero(s.start == 0)[0])
    np.testing.assert_array_equal(s.valid[row], [False] * 5 + [True] * 4)
    np.testing.assert_array_equal(s.is_first[row], [False] * 5 + [True] + [False] * 3)
    # Padding repeats frame 0 and zeroes actions.
    for key in s.obs:
        for j in range(5):
            np.testing.assert_array_equal(s.obs[key][row, j], s.obs[key][row, 5])
    np.testing.assert_array_equal(s.action[row, :5], 0.0)
    np.testing.assert_array_equal(s.action[row, 5:, 1], [0, 1, 2])
    # is_first only ever at the real step-0 frame, never on padding.
    assert not (s.is_first & ~s.valid).any()
    np.testing.assert_array_equal(s.is_first.sum(1), (s.start - burn_in <= 0).astype(int))
    # Trained transitions are always real.
    assert s.valid[:, :-1][s.train_mask].all()
    # A window starting late has no padding and no is_first.
    late = int(np.flatnonzero(s.start == 7)[0])
    assert s.valid[late].all() and not s.is_first[late].any()


def test_burn_in_longer_than_episode_is_all_padding_before_start() -> None:
    buf = EpisodeReplay(STATE_SPEC, 20, 10)
    buf.add_episode(make_episode(STATE_SPEC, 1, 2))
    s = buf.sample(3, seq_len=2, rng=np.random.default_rng(0), burn_in=15)
    assert s.valid.shape == (3, 18)
    np.testing.assert_array_equal(s.valid[:, :15], False)
    np.testing.assert_array_equal(s.valid[:, 15:], True)
    np.testing.assert_array_equal(s.is_first[:, 15], True)


# --------------------------------------------------------------------- distribution


def test_episodes_sampled_proportional_to_transitions() -> None:
    buf = EpisodeReplay(STATE_SPEC, 150, 50)
    buf.add_episode(make_episode(STATE_SPEC, 0, 10))
    buf.add_episode(make_episode(STATE_SPEC, 1, 40))
    buf.add_episode(make_episode(STATE_SPEC, 2, 50))
    s = buf.sample(40000, seq_len=1, rng=np.random.default_rng(0))
    frac = np.bincount(s.obs["proprio"][:, 0, 0].astype(int), minlength=3) / 40000
    # std of each fraction <= 0.0025; bounds are > 6 sigma.
    np.testing.assert_allclose(frac, [0.1, 0.4, 0.5], atol=0.015)


def test_short_episodes_are_not_eligible() -> None:
    buf = EpisodeReplay(STATE_SPEC, 100, 10)
    buf.add_episode(make_episode(STATE_SPEC, 0, 3))
    buf.add_episode(make_episode(STATE_SPEC, 1, 8))
    s = buf.sample(500, seq_len=5, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(s.obs["proprio"][:, 0, 0], 1)
    with pytest.raises(ValueError, match="seq_len = 9"):
        buf.sample(1, seq_len=9, rng=np.random.default_rng(0))


def test_sampling_empty_buffer_raises() -> None:
    buf = EpisodeReplay(STATE_SPEC, 100, 10)
    with pytest.raises(ValueError, match="no stored episode"):
        buf.sample(1, 1, np.random.default_rng(0))


def test_same_seed_same_sample_different_seed_differs() -> None:
    buf = EpisodeReplay(IMG_SPEC, 100, 10)
    for i, t in enumerate([10, 7, 9, 5]):
        buf.add_episode(make_episode(IMG_SPEC, i, t))
    a = buf.sample(64, 4, np.random.default_rng(42), burn_in=2)
    b = buf.sample(64, 4, np.random.default_rng(42), burn_in=2)
    c = buf.sample(64, 4, np.random.default_rng(43), burn_in=2)
    _assert_samples_equal(a, b)
    assert not np.array_equal(a.obs["proprio"], c.obs["proprio"])


def _assert_samples_equal(a: SequenceSample, b: SequenceSample) -> None:
    assert set(a.obs) == set(b.obs)
    for key in a.obs:
        np.testing.assert_array_equal(a.obs[key], b.obs[key])
    for field in SequenceSample._fields:
        if field != "obs":
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


# --------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(capacity_steps=49, max_episode_steps=50), "capacity_steps .* >= max_episode_steps"),
        (dict(capacity_steps=100, max_episode_steps=0), "max_episode_steps"),
        (dict(capacity_steps=100.0, max_episode_steps=50), "capacity_steps must be an integer"),
        (dict(capacity_steps=True, max_episode_steps=1), "capacity_steps must be an integer"),
    ],
)
def test_bad_constructor_args_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        EpisodeReplay(STATE_SPEC, **kwargs)
    with pytest.raises(ValueError, match=match):
        EpisodeReplay.bytes_needed(STATE_SPEC, **kwargs)


def _mutate(fn):
    def make() -> dict:
        ep = make_episode(IMG_SPEC, 0, 5)
        fn(ep)
        return ep

    return make


@pytest.mark.parametrize(
    "make_bad, match",
    [
        (_mutate(lambda e: e["obs"].pop("state")), r"missing \['state'\]"),
        (_mutate(lambda e: e["obs"].__setitem__("extra", np.zeros((6, 1), np.float32))), r"unexpected \['extra'\]"),
        (_mutate(lambda e: e["obs"].__setitem__("proprio", e["obs"]["proprio"][:5])), r"'proprio'.*shape"),
        (_mutate(lambda e: e["obs"].__setitem__("image", e["obs"]["image"][:, :3])), r"'image'.*shape"),
        (_mutate(lambda e: e["obs"].__setitem__("state", e["obs"]["state"].astype(np.float64))),
         r"'state'.*dtype float32"),
        (_mutate(lambda e: e["obs"].__setitem__("image", e["obs"]["image"].astype(np.float32))),
         r"'image'.*dtype uint8"),
        (_mutate(lambda e: e.__setitem__("action", e["action"].astype(np.float64))), "action.*float32"),
        (_mutate(lambda e: e.__setitem__("action", e["action"][:, :3])), r"action.*\(T, 4\)"),
        (_mutate(lambda e: e.pop("action")), "'obs'.*'action'"),
    ],
)
def test_bad_episodes_raise(make_bad, match: str) -> None:
    buf = EpisodeReplay(IMG_SPEC, 20, 10)
    with pytest.raises(ValueError, match=match):
        buf.add_episode(make_bad())
    assert buf.num_episodes == 0  # nothing half-written


def test_episode_length_limits() -> None:
    buf = EpisodeReplay(IMG_SPEC, 20, 10)
    with pytest.raises(ValueError, match="max_episode_steps = 10"):
        buf.add_episode(make_episode(IMG_SPEC, 0, 11))
    ep = make_episode(IMG_SPEC, 0, 1)
    ep["action"] = ep["action"][:0]
    ep["obs"] = {k: v[:1] for k, v in ep["obs"].items()}
    with pytest.raises(ValueError, match="T >= 1"):
        buf.add_episode(ep)
    buf.add_episode(make_episode(IMG_SPEC, 0, 1))  # T = 1 is fine
    buf.add_episode(make_episode(IMG_SPEC, 0, 10))  # T = max is fine


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(batch_size=0, seq_len=2), "batch_size"),
        (dict(batch_size=2, seq_len=0), "seq_len"),
        (dict(batch_size=2, seq_len=11), "seq_len .* max_episode_steps"),
        (dict(batch_size=2, seq_len=2, burn_in=-1), "burn_in"),
    ],
)
def test_bad_sample_args_raise(kwargs: dict, match: str) -> None:
    buf = EpisodeReplay(STATE_SPEC, 20, 10)
    buf.add_episode(make_episode(STATE_SPEC, 0, 10))
    with pytest.raises(ValueError, match=match):
        buf.sample(rng=np.random.default_rng(0), **kwargs)


def test_sample_requires_generator() -> None:
    buf = EpisodeReplay(STATE_SPEC, 20, 10)
    buf.add_episode(make_episode(STATE_SPEC, 0, 10))
    with pytest.raises(ValueError, match="Generator"):
        buf.sample(2, 2, rng=np.random.RandomState(0))  # type: ignore[arg-type]


# --------------------------------------------------------------------- checkpointing


def test_state_dict_round_trip_through_npz(tmp_path) -> None:
    rng = np.random.default_rng(5)
    buf = EpisodeReplay(IMG_SPEC, 4 * 10, 10)
    for i in range(6):  # wraps the ring
        buf.add_episode(make_episode(IMG_SPEC, i, int(rng.integers(2, 11))))
    path = tmp_path / "replay.npz"
    np.savez(path, **buf.state_dict())
    restored = EpisodeReplay(IMG_SPEC, 4 * 10, 10)
    with np.load(path) as f:
        restored.load_state_dict({k: f[k] for k in f.files})
    assert restored.num_episodes == buf.num_episodes
    assert restored.num_steps == buf.num_steps
    assert restored.total_episodes_added == buf.total_episodes_added
    _assert_samples_equal(
        buf.sample(32, 2, np.random.default_rng(9), burn_in=3),
        restored.sample(32, 2, np.random.default_rng(9), burn_in=3),
    )
    # Ring position restored: the next episode overwrites the same slot in both.
    assert buf.add_episode(make_episode(IMG_SPEC, 6, 5)) == restored.add_episode(
        make_episode(IMG_SPEC, 6, 5)
    )


def test_state_dict_partial_buffer_and_readonly() -> None:
    buf = EpisodeReplay(STATE_SPEC, 50, 10)
    buf.add_episode(make_episode(STATE_SPEC, 0, 4))
    sd = buf.state_dict()
    assert sd["obs.state"].shape == (1, 11, 3)  # only filled slots
    assert not sd["action"].flags.writeable
    restored = EpisodeReplay(STATE_SPEC, 50, 10)
    restored.load_state_dict(sd)
    assert restored.add_episode(make_episode(STATE_SPEC, 1, 4)) == 1


def test_load_state_dict_rejects_mismatch() -> None:
    buf = EpisodeReplay(IMG_SPEC, 40, 10)
    buf.add_episode(make_episode(IMG_SPEC, 0, 4))
    sd = buf.state_dict()
    with pytest.raises(ValueError, match="capacity_steps"):
        EpisodeReplay(IMG_SPEC, 50, 10).load_state_dict(sd)
    with pytest.raises(ValueError, match="observation keys"):
        EpisodeReplay(STATE_SPEC, 40, 10).load_state_dict(sd)
    other = ObsSpec(image_shape=(4, 5, 3), proprio_dim=3, state_dim=3)
    with pytest.raises(ValueError, match="obs.proprio"):
        EpisodeReplay(other, 40, 10).load_state_dict(sd)
    bad = dict(sd)
    del bad["length"]
    with pytest.raises(ValueError, match="missing keys"):
        EpisodeReplay(IMG_SPEC, 40, 10).load_state_dict(bad)


# --------------------------------------------------------------------- demonstrations


def _buffer_with_demos(n_demo: int, n_other: int, slots: int = 6) -> EpisodeReplay:
    buf = EpisodeReplay(STATE_SPEC, capacity_steps=slots * 10, max_episode_steps=10)
    for e in range(n_demo):
        buf.add_episode(make_episode(STATE_SPEC, e, 10), demo=True)
    for e in range(n_demo, n_demo + n_other):
        buf.add_episode(make_episode(STATE_SPEC, e, 10))
    return buf


def test_demonstrations_are_never_overwritten() -> None:
    buf = _buffer_with_demos(2, 10, slots=6)  # 12 episodes into 6 slots
    ids = sorted(int(x) for x in buf.state_dict()["obs.proprio"][:, 0, 0])
    assert ids == [0, 1, 8, 9, 10, 11]  # both demos kept, the newest 4 others
    assert buf.num_demo_episodes == 2 and buf.num_episodes == 6


def test_a_replay_full_of_demonstrations_refuses_more() -> None:
    buf = _buffer_with_demos(3, 0, slots=3)
    with pytest.raises(ValueError, match="all hold demonstrations"):
        buf.add_episode(make_episode(STATE_SPEC, 9, 10))


def test_demo_fraction_draws_that_share_from_demonstrations() -> None:
    buf = _buffer_with_demos(1, 5)
    rng = np.random.default_rng(0)
    s = buf.sample(8, 3, rng, demo_fraction=0.25)
    ep_ids = s.obs["proprio"][:, 0, 0]
    assert (ep_ids[:2] == 0).all() and s.demo[:2].all()
    assert (s.demo == (ep_ids == 0)).all()  # the flag says where each window came from
    uniform = buf.sample(4000, 3, rng)
    assert 0.1 < uniform.demo.mean() < 0.24  # 1 of 6 equal episodes without the fraction


def test_demo_fraction_errors_name_the_problem() -> None:
    buf = _buffer_with_demos(0, 3)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="no demonstration episode"):
        buf.sample(4, 3, rng, demo_fraction=0.5)
    with pytest.raises(ValueError, match="demo_fraction"):
        buf.sample(4, 3, rng, demo_fraction=1.5)
    assert not buf.sample(4, 3, rng, demo_fraction=0.1).demo.any()  # rounds to 0 demo windows


def test_demo_flags_survive_state_dict_and_old_states_load() -> None:
    buf = _buffer_with_demos(2, 3)
    state = {k: np.array(v) for k, v in buf.state_dict().items()}
    other = EpisodeReplay(STATE_SPEC, capacity_steps=60, max_episode_steps=10)
    other.load_state_dict(state)
    assert other.num_demo_episodes == 2
    del state["demo"]  # saved before demo flags existed
    old = EpisodeReplay(STATE_SPEC, capacity_steps=60, max_episode_steps=10)
    old.load_state_dict(state)
    assert old.num_demo_episodes == 0 and old.num_episodes == 5


def _filled(spec: ObsSpec, n: int = 6) -> EpisodeReplay:
    rng = np.random.default_rng(5)
    buf = EpisodeReplay(spec, 4 * 10, 10)
    for i in range(n):  # wraps the ring
        buf.add_episode(make_episode(spec, i, int(rng.integers(2, 11))), demo=i == 0)
    return buf


@pytest.mark.parametrize("stream", [False, True])
def test_save_load_round_trip_streams_large_arrays(tmp_path, monkeypatch, stream: bool) -> None:
    import robo_asym.replay.buffer as buffer_module

    if stream:  # every array over 64 bytes is then streamed into the buffer in 100-byte chunks
        monkeypatch.setattr(buffer_module, "_EAGER_BYTES", 64)
        monkeypatch.setattr(buffer_module, "_CHUNK_BYTES", 100)
    buf = _filled(IMG_SPEC)
    path = buf.save(tmp_path / "replay.npz")
    restored = EpisodeReplay(IMG_SPEC, 4 * 10, 10)
    restored.load(path)
    ref, got = buf.state_dict(), restored.state_dict()
    assert sorted(ref) == sorted(got)
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
    _assert_samples_equal(
        buf.sample(32, 2, np.random.default_rng(9), demo_fraction=0.25),
        restored.sample(32, 2, np.random.default_rng(9), demo_fraction=0.25),
    )


def test_load_rejects_a_mismatched_file_and_changes_nothing(tmp_path, monkeypatch) -> None:
    import robo_asym.replay.buffer as buffer_module

    monkeypatch.setattr(buffer_module, "_EAGER_BYTES", 64)
    path = _filled(IMG_SPEC).save(tmp_path / "replay.npz")
    other = ObsSpec(image_shape=(4, 6, 3), proprio_dim=2, state_dim=3)
    target = EpisodeReplay(other, 4 * 10, 10)
    target.add_episode(make_episode(other, 0, 3))
    before = {k: np.array(v) for k, v in target.state_dict().items()}
    with pytest.raises(ValueError, match="obs.image"):
        target.load(path)
    for k, v in target.state_dict().items():
        np.testing.assert_array_equal(v, before[k], err_msg=k)


def test_load_names_a_corrupt_or_missing_file(tmp_path, monkeypatch) -> None:
    import robo_asym.replay.buffer as buffer_module

    monkeypatch.setattr(buffer_module, "_EAGER_BYTES", 64)
    path = _filled(IMG_SPEC).save(tmp_path / "replay.npz")
    with pytest.raises(ValueError, match="unreadable"):
        EpisodeReplay(IMG_SPEC, 4 * 10, 10).load(tmp_path / "missing.npz")
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # flip a byte inside the image data: the member's CRC check fails
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="replay|read"):
        EpisodeReplay(IMG_SPEC, 4 * 10, 10).load(bad)
