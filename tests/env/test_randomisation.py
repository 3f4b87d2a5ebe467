"""Domain randomisation: each change really shows in pixels or dynamics, and restores exactly."""

import json
import re

import mujoco
import numpy as np
import pytest

import robo_asym
from robo_asym.randomisation import (
    GROUPS,
    SPLITS_FILE,
    DomainSample,
    Names,
    RandomisationGroup,
    Range,
    available_splits,
    differing_groups,
    get_group,
    get_split,
    register_group,
    register_split,
    swap_groups,
    sweep_factors,
    unregister_group,
    unregister_split,
)
from robo_asym.randomisation.groups.dynamics import DynamicsParams
from robo_asym.scenes import build_model

BUILTIN_GROUPS = ("texture", "colour", "lighting", "camera", "dynamics", "noise", "distractors")


def canonical_image(env, seed=0):
    env.reset(seed=seed)
    return env.renderer.render(env.data).copy()


def sample_with(env, **dynamics) -> DomainSample:
    """A sample that sets only the dynamics group's params (the others stay canonical)."""
    strengths = {g: 0.0 for g in GROUPS}
    return DomainSample(split="test", strengths=strengths, params={"dynamics": DynamicsParams(**dynamics)})


def test_splits_are_data_and_heldout_lies_beyond_train():
    """(tests/env/test_splits.py checks every shipped split's role in detail.)"""
    names = available_splits()
    assert {"none", "train", "val", "heldout", "heldout-photo"} <= set(names)
    train, held = get_split("train").groups, get_split("heldout").groups
    assert not set(train["texture"]["families"]) & set(held["texture"]["families"])
    assert train["texture"]["hues"] == [[0.0, 1.0]]  # hues may overlap: train covers the whole circle
    for group, param in [("camera", "position"), ("camera", "rotation_deg"), ("camera", "fovy_deg"),
                         ("lighting", "position"), ("lighting", "direction_deg")]:
        assert held[group][param][0] >= train[group][param][1], (group, param)
    assert get_split("none").groups == {}


def test_user_defined_split():
    spec = {"groups": {"camera": {"position": [0.1, 0.1], "rotation_deg": [0, 0], "fovy_deg": [0, 0]}}}
    register_split("my_camera_only", spec)
    try:
        env = robo_asym.make("reach", randomization="my_camera_only", obs_mode="state")
        _, info = env.reset(seed=0)
        assert info["domain"]["camera/offset_m"] == pytest.approx(0.1)
        assert "texture/table/family" not in info["domain"]
    finally:  # the registry is global: a leftover split changes later tests' help and error texts
        unregister_split("my_camera_only")


def test_swap_groups_takes_exactly_the_named_group_from_the_donor():
    assert differing_groups("train", "heldout") == ["texture", "lighting", "camera", "dynamics", "distractors"]
    assert differing_groups("train", "heldout-photo") == ["texture", "distractors"]  # photos on both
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
    textures = env.modder.groups["texture"]
    t = textures.texture_ids["table"]
    sl = textures.slices[t]
    env.model.tex_data[sl] = 0  # written, but not uploaded to the GL context
    np.testing.assert_array_equal(env.renderer.render(env.data), base)
    env.renderer.upload_texture(t)
    changed = env.renderer.render(env.data)
    assert np.abs(changed.astype(int) - base).mean() > 5
    textures.dirty.add(t)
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
    cam = env.modder.groups["camera"].camera_id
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


def _free_block_acceleration(env, force=10.0, torque=0.1) -> tuple[float, float]:
    """The block's linear x and angular z acceleration under a known force and torque, lifted clear of
    everything (as tests/integration/test_mujoco_guard.py does): ``force / mass`` and ``torque / I_zz``."""
    m, d, b = env.model, env.data, env.modder.groups["dynamics"].object_body
    dof, qpos = m.body_dofadr[b], m.jnt_qposadr[m.body_jntadr[b]]
    d.qpos[qpos + 2] += 0.3
    d.qvel[dof:dof + 6] = 0.0
    d.xfrc_applied[b] = [force, 0.0, 0.0, 0.0, 0.0, torque]
    try:
        mujoco.mj_forward(m, d)
        touching = {m.geom_bodyid[c.geom1] for c in d.contact[:d.ncon]} | {m.geom_bodyid[c.geom2]
                                                                            for c in d.contact[:d.ncon]}
        assert b not in touching, "the lifted block still touches something"
        return float(d.qacc[dof]), float(d.qacc[dof + 5])
    finally:
        d.xfrc_applied[b] = 0.0


