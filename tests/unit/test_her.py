"""Tests for robo_asym.replay.her and robo_asym.rewards.

Fake episodes have ``achieved_goal[t] = [e, t, 0]`` and a constant desired goal
``[e, -1000, 0]`` (never equal to an achieved goal), so a goal reveals its episode ``e``,
its time index ``t`` and whether it was relabelled (``t >= 0``).
"""

from __future__ import annotations

import numpy as np
import pytest

from robo_asym.replay import (
    HER_STRATEGIES,
    EpisodeReplay,
    HerBatch,
    SequenceSample,
    relabel,
    relabel_probability,
)
from robo_asym.rewards import sparse_goal_reward
from robo_asym.specs import ObsSpec

SPEC = ObsSpec(image_shape=(2, 2, 3), proprio_dim=2, state_dim=3)
M = 20


def make_episode(ep_id: int, t_len: int) -> dict:
    t = np.arange(t_len + 1, dtype=np.float32)
    e = np.full_like(t, ep_id)
    img = np.zeros((t_len + 1, *SPEC.image_shape), dtype=np.uint8)
    img[..., 0] = ep_id
    obs = {
        "image": img,
        "proprio": np.stack([e, t], 1),
        "desired_goal": np.tile(np.array([ep_id, -1000.0, 0.0], np.float32), (t_len + 1, 1)),
        "achieved_goal": np.stack([e, t, np.zeros_like(t)], 1),
        "state": np.stack([e, t, t], 1),
    }
    return {"obs": obs, "action": np.zeros((t_len, SPEC.action_dim), np.float32)}


def make_sample(batch: int, seq_len: int, burn_in: int = 0, seed: int = 0) -> SequenceSample:
    buf = EpisodeReplay(SPEC, capacity_steps=6 * M, max_episode_steps=M)
    for i, t in enumerate([20, 12, 15, 8, 20, 11]):
        buf.add_episode(make_episode(i, t))
    return buf.sample(batch, seq_len, np.random.default_rng(seed), burn_in=burn_in)


def neg_dist(achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
    return -np.linalg.norm(achieved - desired, axis=-1).astype(np.float32)


def _goal_t(batch: HerBatch) -> np.ndarray:
    return batch.goal[:, 1].astype(np.int64)


# --------------------------------------------------------------------- probability


def test_relabel_probability() -> None:
    assert relabel_probability(4) == pytest.approx(0.8)
    assert relabel_probability(0) == 0.0
    assert relabel_probability(1) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="k must be an integer >= 0"):
        relabel_probability(-1)


@pytest.mark.parametrize("strategy", ["future", "final", "episode"])
def test_relabel_ratio_k4(strategy: str) -> None:
    s = make_sample(20000, 3, burn_in=1, seed=1)
    out = relabel(s, strategy, 4, np.random.default_rng(2), sparse_goal_reward)
    # std of the fraction is sqrt(0.16 / 20000) ~ 0.0028: bound is > 5 sigma.
    assert abs(out.relabelled.mean() - 0.8) < 0.015
    # relabelled flag agrees with where the goal came from
    np.testing.assert_array_equal(out.relabelled, out.goal[:, 1] >= 0)


def test_k0_never_relabels() -> None:
    s = make_sample(500, 3)
    out = relabel(s, "future", 0, np.random.default_rng(0), sparse_goal_reward)
    assert not out.relabelled.any()
    np.testing.assert_array_equal(out.goal, s.obs["desired_goal"][:, -1])


# --------------------------------------------------------------------- strategies


def test_future_goals_are_from_same_episode_and_after_every_step() -> None:
    seq_len, burn_in = 4, 2
    s = make_sample(5000, seq_len, burn_in=burn_in, seed=3)
    out = relabel(s, "future", 10**6, np.random.default_rng(4), sparse_goal_reward)
    r = out.relabelled
    assert r.mean() > 0.99
    ep_of_row = s.obs["proprio"][:, -1, 0]
    np.testing.assert_array_equal(out.goal[r, 0], ep_of_row[r])  # same episode
    g = _goal_t(out)[r]
    low = (s.start + seq_len)[r]
    assert (g >= low).all(), "future goal lies in the past of some step"
    assert (g <= s.length[r]).all()
    # every achieved goal in the window is at or before the goal's index
    assert (s.obs["achieved_goal"][r, :, 1] <= g[:, None]).all()
    # both ends of [t0 + seq_len, T] are reachable
    assert (g == low).any() and (g == s.length[r]).any()


def test_future_goal_uniform_over_range() -> None:
    # One episode, fixed window: goal index should be uniform over [t0 + seq_len, T].
    buf = EpisodeReplay(SPEC, M, M)
    buf.add_episode(make_episode(0, 10))
    s = buf.sample(30000, 10 - 4, np.random.default_rng(0))  # t0 in [0, 4]
    out = relabel(s, "future", 10**6, np.random.default_rng(1), sparse_goal_reward)
    sel = out.relabelled & (s.start == 0)
    counts = np.bincount(_goal_t(out)[sel], minlength=11)[6:]  # indices 6..10
    frac = counts / counts.sum()
    np.testing.assert_allclose(frac, 0.2, atol=0.03)


