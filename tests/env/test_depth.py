"""A depth camera (EnvConfig.image_kind "depth"): the encoding, the env's depth image, what changes it and what
does not, and a depth policy fed a real sensor's depth map (robo_asym.Policy)."""

import dataclasses
from pathlib import Path

import mujoco
import numpy as np
import pytest

import robo_asym
from robo_asym import specs
from robo_asym.envs import EnvConfig
from robo_asym.randomisation.groups.noise import ImageNoise
from robo_asym.rendering.renderer import CAMERAS

SIZE = 48
ROOT = Path(__file__).resolve().parents[2]


def test_the_encoding_maps_metres_to_levels_and_holes_to_zero():
    near, far = specs.depth_window("front")
    lo, hi = specs.DEPTH_COARSE_M
    depth = np.array([[near, far, near + (far - near) / 4, 0.1], [0.0, np.nan, np.inf, specs.DEPTH_MAX_M + 0.01],
                      [-1.0, hi, lo + (hi - lo) / 4, 2.0]], np.float32)
    img = specs.encode_depth(depth, (near, far))
    assert img.shape == (3, 4, 3) and img.dtype == np.uint8
    np.testing.assert_array_equal(img[0, :3, 0], [0, 255, 64])  # the fine window: linear, rounded
    assert img[0, 3, 0] == 0 and img[2, 1, 0] == 255  # clipped below and above it
    np.testing.assert_array_equal(img[2, 1:3, 1], [255, 64])  # the coarse channel over the whole view
    np.testing.assert_array_equal(img[1], 0)  # zero, NaN, inf and beyond the range: holes, every channel 0
    assert img[2, 0].tolist() == [0, 0, 0]  # a negative reading too
    np.testing.assert_array_equal(img[[0, 0, 0, 0, 2, 2, 2], [0, 1, 2, 3, 1, 2, 3], 2], 255)  # measured: valid
    with pytest.raises(ValueError, match=r"\(H, W\) metres"):
        specs.encode_depth(np.zeros((2, 2, 3)), (near, far))
    with pytest.raises(ValueError, match="near < far"):
        specs.encode_depth(np.zeros((2, 2)), (1.0, 0.5))
    with pytest.raises(ValueError, match="floating-point metres, got dtype uint16.*divide by 1000"):
        specs.encode_depth(np.full((2, 2), 900, np.uint16), (near, far))  # millimetres are not read as metres
    with pytest.raises(ValueError, match=r"valid: \['front', 'side', 'wrist'\]"):
        specs.depth_window("head")


def test_an_unknown_image_kind_is_refused_and_depth_is_saved_only_when_set():
    with pytest.raises(ValueError, match=r"unknown image_kind 'rgbd'; valid: \['rgb', 'depth'\]"):
        EnvConfig(image_kind="rgbd")
    assert "image_kind" not in EnvConfig().to_dict()  # older versions still read an rgb run's config
    cfg = EnvConfig(task="pick_and_place", image_kind="depth")
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg


def _image(seed=3, **env):
    e = robo_asym.make(EnvConfig(task="push", image_size=SIZE, **env))
    try:
        obs, _ = e.reset(seed=seed)
        obs, *_ = e.step(np.array([0.3, -0.2, 0.1, 0.0], np.float32))
        return obs["image"]
    finally:
        e.close()


@pytest.mark.parametrize(("camera", "levels"), [("front", 20), ("wrist", 4)])  # the wrist looks down at the table
def test_the_depth_image_is_the_encoded_depth_map_of_the_actors_camera(camera, levels):
    env = robo_asym.make(EnvConfig(task="push", image_size=SIZE, camera=camera, image_kind="depth",
                                   randomization="none"))
    other = mujoco.Renderer(env.model, SIZE, SIZE)
    try:
        obs, _ = env.reset(seed=1)
        other.enable_depth_rendering()
        other.update_scene(env.data, camera=CAMERAS[camera])
        depth = other.render()
        want = specs.encode_depth(depth, specs.depth_window(camera))
        np.testing.assert_array_equal(obs["image"], want)
        # the workspace is inside the fine window (many levels, not a saturated image), and measured everywhere
        assert len(np.unique(obs["image"][..., 0])) > levels and (obs["image"][..., 2] == 255).mean() > 0.9
    finally:
        other.close()
        env.close()


def test_textures_colours_and_lights_change_the_colour_image_but_not_the_depth_image():
    looks = ("texture", "colour", "lighting", "distractors")
    for kind in ("rgb", "depth"):
        plain = _image(image_kind=kind, groups=("distractors",))  # the same clutter in both: it has a shape
        dressed = _image(image_kind=kind, groups=looks)
        if kind == "rgb":
            assert np.abs(plain.astype(int) - dressed).mean() > 10
        else:
            np.testing.assert_array_equal(plain, dressed)
    # the camera's pose does change what the depth sensor measures
    moved = _image(image_kind="depth", groups=("distractors", "camera"))
    assert np.abs(plain.astype(int) - moved).mean() > 1


