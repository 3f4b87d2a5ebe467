"""The environment API: spaces, determinism, goal/privileged separation, rewards, flicker."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import robo_asym
from robo_asym import specs
from robo_asym.envs import TASKS


def rollout(env, seed, steps=5, action_seed=0):
    obs, info = env.reset(seed=seed)
    out = [obs]
    arng = np.random.default_rng(action_seed)
    for _ in range(steps):
        obs, *_ = env.step(arng.uniform(-1, 1, 4).astype(np.float32))
        out.append(obs)
    return out, info


@pytest.mark.parametrize("task", sorted(TASKS))
def test_observation_layout(task):
    env = robo_asym.make(task, image_size=64)
    obs, info = env.reset(seed=0)
    assert set(obs) == set(specs.ALL_KEYS) - {specs.PERCEPT}  # percept: obs_mode="percept" only
    assert obs["image"].shape == (64, 64, 3) and obs["image"].dtype == np.uint8
    assert obs["proprio"].shape == (specs.PROPRIO_DIM,) and obs["proprio"].dtype == np.float32
    assert obs["state"].shape == ({"reach": (10,), "peek_push": (28,)}.get(task, (25,)))
    assert obs["desired_goal"].shape == obs["achieved_goal"].shape == (3,)
    assert info["is_success"] in (0.0, 1.0)
    assert isinstance(info["domain"], dict) and all(isinstance(v, (float, str)) for v in info["domain"].values())
    env.close()


@pytest.mark.render
@pytest.mark.parametrize("task,obs_mode", [(t, m) for t in sorted(TASKS) for m in ("pixels", "state", "percept")
                                           if not (t == "reach" and m == "percept")])  # refused: test_bad_input.py
def test_check_env(task, obs_mode):
    env = robo_asym.make(task, obs_mode=obs_mode, image_size=32)
    check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("task", ["push", "pick_and_place"])
def test_percept_is_the_block_as_the_camera_shows_it_and_flicker_blanks_it(task):
    env = robo_asym.make(task, obs_mode="percept")
    obs, _ = env.reset(seed=0)
    assert "image" not in obs and env.renderer is None
    assert env.observation_space["percept"].shape == obs["percept"].shape == (3,)
    for _ in range(5):
        np.testing.assert_array_equal(obs["percept"], obs["state"][3:6])  # object_pos, not the rel. pos or rotation
        obs, *_ = env.step(np.array([0.5, 0.0, -0.5, 0.0], np.float32))
    blank = robo_asym.make(task, obs_mode="percept", flicker=1.0)
    obs, info = blank.reset(seed=0)
    assert info["flicker"] and not obs["percept"].any() and obs["state"][3:6].any()


def _percept_rollout(task="push", episodes=3, steps=30, **env_kw):
    """``obs['percept']`` minus the true block ``(episodes, steps + 1, 3)``, the full percepts and states
    at every step, and the reset infos' domain summaries, of a percept env under fixed actions."""
    env = robo_asym.make(task, obs_mode="percept", **env_kw)
    errors, percepts, states, domains = [], [], [], []
    for ep in range(episodes):
        obs, info = env.reset(seed=ep)
        domains.append(info["domain"])
        ep_obs = [obs]
        for _ in range(steps):
            obs, *_ = env.step(np.array([0.3, -0.2, 0.0, 0.0], np.float32))
            ep_obs.append(obs)
        errors.append([o["percept"][:3] - o["state"][3:6] for o in ep_obs])
        percepts.append([o["percept"] for o in ep_obs])
        states.append([o["state"] for o in ep_obs])
    env.close()
    return np.array(errors, np.float64), np.array(percepts), np.array(states), domains


