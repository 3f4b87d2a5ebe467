"""Domain randomisation: each change really shows in pixels or dynamics, and restores exactly."""

import json

import mujoco
import numpy as np
import pytest

import robo_asym
from robo_asym.randomisation import (
    GROUPS,
    DomainSample,
    available_splits,
    differing_groups,
    get_split,
    register_split,
    swap_groups,
)
from robo_asym.scenes import build_model


def canonical_image(env, seed=0):
    env.reset(seed=seed)
    return env.renderer.render(env.data).copy()


def sample_with(env, **fields) -> DomainSample:
    s = DomainSample(split="test", strengths={g: 0.0 for g in GROUPS})
    for k, v in fields.items():
        setattr(s, k, v)
    return s


def test_splits_are_data_and_heldout_is_disjoint_from_train():
    names = available_splits()
    assert {"none", "train", "heldout"} <= set(names)
    train, held = get_split("train").groups, get_split("heldout").groups
    assert not set(train["texture"]["families"]) & set(held["texture"]["families"])
    for lo, hi in held["texture"]["hues"]:
        for tlo, thi in train["texture"]["hues"]:
            assert hi <= tlo or lo >= thi  # hue intervals do not overlap
    assert held["camera"]["position"][0] >= train["camera"]["position"][1]
    assert held["camera"]["rotation_deg"][0] >= train["camera"]["rotation_deg"][1]
    assert held["lighting"]["position"][0] >= train["lighting"]["position"][1]
    assert get_split("none").groups == {}


def test_user_defined_split():
    spec = {"groups": {"camera": {"position": [0.1, 0.1], "rotation_deg": [0, 0], "fovy_deg": [0, 0]}}}
    register_split("my_camera_only", spec)
    env = robo_asym.make("reach", randomization="my_camera_only", obs_mode="state")
    _, info = env.reset(seed=0)
    assert info["domain"]["camera/offset_m"] == pytest.approx(0.1)
    assert "texture/table/family" not in info["domain"]


def test_swap_groups_takes_exactly_the_named_group_from_the_donor():
    assert differing_groups("train", "heldout") == ["texture", "colour", "lighting", "camera"]
    assert differing_groups("train", "train") == []
    mixed = swap_groups("train", "heldout", ["camera"])
    train, held = get_split("train").groups, get_split("heldout").groups
    assert mixed.groups["camera"] == held["camera"]
    assert {g: p for g, p in mixed.groups.items() if g != "camera"} == {g: p for g, p in train.items() if g != "camera"}
    assert "texture" not in swap_groups("train", "none", ["texture"]).groups  # a group the donor leaves alone
    with pytest.raises(ValueError, match="valid: \\['texture'"):
        swap_groups("train", "heldout", ["gravity"])
    # What the env samples under it: heldout's camera offsets, and for the same seed exactly the values
    # the train split gives every other group (each group draws from its own stream), so attribution
    # rows are paired.
    env, ref = (robo_asym.make("push", randomization=r, obs_mode="state") for r in (mixed, "train"))
    lo, hi = held["camera"]["position"]
    for seed in range(5):
        dom, want = env.reset(seed=seed)[1]["domain"], ref.reset(seed=seed)[1]["domain"]
        assert lo - 1e-9 <= dom["camera/offset_m"] <= hi + 1e-9
        assert {k: v for k, v in dom.items() if not k.startswith(("camera/", "split"))} == {
            k: v for k, v in want.items() if not k.startswith(("camera/", "split"))}
    env.close()
    ref.close()


def test_restore_is_exact_after_many_resets():
    env = robo_asym.make("push", randomization="heldout", obs_mode="state", strength=2.0)
    for seed in range(300):
        env.reset(seed=seed)
    assert env.modder.changed_fields()  # something is randomised now
    env.modder.restore()
    assert env.modder.changed_fields() == []
    fresh = build_model(has_object=True, gripper_actuated=False)
    for name in ("tex_data", "mat_rgba", "light_pos", "light_dir", "light_diffuse", "cam_pos", "cam_quat",
                 "cam_fovy", "body_mass", "body_inertia", "geom_friction", "dof_damping", "body_subtreemass",
                 "dof_invweight0"):
        np.testing.assert_array_equal(getattr(env.model, name), getattr(fresh, name), err_msg=name)


def test_strength_zero_is_canonical():
    env = robo_asym.make("push", randomization="train", strength=0.0, image_size=48)
    ref = robo_asym.make("push", randomization="none", image_size=48)
    a, _ = env.reset(seed=5)
    b, _ = ref.reset(seed=5)
    np.testing.assert_array_equal(a["image"], b["image"])
    np.testing.assert_array_equal(a["state"], b["state"])
    env.close()
    ref.close()


