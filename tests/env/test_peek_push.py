"""peek_push: the pad that counts is visible only through the marker, the reward and hindsight relabelling
score the block against that pad, and the scripted expert (peek, then push) solves it."""

import functools

import numpy as np
import pytest

import robo_asym
from robo_asym import specs
from robo_asym.experts import scripted
from robo_asym.replay import EpisodeReplay, relabel
from robo_asym.rewards import sparse_goal_reward

OBJ = slice(*specs.PEEK_STATE_LAYOUT["object_pos"])
SIDE = slice(*specs.PEEK_STATE_LAYOUT["peek_side"])
MARKER = slice(*specs.PEEK_STATE_LAYOUT["marker_xy"])


def run_expert(env, seed, side=None):
    """One expert episode: the observations (reset first) and the actions."""
    obs, _ = env.reset(seed=seed, options=None if side is None else {"peek_side": side})
    expert = scripted("peek_push")
    expert.reset()
    frames, actions = [obs], []
    for _ in range(env.unwrapped.task.max_episode_steps):
        a = expert.act(obs)
        obs, *_ = env.step(a)
        frames.append(obs)
        actions.append(a)
    return frames, actions


def test_state_says_the_side_and_the_actor_view_has_no_field_for_it():
    env = robo_asym.make("peek_push", randomization="none", obs_mode="state")
    obs, _ = env.reset(seed=0, options={"peek_side": -1})
    assert obs["state"].shape == (28,) and env.observation_space["state"].shape == (28,)
    assert obs["state"][SIDE][0] == -1.0
    np.testing.assert_allclose(obs["state"][MARKER], env.unwrapped.marker_xy)
    assert set(specs.actor_view(obs)._fields) == {"image", "proprio", "desired_goal", "percept"}
    assert specs.actor_view(obs).percept is None  # obs_mode="percept" only


def test_percept_shows_the_flag_only_while_the_gripper_is_over_the_marker():
    """obs_mode="percept" (what a perfect perception module reads off the image): the same inputs for either
    side until the reveal, then the flag says the side; the marker's place is visible throughout."""
    flag = slice(*specs.PEEK_PERCEPT_LAYOUT["peek_flag"])
    envs = [robo_asym.make("peek_push", randomization="train", obs_mode="percept") for _ in range(2)]
    for seed in (7, 8):
        obs = [e.reset(seed=seed, options={"peek_side": s})[0] for e, s in zip(envs, (1, -1))]
        expert = [scripted("peek_push") for _ in envs]
        for x in expert:
            x.reset()
        seen = {1: [], -1: []}
        for _ in range(40):
            for side, o, e in zip((1, -1), obs, envs):
                np.testing.assert_allclose(o["percept"][:3], o["state"][OBJ])
                np.testing.assert_allclose(o["percept"][3:5], e.unwrapped.marker_xy, rtol=1e-6)
                drawn = e.unwrapped.model.geom_rgba[e.unwrapped._flags[side], 3] > 0  # what an image would show
                assert o["percept"][flag][0] == (side if drawn else 0.0)
                seen[side].append(e.unwrapped.revealed)
            if not envs[0].unwrapped.revealed:
                for a, b in zip(*(specs.actor_view(o) for o in obs)):
                    np.testing.assert_array_equal(a, b)
            a = expert[0].act(obs[0])
            expert[1].act(obs[1])
            obs = [e.step(a)[0] for e in envs]
        assert any(seen[1]) and any(seen[-1]) and not seen[1][0]


@pytest.mark.parametrize("split", ["none", "train"])
def test_actor_sees_the_same_world_for_either_side_until_the_gripper_is_over_the_marker(split):
    """Same seed, opposite sides: every actor input is identical while the gripper stays away from the
    marker, and the images differ once it is above it (the flag)."""
    envs = [robo_asym.make("peek_push", randomization=split, image_size=48) for _ in range(2)]
    for seed in (7, 8):  # the second episode starts where the first revealed the flag
        peek_on_opposite_sides(envs, seed)