def test_mass_change_changes_dynamics():
    """A 20x mass sample reaches the physics: the free block accelerates 20x less under the same force and
    turns 20x less under the same torque (mass and inertia both scaled). The block is a "simple" body whose
    mass matrix MuJoCo precomputes, so this fails both if the mass is not written and if ``mj_setConst`` is
    skipped after writing it (exact, on MuJoCo 3.11 and 4.x alike; the pushed-block path it replaces moved
    only 4 mm more on 4.1)."""
    env = robo_asym.make("push", randomization="none", obs_mode="state")
    b = env.modder.groups["dynamics"].object_body
    env.reset(seed=0)
    base_mass, base_inertia = float(env.model.body_mass[b]), env.model.body_inertia[b].copy()
    linear, angular = _free_block_acceleration(env)
    assert linear == pytest.approx(10.0 / base_mass, rel=1e-6)
    assert angular == pytest.approx(0.1 / base_inertia[2], rel=1e-6)
    heavy = sample_with(env, object_mass_scale=20.0)
    env.modder.sample = lambda *a, **k: heavy  # force this sample on the next reset
    env.reset(seed=0)
    assert env.model.body_mass[b] == pytest.approx(base_mass * 20)
    np.testing.assert_allclose(env.model.body_inertia[b], base_inertia * 20)
    heavy_linear, heavy_angular = _free_block_acceleration(env)
    assert heavy_linear == pytest.approx(linear / 20, rel=1e-6)
    assert heavy_angular == pytest.approx(angular / 20, rel=1e-6)


def test_friction_change_changes_dynamics():
    env = robo_asym.make("push", randomization="none", obs_mode="state")
    normal = _push_block(env)
    env.modder.sample = lambda *a, **k: sample_with(env, friction_scale=0.1)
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


# ---------------------------------------------------------------------- the group registry
def _shipped_splits():
    raw = json.loads(SPLITS_FILE.read_text())
    return {name: spec for name, spec in raw.items() if not name.startswith("_")}


@pytest.mark.parametrize("group", BUILTIN_GROUPS)
def test_every_group_validates_its_shipped_split_entries(group):
    assert tuple(GROUPS) == BUILTIN_GROUPS  # stream order: new groups only ever go at the end
    cls = get_group(group)
    shipped = {name: spec["groups"][group] for name, spec in _shipped_splits().items() if group in spec["groups"]}
    assert {"train", "heldout"} <= set(shipped)
    optional = set(getattr(cls, "optional", ()))  # parameters an entry may leave out (texture: photos, ...)
    for split, entry in shipped.items():
        assert set(cls.params) - optional <= set(entry) <= set(cls.params), split
        assert cls.validate(entry, split) == entry  # lossless: numbers stay numbers, lists stay lists
        assert get_split(split).groups[group] == entry
        broken = {**entry, next(iter(entry)): "not a value"}
        with pytest.raises(ValueError, match=re.escape(f"{group}.{next(iter(entry))}")):
            cls.validate(broken, split)


def test_unknown_group_or_parameter_names_the_valid_choices():
    with pytest.raises(ValueError, match=re.escape(f"unknown group 'gravity'; valid groups: {list(BUILTIN_GROUPS)}")):
        register_split("bad_group", {"groups": {"gravity": {}}})
    camera = dict(get_split("train").groups["camera"])
    with pytest.raises(ValueError, match=re.escape(
            "group 'camera': unknown parameter(s) ['zoom']; valid: ['fovy_deg', 'position', 'rotation_deg']")):
        register_split("bad_param", {"groups": {"camera": {**camera, "zoom": [0, 1]}}})
    with pytest.raises(ValueError, match=re.escape("group 'camera': missing parameter(s) ['fovy_deg']")):
        register_split("bad_missing", {"groups": {"camera": {k: v for k, v in camera.items() if k != "fovy_deg"}}})
    with pytest.raises(ValueError, match=re.escape("camera.position: need finite lo <= hi")):
        register_split("bad_range", {"groups": {"camera": {**camera, "position": [0.2, 0.1]}}})
    with pytest.raises(ValueError, match="unknown randomisation group 'gravity'; valid: \\['texture'"):
        get_group("gravity")
    assert "bad_group" not in available_splits()