def test_percept_bias_is_one_offset_per_episode_in_the_table_plane_and_the_world_is_unchanged():
    err, _, states, domains = _percept_rollout(percept_bias_cm=3.0)
    assert np.abs(err - err[:, :1]).max() < 1e-6  # the same offset at every step of an episode
    np.testing.assert_allclose(np.linalg.norm(err[..., :2], axis=-1), 0.03, atol=1e-6)  # 3 cm in x-y
    assert np.abs(err[..., 2]).max() < 1e-6
    assert np.linalg.norm(err[0, 0] - err[1, 0]) > 1e-3  # a new direction each episode
    # the world is the one without the error: the same domains and the same trajectories of the true state
    _, _, perfect_states, perfect_domains = _percept_rollout()
    assert domains == perfect_domains
    np.testing.assert_array_equal(states, perfect_states)
    again, *_ = _percept_rollout(percept_bias_cm=3.0)
    np.testing.assert_array_equal(err, again)  # same seeds, same errors


def test_percept_noise_is_fresh_each_step_with_the_given_std_and_leaves_flicker_alone():
    err, *_ = _percept_rollout(episodes=4, steps=60, percept_noise_cm=2.0)
    flat = err.reshape(-1, 3)
    assert np.linalg.norm(flat[0] - flat[1]) > 1e-4
    np.testing.assert_allclose(flat.std(axis=0), 0.02, rtol=0.15)
    assert np.abs(flat.mean(axis=0)).max() < 0.003
    # with flicker, the same steps are blanked (all zeros) as without the noise
    _, noisy, _, _ = _percept_rollout(episodes=2, steps=40, flicker=0.5, percept_noise_cm=2.0)
    _, clean, _, _ = _percept_rollout(episodes=2, steps=40, flicker=0.5)
    blank_noisy, blank_clean = ~noisy.any(axis=-1), ~clean.any(axis=-1)
    assert blank_clean.any() and (~blank_clean).any()
    np.testing.assert_array_equal(blank_noisy, blank_clean)


def test_percept_error_moves_only_the_block_on_peek_push():
    _, noisy, _, _ = _percept_rollout("peek_push", episodes=2, steps=20, percept_bias_cm=2.0, percept_noise_cm=1.0)
    _, clean, _, _ = _percept_rollout("peek_push", episodes=2, steps=20)
    np.testing.assert_array_equal(noisy[..., 3:], clean[..., 3:])  # marker and flag as the scene shows them
    assert np.abs(noisy[..., :3] - clean[..., :3]).min(axis=-1).max() > 0


def test_percept_errors_round_trip_in_the_config_and_stay_out_of_it_when_zero():
    from robo_asym.envs import EnvConfig

    cfg = EnvConfig(task="push", obs_mode="percept", percept_bias_cm=2.0, percept_noise_cm=1.5)
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg
    assert not {"percept_bias_cm", "percept_noise_cm"} & set(EnvConfig(task="push").to_dict())


def test_a_percept_error_is_refused_where_nothing_reads_percept():
    import dataclasses

    from robo_asym.config import load_preset
    from robo_asym.distill.config import DistillConfig

    cfg = load_preset("push-pixels")
    noisy = cfg.env.replace(percept_noise_cm=2.0)
    with pytest.raises(ValueError, match=r"percept_noise_cm perturbs obs\['percept'\], which actor 'recurrent' .*"
                                         r"--actor recurrent-percept.* or set percept_noise_cm to 0"):
        dataclasses.replace(cfg, env=noisy)
    percept = load_preset("push-percept")
    dataclasses.replace(percept, env=percept.env.replace(percept_noise_cm=2.0))  # a percept actor reads it
    with pytest.raises(ValueError, match=r"percept_bias_cm perturbs .* a distilled image student .*; "
                                         r"set percept_bias_cm to 0"):
        DistillConfig(env=cfg.env.replace(percept_bias_cm=1.0))
    with pytest.raises(ValueError, match="percept_noise_cm perturbs obs"):
        robo_asym.make("push", percept_noise_cm=2.0)  # a pixel env: the camera, not percept, is what is read
    with pytest.raises(ValueError, match="percept_bias_cm must be a finite number >= 0"):
        robo_asym.make("push", obs_mode="percept", percept_bias_cm=-1.0)


def test_state_mode_has_no_image_and_no_renderer():
    env = robo_asym.make("push", obs_mode="state")
    obs, _ = env.reset(seed=0)
    assert "image" not in obs and env.renderer is None