def peek_on_opposite_sides(envs, seed):
    obs = [e.reset(seed=seed, options={"peek_side": s})[0] for e, s in zip(envs, (1, -1))]
    assert obs[0]["state"][SIDE][0] == 1.0 and obs[1]["state"][SIDE][0] == -1.0
    still = np.zeros(4, np.float32)
    for _ in range(3):
        views = [specs.actor_view(o) for o in obs]
        for a, b in zip(*views):
            np.testing.assert_array_equal(a, b)
        assert not any(e.unwrapped.revealed for e in envs)
        obs = [e.step(still)[0] for e in envs]
    expert = [scripted("peek_push") for _ in envs]
    for x in expert:
        x.reset()
    for _ in range(20):  # the expert's detour, the same actions in both envs
        a = expert[0].act(obs[0])
        expert[1].act(obs[1])
        obs = [e.step(a)[0] for e in envs]
        if envs[0].unwrapped.revealed:
            break
    assert envs[0].unwrapped.revealed and envs[1].unwrapped.revealed
    np.testing.assert_array_equal(obs[0]["proprio"], obs[1]["proprio"])
    diff = np.abs(obs[0]["image"].astype(int) - obs[1]["image"].astype(int)).sum(axis=-1)
    assert (diff > 60).sum() >= 4, "the flag should show on opposite ends of the marker"


def test_reward_scores_the_block_against_the_pad_that_counts():
    env = robo_asym.make("peek_push", randomization="none", obs_mode="state")
    u = env.unwrapped
    for side in (1, -1):
        obs, _ = env.reset(seed=3, options={"peek_side": side})
        pad = obs["desired_goal"] + np.array([0.0, side * u.peek.pad_offset, 0.0])
        np.testing.assert_allclose(obs["achieved_goal"] + u.goal_offset, obs["state"][OBJ], atol=1e-6)
        for target, expected in ((pad, 0.0), (pad - 2 * u.goal_offset, -1.0)):  # the true pad, the other one
            qadr = u._obj_qpos
            u.data.qpos[qadr : qadr + 3] = target
            u.data.qvel[:] = 0.0
            obs, reward, *_, info = env.step(np.zeros(4, np.float32))
            assert reward == expected and info["is_success"] == float(expected == 0.0)


def test_the_side_is_a_fair_coin_from_the_episode_seed():
    env = robo_asym.make("peek_push", randomization="none", obs_mode="state")
    sides = [env.reset(seed=s)[0]["state"][SIDE][0] for s in range(200)]
    assert set(sides) == {-1.0, 1.0}
    assert 0.4 < np.mean(np.array(sides) > 0) < 0.6
    again = [env.reset(seed=s)[0]["state"][SIDE][0] for s in range(20)]
    assert again == sides[:20]
    # overriding the side changes nothing else of the layout
    a = env.reset(seed=5, options={"peek_side": 1})[0]
    b = env.reset(seed=5, options={"peek_side": -1})[0]
    np.testing.assert_array_equal(a["desired_goal"], b["desired_goal"])
    np.testing.assert_array_equal(a["state"][:25], b["state"][:25])
    with pytest.raises(ValueError, match="peek_side"):
        env.reset(seed=0, options={"peek_side": 0})
    with pytest.raises(ValueError, match="peek_push only"):
        robo_asym.make("push", obs_mode="state").reset(seed=0, options={"peek_side": 1})


@pytest.mark.parametrize("split,least", [("train", 0.95), ("heldout", 0.9)])  # 100 episodes: eval/RESULTS.md
def test_expert_peeks_then_pushes(split, least):
    env = robo_asym.make("peek_push", randomization=split, obs_mode="state")
    wins, peeked = [], []
    for seed in range(2000, 2016):
        frames, _ = run_expert(env, seed)
        wins.append(float(np.linalg.norm(frames[-1]["achieved_goal"] - frames[-1]["desired_goal"]) < 0.05))
        grip = np.stack([f["state"][:3] for f in frames])
        peeked.append(bool(np.any(np.linalg.norm(grip[:, :2] - frames[0]["state"][MARKER], axis=1) < 0.035)))
    assert all(peeked)
    assert np.mean(wins) >= least