def test_depth_noise_is_gaussian_in_metres_and_holes_stay_holes():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 1.2, (SIZE, SIZE)).astype(np.float32)
    depth[:4] = 0.0  # holes
    noise = {"std": 4.0, "brightness": 40.0, "contrast": 1.5, "gains": np.array([1.3, 0.7, 1.1])}
    level = 0.8 / 255
    out = ImageNoise(noise, depth.shape, np.random.default_rng(1), depth_level_m=level)(depth, np.random.default_rng(2))
    np.testing.assert_array_equal(out[:4], 0.0)
    diff = (out[4:] - depth[4:]) / level
    assert abs(diff.mean()) < 0.5 and 3.0 < diff.std() < 5.0  # zero-mean, std levels: no brightness, contrast, gain


def test_the_noise_group_gives_a_depth_env_depth_noise_and_keeps_its_holes_exact():
    plain = _image(image_kind="depth", groups=())
    noisy = _image(image_kind="depth", groups=("noise",))
    np.testing.assert_array_equal(noisy[..., 2], plain[..., 2])  # nothing became a hole or stopped being one
    diff = noisy[..., 0].astype(int) - plain[..., 0]
    assert diff.std() > 0.5 and abs(diff.mean()) < 1.0  # noisy, without a brightness shift


def test_a_depth_env_renders_its_depth_image_for_recordings_too():
    env = robo_asym.make(EnvConfig(task="push", image_size=SIZE, image_kind="depth", obs_mode="state"),
                         render_mode="rgb_array")
    try:
        env.reset(seed=0)
        frame = env.render()  # no actor image exists in obs_mode state: rendered and encoded here
        assert frame.dtype == np.uint8 and frame.shape == (SIZE, SIZE, 3) and set(np.unique(frame[..., 2])) <= {0, 255}
    finally:
        env.close()


def test_colour_augmentations_are_refused_for_a_depth_camera():
    from robo_asym.config import load_preset

    cfg = load_preset("debug")
    for change in ({"random_conv": 0.5}, {"aug_rotate_deg": 5.0}, {"aug_zoom": 0.1}):
        with pytest.raises(ValueError, match=f"{next(iter(change))} would corrupt a depth camera's image"):
            dataclasses.replace(cfg, env=cfg.env.replace(image_kind="depth"),
                                agent=dataclasses.replace(cfg.agent, **change))
    dataclasses.replace(cfg, env=cfg.env.replace(image_kind="depth"))  # the random shift stays


def _depth_policy():
    """The shipped pick policy's network with a depth camera's metadata: the deploy path of a depth policy."""
    policy = robo_asym.Policy.load(ROOT / "assets/policies/pick-pixels.pt")
    env = {**policy.meta.env, "image_kind": "depth"}
    meta = dataclasses.replace(policy.meta, env=env, depth=specs.depth_encoding(env["camera"]))
    return robo_asym.Policy(policy.module, meta), policy


def test_a_depth_policy_takes_a_sensors_depth_map_in_metres_as_the_simulator_encodes_it():
    policy, colour = _depth_policy()
    s = policy.meta.image_size
    assert policy.image_kind == "depth" and colour.image_kind == "rgb"
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 1.3, (s, s)).astype(np.float32)
    depth[3, 5] = np.nan  # a hole, as a sensor gives it
    # a wide frame whose centre square is the training view at 5x: the crop and nearest resize give it back
    frame = np.zeros((5 * s, 5 * s + 100), np.float32)
    frame[:, 50:-50] = np.kron(depth, np.ones((5, 5), np.float32))
    encoded = specs.encode_depth(depth, specs.depth_window(policy.meta.env["camera"]))
    np.testing.assert_array_equal(policy.preprocess(frame), encoded)
    proprio, goal = np.r_[1.3, 0.75, 0.45, np.zeros(7)], np.array([1.3, 0.8, 0.5])
    a = policy.act(frame, proprio, goal)
    policy.reset()
    np.testing.assert_array_equal(policy.act(encoded, proprio, goal), a)  # the simulator's image: the same action
    assert np.isfinite(a).all()
    with pytest.raises(ValueError, match="reads a depth camera: give the depth map in metres"):
        policy.act(np.zeros((480, 640, 3), np.uint8), proprio, goal)
    photo = rng.integers(0, 256, (s, s, 3), dtype=np.uint8)  # a colour frame at the training size
    with pytest.raises(ValueError, match=r"must be encode_depth's .* \(a colour frame\?\)"):
        policy.act(photo, proprio, goal)
    # the encoding recorded in the file is the one used, not this version's defaults
    wide = dataclasses.replace(policy.meta, depth={**policy.meta.depth, "window": [0.3, 1.9]})
    np.testing.assert_array_equal(robo_asym.Policy(policy.module, wide).preprocess(frame),
                                  specs.encode_depth(depth, (0.3, 1.9)))
    with pytest.raises(ValueError, match="this policy reads a colour camera"):
        colour.act(frame, proprio, goal)