def test_registered_ids():
    env = gym.make("robo_asym/Push-v0", obs_mode="state")
    obs, _ = env.reset(seed=1)
    assert obs["state"].shape == (25,)
    steps = 0
    while True:
        *_, term, trunc, _ = env.step(env.action_space.sample())
        steps += 1
        if term or trunc:
            break
    assert steps == 50  # 50-step episodes, as gymnasium-robotics
    env.close()


def test_same_seed_same_episode_different_seed_different_domain():
    a = robo_asym.make("push", image_size=48)
    b = robo_asym.make("push", image_size=48)
    obs_a, info_a = rollout(a, seed=7)
    obs_b, info_b = rollout(b, seed=7)
    for x, y in zip(obs_a, obs_b):
        for k in x:
            np.testing.assert_array_equal(x[k], y[k], err_msg=k)
    assert info_a["domain"] == info_b["domain"]
    obs_c, info_c = rollout(b, seed=8)
    assert info_c["domain"] != info_a["domain"]
    assert not np.array_equal(obs_c[0]["image"], obs_a[0]["image"])
    a.close()
    b.close()


def test_seed_in_make_fixes_the_stream():
    a = robo_asym.make("reach", obs_mode="state", seed=3)
    b = robo_asym.make("reach", obs_mode="state", seed=3)
    np.testing.assert_array_equal(a.reset()[0]["desired_goal"], b.reset()[0]["desired_goal"])


def test_desired_goal_never_drawn_in_actor_image():
    """The goal reaches the actor as a vector only. Two episodes that differ only in their goal give the
    same images through reset and step, where a goal marker would be moved (gymnasium-robotics' render
    callback moves its target site to the goal before each frame)."""
    import mujoco

    kw = dict(randomization="train", groups=["texture", "lighting", "camera"], image_size=64)
    a, b = robo_asym.make("push", **kw), robo_asym.make("push", **kw)
    a.reset(seed=0)
    b.reset(seed=0)
    b.goal = a.goal + np.array([0.08, -0.08, 0.0])  # another table goal, in view
    action = np.array([0.3, 0.2, 0.0, 0.0], np.float32)
    for _ in range(3):
        oa, *_ = a.step(action)
        ob, *_ = b.step(action)
        assert not np.array_equal(oa["desired_goal"], ob["desired_goal"])
        np.testing.assert_array_equal(oa["image"], ob["image"])
    # The camera sees b's goal: a block put there changes the picture, so a marker there would too.
    before = b.renderer.render(b.data).copy()
    adr = b._obj_qpos
    b.data.qpos[adr : adr + 3] = b.goal
    mujoco.mj_forward(b.model, b.data)
    assert np.abs(b.renderer.render(b.data).astype(int) - before).sum() > 0
    a.close()
    b.close()


def test_a_second_env_in_the_process_does_not_change_what_the_first_renders():
    """Texture uploads go to the env's own GL context even after another env (an in-run evaluation's)
    has rendered: the first env's next episode looks the same as without the other env."""
    def next_episode_image(with_other_env: bool) -> np.ndarray:
        env = robo_asym.make("reach", image_size=32)
        env.reset(seed=0)
        if with_other_env:
            other = robo_asym.make("reach", image_size=32, randomization="heldout")
            other.reset(seed=5)
            other.step(np.zeros(4, np.float32))
            other.close()
        image = env.reset(seed=1)[0]["image"]
        env.close()
        return image

    np.testing.assert_array_equal(next_episode_image(False), next_episode_image(True))


def test_actor_view_excludes_privileged_state():
    env = robo_asym.make("push", image_size=32)
    obs, _ = env.reset(seed=0)
    view = specs.actor_view(obs)
    assert set(view._fields) == set(specs.ACTOR_KEYS)
    assert not any(f in view._fields for f in specs.PRIVILEGED_KEYS)
    for arr in view:
        assert not np.shares_memory(arr, obs["state"])
        assert not np.shares_memory(arr, obs["achieved_goal"])
    env.close()


def test_observations_do_not_share_memory_across_steps():
    env = robo_asym.make("push", image_size=32)
    first, _ = env.reset(seed=0)
    second, *_ = env.step(np.ones(4, dtype=np.float32))
    for k in first:
        assert not np.shares_memory(first[k], second[k]), k
    env.close()