def test_pads_and_marker_stay_clear_of_distractors_and_the_block():
    env = robo_asym.make("peek_push", randomization="train", obs_mode="state")
    u = env.unwrapped
    seen = 0
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        block = obs["state"][OBJ][:2]
        assert np.linalg.norm(block - u.marker_xy) >= u.peek.marker_clearance
        pads = [obs["desired_goal"][:2] + np.array([0.0, s * u.peek.pad_offset]) for s in (1, -1)]
        for k in range(int(u.domain.summary.get("distractors/placed", 0))):
            body = u.model.body(f"distractor{k}").id
            xy = u.data.xpos[body][:2]
            seen += 1
            for p in pads:
                assert np.linalg.norm(xy - p) > 0.03
            assert np.linalg.norm(xy - u.marker_xy) > 0.05
    assert seen > 10


def test_hindsight_goals_keep_the_episode_side():
    """A relabelled goal is an achieved goal of the episode, so goal + that episode's pad offset is a place the
    block really was, and the recomputed rewards score the block against it."""
    env = robo_asym.make("peek_push", randomization="none", obs_mode="state")
    replay = EpisodeReplay(env.unwrapped.obs_spec, 2_000, env.unwrapped.task.max_episode_steps)
    blocks, sides = [], []
    for seed, side in ((0, 1), (1, -1), (2, 1), (3, -1)):
        frames, actions = run_expert(env, seed, side)
        replay.add_episode({"obs": {k: np.stack([f[k] for f in frames]) for k in frames[0]},
                            "action": np.stack(actions)})
        blocks.append(np.stack([f["state"][OBJ] for f in frames]))
        sides.append(side)
    rng = np.random.default_rng(0)
    reward_fn = functools.partial(sparse_goal_reward, threshold=0.05)
    sample = replay.sample(64, 8, rng)
    batch = relabel(sample, "future", 4, rng, reward_fn)
    assert batch.relabelled.any()
    pad = env.unwrapped.peek.pad_offset
    for i in np.flatnonzero(batch.relabelled):
        ep = int(sample.episode_index[i])
        world_goal = batch.goal[i] + np.array([0.0, sides[ep] * pad, 0.0], np.float32)
        assert np.min(np.linalg.norm(blocks[ep] - world_goal, axis=1)) < 1e-5
        start = int(sample.start[i])
        next_blocks = blocks[ep][start + 1 : start + 9]
        expected = -(np.linalg.norm(next_blocks - world_goal, axis=1) > 0.05).astype(np.float32)
        np.testing.assert_array_equal(batch.reward[i], expected)


def _pixel_margin(model, data, camera, point, size):
    """Pixels between ``point``'s projection in ``camera`` and the nearest image edge (negative: out of view)."""
    rot = data.cam_xmat[camera].reshape(3, 3)
    rel = rot.T @ (point - data.cam_xpos[camera])
    f = (size / 2) / np.tan(np.deg2rad(model.cam_fovy[camera]) / 2)
    return size / 2 - max(abs(f * rel[0] / rel[2]), abs(f * rel[1] / rel[2]))


@pytest.mark.parametrize("split,least", [("train", 1.0), ("val", 1.0), ("heldout", 0.9)])
def test_both_flags_are_in_the_camera_view(split, least):
    """The reveal is readable: both flag positions project inside the actor's image (train and val always;
    heldout's camera offsets, beyond train's, may turn it away in a few episodes)."""
    import mujoco

    env = robo_asym.make("peek_push", randomization=split, obs_mode="state")
    u = env.unwrapped
    cam = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_CAMERA, "front")
    seen = []
    for seed in range(60):
        env.reset(seed=seed)
        seen.append(min(_pixel_margin(u.model, u.data, cam, u.data.geom_xpos[g], 84) for g in u._flags.values()) > 2)
    assert np.mean(seen) >= least