def test_log_scale_is_declared_per_parameter_and_decides_the_draw():
    assert {g: get_group(g).log_scale_params() for g in BUILTIN_GROUPS} == {
        "texture": (), "colour": (), "lighting": ("diffuse", "ambient", "specular"), "camera": (),
        "dynamics": ("object_mass", "friction", "damping", "action_gain"), "noise": ("contrast", "colour"),
        "distractors": ()}
    draws = {scale: {Range(scale).draw(np.random.default_rng(i), [0.5, 0.5], 2.0) for i in range(20)}
             for scale in ("magnitude", "signed", "log")}
    assert draws == {"magnitude": {1.0}, "signed": {1.0, -1.0}, "log": {float(np.exp(1.0)), float(np.exp(-1.0))}}


def test_sweep_factors_come_from_the_groups():
    assert sweep_factors() == {
        "camera": ("camera",),
        "lighting": ("lighting",),
        "texture": ("texture", "colour"),
        "dynamics": ("dynamics",),
        "noise": ("noise",),
        "distractors": ("distractors",),
        "strength": (),
    }


class GlowGroup(RandomisationGroup):
    """A toy group: named materials glow (``mat_emission`` += ``amount``), a field no built-in group writes."""

    name = "glow"
    sweep_factor = "glow"
    params = {"materials": Names("material"), "amount": Range(unit=True)}
    fields = ("mat_emission",)

    def sample(self, spec, strength, rng):
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_MATERIAL, n) for n in spec["materials"]]
        return {mid: (name, self.params["amount"].draw(rng, spec["amount"], strength))
                for mid, name in zip(ids, spec["materials"])}

    def apply(self, params):
        for mid, (_, amount) in params.items():
            self.model.mat_emission[mid] = self.defaults["mat_emission"][mid] + amount

    def summary(self, params):
        return {f"glow/{name}/amount": amount for name, amount in params.values()}


def test_a_new_group_is_one_class_and_one_registration():
    seeds = range(4)
    ref = robo_asym.make("push", randomization="train", obs_mode="state")  # built before the group exists
    want = [ref.reset(seed=s) for s in seeds]
    ref_fields = list(ref.modder.defaults)
    register_group(GlowGroup)
    try:
        assert tuple(GROUPS) == (*BUILTIN_GROUPS, "glow")
        assert sweep_factors()["glow"] == ("glow",)
        with pytest.raises(ValueError, match="taken"):
            register_group(GlowGroup)
        spec = {"groups": {**get_split("train").to_dict()["groups"],
                           "glow": {"materials": ["robot0:gripper_mat"], "amount": [0.2, 0.8]}}}
        env, twin = (robo_asym.make("push", randomization=spec, obs_mode="state") for _ in range(2))
        mid = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_MATERIAL, "robot0:gripper_mat")
        canon = env.model.mat_emission.copy()
        amounts = []
        for s, (want_obs, want_info) in zip(seeds, want):
            obs, info = env.reset(seed=s)
            dom = info["domain"]
            assert dom == twin.reset(seed=s)[1]["domain"]  # deterministic
            amount = dom["glow/robot0:gripper_mat/amount"]
            assert 0.2 <= amount <= 0.8
            assert env.model.mat_emission[mid] == pytest.approx(canon[mid] + amount)
            amounts.append(amount)
            # the other groups drew exactly what they draw without the new group, and wrote the same model
            assert {k: v for k, v in dom.items() if not k.startswith(("glow/", "strength/glow", "split"))} == {
                k: v for k, v in want_info["domain"].items() if k != "split"}
            np.testing.assert_array_equal(obs["state"], want_obs["state"])
            ref.reset(seed=s)
            for name in ref_fields:
                np.testing.assert_array_equal(getattr(env.model, name), getattr(ref.model, name), err_msg=name)
        assert len(set(amounts)) == len(amounts)
        assert "mat_emission" in env.modder.changed_fields()
        env.modder.restore()
        assert env.modder.changed_fields() == []
        np.testing.assert_array_equal(env.model.mat_emission, canon)
        off = robo_asym.make("push", randomization=spec, obs_mode="state", group_strength={"glow": 0.0})
        assert not any(k.startswith("glow/") for k in off.reset(seed=0)[1]["domain"])
        for e in (env, twin, off):
            e.close()
    finally:
        unregister_group("glow")
        ref.close()
    assert tuple(GROUPS) == BUILTIN_GROUPS
    assert "glow" not in sweep_factors()