def test_final_uses_index_T() -> None:
    s = make_sample(2000, 3, burn_in=2, seed=5)
    out = relabel(s, "final", 4, np.random.default_rng(6), sparse_goal_reward)
    r = out.relabelled
    np.testing.assert_array_equal(_goal_t(out)[r], s.length[r])
    np.testing.assert_array_equal(out.goal[r, 0], s.obs["proprio"][r, -1, 0])


def test_episode_goals_within_whole_episode() -> None:
    s = make_sample(5000, 3, seed=7)
    out = relabel(s, "episode", 4, np.random.default_rng(8), sparse_goal_reward)
    r = out.relabelled
    g = _goal_t(out)[r]
    assert (g >= 0).all() and (g <= s.length[r]).all()
    np.testing.assert_array_equal(out.goal[r, 0], s.obs["proprio"][r, -1, 0])
    # not restricted to the future: some goals precede the window start, some reach T
    assert (g < s.start[r]).any()
    assert (g == 0).any() and (g == s.length[r]).any()


def test_none_leaves_goals_alone() -> None:
    s = make_sample(300, 3, burn_in=1)
    before = s.obs["desired_goal"].copy()
    out = relabel(s, "none", 4, None, sparse_goal_reward)  # type: ignore[arg-type]
    assert not out.relabelled.any()
    np.testing.assert_array_equal(out.goal, before[:, -1])
    np.testing.assert_array_equal(out.obs["desired_goal"], before)


def test_unrelabelled_rows_keep_stored_goal() -> None:
    s = make_sample(2000, 3)
    out = relabel(s, "future", 4, np.random.default_rng(0), sparse_goal_reward)
    keep = ~out.relabelled
    assert keep.any()
    np.testing.assert_array_equal(out.goal[keep], s.obs["desired_goal"][keep, -1])


# --------------------------------------------------------------------- batch structure


@pytest.mark.parametrize("strategy", HER_STRATEGIES)
def test_same_goal_at_every_step_and_passthrough(strategy: str) -> None:
    s = make_sample(256, 4, burn_in=3)
    out = relabel(s, strategy, 4, np.random.default_rng(0), sparse_goal_reward)
    S = 7
    assert out.obs["desired_goal"].shape == (256, S + 1, 3)
    assert out.obs["desired_goal"].dtype == np.float32 and out.goal.dtype == np.float32
    np.testing.assert_array_equal(
        out.obs["desired_goal"], np.broadcast_to(out.goal[:, None], (256, S + 1, 3))
    )
    assert out.reward.shape == (256, S) and out.reward.dtype == np.float32
    assert out.relabelled.shape == (256,) and out.relabelled.dtype == bool
    for key in ("image", "proprio", "achieved_goal", "state"):
        assert out.obs[key] is s.obs[key]
    assert out.action is s.action and out.valid is s.valid
    assert out.is_first is s.is_first and out.train_mask is s.train_mask
    np.testing.assert_array_equal(out.demo, s.demo)


def test_does_not_modify_sample() -> None:
    s = make_sample(200, 3, burn_in=1)
    before = s.obs["desired_goal"].copy()
    out = relabel(s, "future", 4, np.random.default_rng(0), sparse_goal_reward)
    assert out.relabelled.any()
    np.testing.assert_array_equal(s.obs["desired_goal"], before)


def test_same_rng_same_batch() -> None:
    s = make_sample(500, 3, burn_in=1)
    a = relabel(s, "future", 4, np.random.default_rng(11), sparse_goal_reward)
    b = relabel(s, "future", 4, np.random.default_rng(11), sparse_goal_reward)
    np.testing.assert_array_equal(a.goal, b.goal)
    np.testing.assert_array_equal(a.relabelled, b.relabelled)


# --------------------------------------------------------------------- rewards


@pytest.mark.parametrize("strategy", HER_STRATEGIES)
def test_rewards_use_next_achieved_goal(strategy: str) -> None:
    s = make_sample(1000, 4, burn_in=2, seed=9)
    out = relabel(s, strategy, 4, np.random.default_rng(10), neg_dist)
    ag = s.obs["achieved_goal"]
    for i in range(out.reward.shape[1]):
        want = neg_dist(ag[:, i + 1], out.goal)
        want = np.where(s.valid[:, i], want, 0.0)
        np.testing.assert_allclose(out.reward[:, i], want, rtol=1e-6)


def test_sparse_reward_zero_exactly_where_next_goal_reached() -> None:
    seq_len = 4
    s = make_sample(3000, seq_len, burn_in=0, seed=12)
    out = relabel(s, "future", 10**6, np.random.default_rng(13), sparse_goal_reward)
    r = out.relabelled
    # achieved goals step by 1 per frame, so only the frame equal to the goal succeeds.
    hit = s.obs["achieved_goal"][:, 1:, 1] == out.goal[:, None, 1]
    np.testing.assert_array_equal(out.reward[r], np.where(hit[r], 0.0, -1.0))
    # the last transition succeeds iff the goal index is t0 + seq_len
    np.testing.assert_array_equal(
        out.reward[r, -1] == 0.0, _goal_t(out)[r] == (s.start + seq_len)[r]
    )
    # the stored (unreachable) goal is never achieved
    np.testing.assert_array_equal(out.reward[~r], -1.0)