def test_strength_scales_ranges():
    offs = {}
    for s in (0.5, 2.0):
        env = robo_asym.make("reach", randomization="train", obs_mode="state", strength=s)
        offs[s] = np.mean([env.reset(seed=i)[1]["domain"]["camera/offset_m"] for i in range(50)])
    assert offs[2.0] == pytest.approx(4 * offs[0.5], rel=0.01)  # same draws, 4x the scale


@pytest.mark.render
def test_texture_change_needs_upload_and_shows_in_pixels():
    env = robo_asym.make("push", randomization="none", image_size=64)
    base = canonical_image(env)
    t = env.modder.texture_ids["table"]
    sl = env.modder._tex_slices[t]
    env.model.tex_data[sl] = 0  # written, but not uploaded to the GL context
    np.testing.assert_array_equal(env.renderer.render(env.data), base)
    env.renderer.upload_texture(t)
    changed = env.renderer.render(env.data)
    assert np.abs(changed.astype(int) - base).mean() > 5
    env.modder._dirty_textures.add(t)
    env.modder.restore()  # restore uploads the canonical pixels again
    np.testing.assert_array_equal(env.renderer.render(env.data), base)
    env.close()


@pytest.mark.render
@pytest.mark.parametrize("group", ["texture", "colour", "lighting", "camera", "noise"])
def test_each_visual_group_changes_pixels(group):
    env = robo_asym.make("push", randomization="train", groups=[group], image_size=64)
    ref = robo_asym.make("push", randomization="none", image_size=64)
    a, _ = env.reset(seed=1)
    b, _ = ref.reset(seed=1)
    assert np.abs(a["image"].astype(int) - b["image"]).mean() > 1.0, group
    np.testing.assert_array_equal(a["state"], b["state"])  # visual groups leave the physics alone
    env.close()
    ref.close()


@pytest.mark.render
def test_camera_move_needs_forward():
    env = robo_asym.make("push", randomization="none", image_size=64)
    base = canonical_image(env)
    cam = env.modder.camera_id
    env.model.cam_pos[cam] += np.array([0.0, 0.1, 0.0])
    stale = env.renderer.render(env.data)
    np.testing.assert_array_equal(stale, base)  # FACTS: the old pose is drawn until mj_forward
    mujoco.mj_forward(env.model, env.data)
    assert np.abs(env.renderer.render(env.data).astype(int) - base).mean() > 1.0
    env.close()


def _push_block(env, seed=0, steps=20):
    """Object trajectory under the scripted push expert."""
    from robo_asym.experts import scripted

    expert = scripted("push")
    obs, _ = env.reset(seed=seed)
    traj = []
    for _ in range(steps):
        obs, *_ = env.step(expert.act(obs))
        traj.append(obs["achieved_goal"])
    return np.stack(traj)


def test_mass_change_changes_dynamics():
    env = robo_asym.make("push", randomization="none", obs_mode="state")
    normal = _push_block(env)
    assert np.linalg.norm(normal[-1] - normal[0]) > 0.02  # the expert did move the block
    b = env.modder.object_body
    base_mass, base_inertia = env.model.body_mass[b], env.model.body_inertia[b].copy()
    heavy = sample_with(env, body_mass={b: (base_mass * 20, base_inertia * 20)})
    env.modder.sample = lambda *a, **k: heavy  # force this sample on the next reset
    moved_heavy = _push_block(env)
    assert env.model.body_mass[b] == pytest.approx(base_mass * 20)
    assert np.abs(moved_heavy - normal).max() > 0.005


def test_friction_change_changes_dynamics():
    env = robo_asym.make("push", randomization="none", obs_mode="state")
    normal = _push_block(env)
    env.modder.sample = lambda *a, **k: sample_with(env, geom_friction_scale=0.1)
    moved = _push_block(env)
    g = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, "table0")
    assert env.model.geom_friction[g, 0] == pytest.approx(0.1)
    assert np.abs(moved - normal).max() > 0.005


def test_action_gain_scales_motion():
    env = robo_asym.make("reach", randomization="none", obs_mode="state")
    env.reset(seed=0)
    p0 = env.data.site_xpos[env._grip_site].copy()
    env.step(np.array([1, 0, 0, 0], dtype=np.float32))
    d1 = env.data.site_xpos[env._grip_site][0] - p0[0]
    env.modder.sample = lambda *a, **k: sample_with(env, action_gain=0.5)
    env.reset(seed=0)
    env.step(np.array([1, 0, 0, 0], dtype=np.float32))
    d2 = env.data.site_xpos[env._grip_site][0] - p0[0]
    assert d2 < 0.75 * d1


def test_domain_info_is_json_serialisable():
    env = robo_asym.make("pick_and_place", randomization="heldout", obs_mode="state")
    _, info = env.reset(seed=0)
    json.dumps(info["domain"])
    assert info["domain"]["split"] == "heldout"