def test_compute_reward_vectorised_and_equals_step_reward():
    env = robo_asym.make("push", obs_mode="state")
    obs, _ = env.reset(seed=0)
    rewards, achieved, desired, infos = [], [], [], []
    for _ in range(20):
        obs, r, _, _, info = env.step(env.action_space.sample())
        rewards.append(r)
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
    achieved, desired = np.stack(achieved), np.stack(desired)
    batch = env.unwrapped.compute_reward(achieved, desired, infos)
    np.testing.assert_array_equal(batch, np.array(rewards, dtype=np.float32))
    np.testing.assert_array_equal(env.unwrapped.compute_reward(achieved, desired, None), batch)
    grid = env.unwrapped.compute_reward(achieved.reshape(4, 5, 3), desired.reshape(4, 5, 3), {})
    assert grid.shape == (4, 5)
    # a goal exactly on the achieved point scores 0, one 6 cm away scores -1
    a = np.zeros((2, 3))
    d = np.array([[0.0, 0.0, 0.0], [0.06, 0.0, 0.0]])
    np.testing.assert_array_equal(env.unwrapped.compute_reward(a, d, None), [0.0, -1.0])


def test_success_matches_reward():
    env = robo_asym.make("reach", obs_mode="state")
    obs, _ = env.reset(seed=0)
    for _ in range(50):
        a = np.zeros(4)
        a[:3] = np.clip((obs["desired_goal"] - obs["achieved_goal"]) / 0.05, -1, 1)
        obs, r, _, _, info = env.step(a)
        assert (r == 0.0) == (info["is_success"] == 1.0)
    assert info["is_success"] == 1.0


def test_flicker_blanks_image_but_not_state():
    env = robo_asym.make("push", flicker=1.0, image_size=32)
    obs, info = env.reset(seed=0)
    assert info["flicker"] and not obs["image"].any()
    assert np.abs(obs["state"]).sum() > 0
    env2 = robo_asym.make("push", flicker=0.5, image_size=32)
    env2.reset(seed=0)
    flags = [env2.step(np.zeros(4, dtype=np.float32))[4]["flicker"] for _ in range(200)]
    assert 0.35 < np.mean(flags) < 0.65
    env.close()
    env2.close()


def test_pick_and_place_fingers_move_push_fingers_blocked():
    env = robo_asym.make("pick_and_place", obs_mode="state", randomization="none")
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.array([0, 0, 0, 1.0], dtype=np.float32))
    assert obs["proprio"][6:8].min() > 0.02  # opened
    env = robo_asym.make("push", obs_mode="state", randomization="none")
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.array([0, 0, 0, 1.0], dtype=np.float32))
    np.testing.assert_allclose(obs["proprio"][6:8], 0.0, atol=1e-9)


def test_non_finite_action_is_refused_before_stepping():
    env = robo_asym.make("push", obs_mode="state", randomization="none")
    obs, _ = env.reset(seed=0)
    qpos = env.data.qpos.copy()
    for action, index in (([0.0, np.nan, 0.0, 0.0], [1]), ([np.inf, 0.0, 0.0, -np.inf], [0, 3])):
        with pytest.raises(ValueError, match=rf"action contains NaN or inf at index \{index}.*not stepped"):
            env.step(np.array(action, np.float32))
    np.testing.assert_array_equal(env.data.qpos, qpos)  # nothing moved
    env.step(np.zeros(4, np.float32))  # and the env still works
    env.close()


def _block_pixels(env) -> int:
    """Pixels of the actor's image that show the block (segmentation render of the actor camera)."""
    import mujoco

    u = env.unwrapped
    block = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_GEOM, "object0")
    with mujoco.Renderer(u.model, u.image_size, u.image_size) as r:
        r.enable_segmentation_rendering()
        r.update_scene(u.data, camera=u.renderer.camera_name)
        seg = r.render()
    return int(np.sum((seg[..., 0] == block) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM)))