def test_padded_transitions_get_zero_reward() -> None:
    s = make_sample(500, 2, burn_in=5, seed=14)
    assert (~s.valid).any()

    def minus_one(a: np.ndarray, d: np.ndarray) -> np.ndarray:
        return -np.ones(a.shape[:-1], np.float32)

    out = relabel(s, "final", 4, np.random.default_rng(0), minus_one)
    np.testing.assert_array_equal(out.reward, np.where(s.valid[:, :-1], -1.0, 0.0))


def test_bad_reward_fn_shape_raises() -> None:
    s = make_sample(8, 2)
    with pytest.raises(ValueError, match=r"reward_fn must return .*\(B, S\)"):
        relabel(s, "final", 4, np.random.default_rng(0), lambda a, d: np.zeros(8, np.float32))


# --------------------------------------------------------------------- validation


def test_unknown_strategy_raises_listing_choices() -> None:
    s = make_sample(4, 2)
    with pytest.raises(ValueError, match="unknown HER strategy 'futur'.*future.*final.*episode.*none"):
        relabel(s, "futur", 4, np.random.default_rng(0), sparse_goal_reward)


@pytest.mark.parametrize("k", [-1, 2.5, True])
def test_bad_k_raises(k: object) -> None:
    s = make_sample(4, 2)
    with pytest.raises(ValueError, match="k must be an integer >= 0"):
        relabel(s, "future", k, np.random.default_rng(0), sparse_goal_reward)  # type: ignore[arg-type]


def test_relabel_requires_generator() -> None:
    s = make_sample(4, 2)
    with pytest.raises(ValueError, match="Generator"):
        relabel(s, "future", 4, np.random.RandomState(0), sparse_goal_reward)  # type: ignore[arg-type]


# --------------------------------------------------------------------- sparse_goal_reward


def test_sparse_goal_reward_values_and_shape() -> None:
    a = np.zeros((2, 3, 3), np.float32)
    d = np.zeros((2, 3, 3), np.float32)
    d[0, 0] = [0.03, 0.0, 0.0]  # inside
    d[0, 1] = [0.0, 0.0499, 0.0]  # inside
    d[0, 2] = [0.04, 0.04, 0.0]  # 0.0566 outside
    d[1, :] = [1.0, 0.0, 0.0]
    r = sparse_goal_reward(a, d)
    assert r.shape == (2, 3) and r.dtype == np.float32
    np.testing.assert_array_equal(r, [[0, 0, -1], [-1, -1, -1]])
    # broadcasting a single goal, custom threshold
    np.testing.assert_array_equal(sparse_goal_reward(a, np.array([0.1, 0, 0]), threshold=0.2), 0.0)


def test_sparse_goal_reward_bad_inputs() -> None:
    with pytest.raises(ValueError, match="goal dimensions differ"):
        sparse_goal_reward(np.zeros((2, 3)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="threshold"):
        sparse_goal_reward(np.zeros(3), np.zeros(3), threshold=0.0)


def test_replay_rewards_recomputed_for_the_real_goal_equal_the_env_step_rewards():
    """Episodes go into the replay without rewards; relabelling with the real goal (strategy none)
    recomputes every reward, and those equal what env.step returned, step for step."""
    import functools

    import robo_asym
    from robo_asym.replay import EpisodeReplay, relabel
    from robo_asym.rewards import sparse_goal_reward

    env = robo_asym.make("reach", obs_mode="state")
    replay = EpisodeReplay(env.obs_spec, 1_000, env.task.max_episode_steps)
    step_rewards = []
    arng = np.random.default_rng(3)
    for ep in range(4):
        obs, _ = env.reset(seed=ep)
        frames, actions, rewards = [obs], [], []
        for _ in range(env.task.max_episode_steps):
            # steer towards the goal half the time, so that rewards of 0 occur as well as -1
            a = arng.uniform(-1, 1, 4)
            if ep % 2:
                a[:3] = np.clip((obs["desired_goal"] - obs["achieved_goal"]) / 0.05, -1, 1)
            obs, r, *_ = env.step(a.astype(np.float32))
            frames.append(obs)
            actions.append(a.astype(np.float32))
            rewards.append(r)
        replay.add_episode({"obs": {k: np.stack([f[k] for f in frames]) for k in frames[0]},
                            "action": np.stack(actions)})
        step_rewards.append(rewards)
    step_rewards = np.array(step_rewards, dtype=np.float32)
    assert set(np.unique(step_rewards)) == {-1.0, 0.0}
    rng = np.random.default_rng(0)
    reward_fn = functools.partial(sparse_goal_reward, threshold=env.task.distance_threshold)
    sample = replay.sample(64, 6, rng)
    batch = relabel(sample, "none", 4, rng, reward_fn)
    expected = np.stack([step_rewards[e, s : s + 6] for e, s in zip(sample.episode_index, sample.start)])
    np.testing.assert_array_equal(batch.reward, expected)
    env.close()