def test_episode_events_say_whether_the_flag_showed_and_whether_the_block_ended_on_the_decoy():
    """What evaluation reports as peeked_rate and decoy_rate: the expert peeks and never ends on the decoy; a
    block put on the other pad counts as the lost gamble, on the true pad not."""
    env = robo_asym.make("peek_push", randomization="none", obs_mode="state")
    u = env.unwrapped
    frames, _ = run_expert(env, 11, side=-1)
    events = u.episode_events()
    assert events["peeked"] == 1.0 and events["decoy"] == 0.0
    blind = robo_asym.make("peek_push", randomization="none", obs_mode="percept", flicker=1.0)
    frames, _ = run_expert(blind, 11, side=-1)  # the gripper goes over the marker, but every input is blank
    assert min(np.linalg.norm(f["state"][:2] - f["state"][MARKER]) for f in frames) < 0.035
    assert blind.unwrapped.episode_events()["peeked"] == 0.0
    obs, _ = env.reset(seed=11, options={"peek_side": 1})
    assert u.episode_events()["peeked"] == 0.0  # reset clears the episode's events
    for pad, decoy in ((obs["desired_goal"] - u.goal_offset, 1.0), (obs["desired_goal"] + u.goal_offset, 0.0)):
        u.data.qpos[u._obj_qpos : u._obj_qpos + 3] = pad
        u.data.qvel[:] = 0.0
        env.step(np.zeros(4, np.float32))
        assert u.episode_events()["decoy"] == decoy and u.episode_events()["peeked"] == 0.0


def test_a_reveal_counts_as_peeked_only_once_an_action_follows_it():
    """peeked_rate counts what the actor could act on: an observation over the marker that ends the episode
    (no action follows it) does not make the episode peeked; the next action does."""
    env = robo_asym.make("peek_push", randomization="none", obs_mode="percept")
    u = env.unwrapped
    obs, _ = env.reset(seed=11, options={"peek_side": 1})
    expert = scripted("peek_push")
    expert.reset()
    for _ in range(u.task.max_episode_steps):
        if u.revealed:
            break
        assert u.episode_events()["peeked"] == 0.0
        obs, *_ = env.step(expert.act(obs))
    assert u.revealed and obs["percept"][-1] == 1.0  # the flag shows in this observation...
    assert u.episode_events()["peeked"] == 0.0  # ...but no action has followed it yet
    env.step(expert.act(obs))
    assert u.episode_events()["peeked"] == 1.0


def test_the_auxiliary_target_is_the_block_the_image_shows_not_the_goal_frame():
    # achieved_goal is the block minus the true pad's offset: a pixel actor cannot read it off a frame
    # that shows no flag, so the auxiliary head regresses the block's position, the same for either side
    env = robo_asym.make("peek_push", randomization="none", obs_mode="state")
    targets = {}
    for side in (-1, 1):
        obs, _ = env.reset(seed=3, options={"peek_side": side})
        targets[side] = specs.block_position(obs["achieved_goal"], obs["state"])
        np.testing.assert_array_equal(targets[side], obs["state"][OBJ])
        np.testing.assert_allclose(obs["achieved_goal"] + env.unwrapped.goal_offset, targets[side], atol=1e-6)
    np.testing.assert_array_equal(targets[-1], targets[1])
    for task in ("push", "reach"):  # elsewhere the goal frame is the block (the gripper on reach)
        obs, _ = robo_asym.make(task, randomization="none", obs_mode="state").reset(seed=3)
        np.testing.assert_array_equal(specs.block_position(obs["achieved_goal"], obs["state"]), obs["achieved_goal"])