def test_camera_fovy_frames_the_workspace_tighter():
    """camera_fovy replaces the actor camera's field of view; the camera group's fovy offsets add to it,
    and the block covers more of the image. The setting travels with the config."""
    import mujoco

    default = robo_asym.make("push", randomization="none")
    narrow = robo_asym.make("push", randomization="none", camera_fovy=30)
    cam = mujoco.mj_name2id(narrow.unwrapped.model, mujoco.mjtObj.mjOBJ_CAMERA, "front")
    ratios = []
    for seed in range(3):
        default.reset(seed=seed)
        narrow.reset(seed=seed)
        assert narrow.unwrapped.model.cam_fovy[cam] == 30.0
        ratios.append(_block_pixels(narrow) / max(_block_pixels(default), 1))
    assert default.unwrapped.model.cam_fovy[cam] == 45.0
    # (tan 22.5 / tan 15)^2 = 2.4 for the area
    assert min(ratios) > 1.8
    train = robo_asym.make("push", randomization="train", camera_fovy=30)
    fovs = []
    for seed in range(10):
        train.reset(seed=seed)
        fovs.append(float(train.unwrapped.model.cam_fovy[cam]))
    assert min(fovs) >= 30.0 - 4.5 - 1e-9 and max(fovs) <= 30.0 + 4.5 + 1e-9 and np.ptp(fovs) > 0.5
    cfg = narrow.unwrapped.config
    assert type(cfg).from_dict(cfg.to_dict()) == cfg and cfg.to_dict()["camera_fovy"] == 30.0
    assert "camera_fovy" not in default.unwrapped.config.to_dict()  # older versions read configs without it
    # the narrowest lens with heldout's fovy offsets tripled would reach 10 - 20 degrees: clamped to stay a lens
    extreme = robo_asym.make("push", randomization="heldout", camera_fovy=10, group_strength={"camera": 3.0},
                             obs_mode="state")
    low = []
    for seed in range(20):
        extreme.reset(seed=seed)
        low.append(float(extreme.unwrapped.model.cam_fovy[cam]))
        assert extreme.unwrapped.domain.summary["camera/fovy_delta_deg"] == low[-1] - 10.0
    assert min(low) == 1.0
    for e in (default, narrow, train, extreme):
        e.close()


def test_camera_geometry_puts_the_block_where_the_image_shows_it():
    """FetchEnv.camera_geometry is this episode's randomised camera: the block's eight corners, projected, span
    the pixels that show the block in a segmentation render (to a pixel, at 160 px), after reset and after
    steps, while the scene's nominal camera misplaces the block by pixels (so the draw is really read)."""
    import mujoco

    from robo_asym.geometry import project

    env = robo_asym.make("push", randomization="train", image_size=160)
    u = env.unwrapped
    block = mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_GEOM, "object0")
    nominal = robo_asym.make("push", randomization="none", image_size=160)
    nominal.reset(seed=0)
    nominal_cam = nominal.unwrapped.camera_geometry()
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
    misses = []
    with mujoco.Renderer(u.model, 160, 160) as r:
        r.enable_segmentation_rendering()
        for seed in range(4):
            env.reset(seed=seed)
            for step in range(2):
                turn = u.data.geom_xmat[block].reshape(3, 3)
                corners = u.data.geom_xpos[block] + (signs * u.model.geom_size[block]) @ turn.T
                cam = u.camera_geometry()
                uv = project(corners, cam)
                r.update_scene(u.data, camera=u.renderer.camera_name)
                seg = r.render()
                rows, cols = np.nonzero((seg[..., 0] == block) & (seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM))
                # pixel j spans [j, j + 1): the block's pixels run from floor(min) to ceil(max) - 1
                np.testing.assert_allclose([cols.min(), cols.max() + 1, rows.min(), rows.max() + 1],
                                           [uv[:, 0].min(), uv[:, 0].max(), uv[:, 1].min(), uv[:, 1].max()],
                                           atol=1.0, err_msg=f"seed {seed}, step {step}")
                misses.append(float(np.abs(project(corners, nominal_cam) - uv).max()))
                env.step(np.array([0.0, 0.0, 0.5, 0.0], np.float32))  # up, away from the block
    assert max(misses) > 3.0, misses  # the randomised camera is not the nominal one
    env.close()
    nominal.close()
