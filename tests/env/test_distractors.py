"""Distractors (table clutter) and control latency: placement, determinism, exact restore, an unchanged
canonical scene, real collisions, and a latency that applies exactly the previous action."""

import functools
import re

import mujoco
import numpy as np
import pytest

import robo_asym
import robo_asym.scenes
from robo_asym.randomisation import Range, get_group, get_split
from robo_asym.randomisation.groups.distractors import GRIPPER_RADIUS, choose_positions, keepouts
from robo_asym.scenes import DISTRACTOR_SLOTS, builder

BLOCK_HALF_DIAGONAL = 0.025 * np.sqrt(2.0)
TABLE_TOP, TABLE_X, TABLE_Y = 0.4, (1.05, 1.55), (0.4, 1.1)

CLUTTER = {
    "count": [3, 3],
    "shapes": ["box", "cylinder", "sphere"],
    "size": [0.01, 0.045],
    "families": ["solid", "checker"],
    "hues": [[0.0, 1.0]],
    "saturation": [0.2, 0.9],
    "value": [0.3, 0.95],
    "clearance": 0.02,
}
NO_DYNAMICS = {"object_mass": [0.0, 0.0], "friction": [0.0, 0.0], "damping": [0.0, 0.0], "action_gain": [0.0, 0.0]}


def clutter(**changes):
    return {"groups": {"distractors": {**CLUTTER, **changes}}}


def slot_ids(model):
    out = []
    for k in range(DISTRACTOR_SLOTS):
        name = f"distractor{k}"
        joint = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{name}:joint")
        out.append((mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name), int(model.jnt_qposadr[joint])))
    return out


def visible_distractors(env):
    """(xy, footprint radius, shape, geom size) of each slot that is on the table this episode."""
    m, d = env.model, env.data
    shapes = {int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
              int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere"}
    out = []
    for geom, adr in slot_ids(m):
        if m.geom_group[geom] == 3:  # parked
            assert m.geom_contype[geom] == m.geom_conaffinity[geom] == 0
            continue
        shape, size = shapes[int(m.geom_type[geom])], m.geom_size[geom].copy()
        radius = float(np.hypot(size[0], size[1])) if shape == "box" else float(size[0])
        out.append((d.qpos[adr : adr + 2].copy(), radius, shape, size))
    return out


# ---------------------------------------------------------------------- placement
@pytest.mark.parametrize("task", ["push", "pick_and_place", "reach"])
def test_placement_never_overlaps_block_goal_gripper_or_each_other(task):
    env = robo_asym.make(task, randomization=clutter(), obs_mode="state")
    clear = CLUTTER["clearance"]
    gripper = env.initial_gripper_xpos[:2]
    placed = 0
    for seed in range(150):
        obs, info = env.reset(seed=seed)
        assert info["domain"]["distractors/placed"] == 3
        found = visible_distractors(env)
        assert len(found) == 3
        goal = obs["desired_goal"][:2].astype(np.float64)
        block = obs["achieved_goal"][:2].astype(np.float64) if task != "reach" else None
        for i, (xy, r, _, _) in enumerate(found):
            assert TABLE_X[0] + r < xy[0] < TABLE_X[1] - r and TABLE_Y[0] + r < xy[1] < TABLE_Y[1] - r
            if block is not None:
                assert np.linalg.norm(xy - block) >= r + BLOCK_HALF_DIAGONAL + clear
            assert np.linalg.norm(xy - goal) >= r + BLOCK_HALF_DIAGONAL + clear
            assert np.linalg.norm(xy - gripper) >= r + GRIPPER_RADIUS + clear
            for xy2, r2, _, _ in found[i + 1 :]:
                assert np.linalg.norm(xy - xy2) >= r + r2 + clear
            placed += 1
        # resting on the table, touching nothing else
        for c in env.data.contact[: env.data.ncon]:
            bodies = {mujoco.mj_id2name(env.model, mujoco.mjtObj.mjOBJ_BODY, env.model.geom_bodyid[g])
                      for g in (c.geom1, c.geom2)}
            if any(b.startswith("distractor") for b in bodies):
                assert "table0" in bodies, bodies
    assert placed == 450


def test_placement_rule_keeps_off_the_block_goal_corridor():
    block, goal, gripper = np.array([1.3, 0.7]), np.array([1.3, 0.9]), np.array([1.45, 0.75])
    on_corridor = np.array([[1.3, 0.8], [1.3, 0.66], [1.31, 0.85]])
    off = np.array([[1.15, 0.8]])
    capsules = keepouts(gripper, goal, block)
    got = choose_positions([0.02, 0.02], [np.vstack([on_corridor, off]), on_corridor], capsules, 0.01)
    np.testing.assert_array_equal(got[0], off[0])
    assert got[1] is None  # no candidate clear of the corridor: the slot stays parked
    # reach: only the gripper's path to the goal is kept clear
    assert choose_positions([0.02], [on_corridor[1:2]], keepouts(gripper, goal, None), 0.01)[0] is not None


def test_count_and_shapes_are_respected_and_reported():
    env = robo_asym.make("push", randomization=clutter(count=[1, 2], shapes=["sphere"], size=[0.02, 0.025]),
                         obs_mode="state")
    counts = set()
    for seed in range(30):
        _, info = env.reset(seed=seed)
        dom = info["domain"]
        found = visible_distractors(env)
        counts.add(len(found))
        assert dom["distractors/count"] == dom["distractors/placed"] == len(found)
        shapes = [dom[f"distractors/{k}/shape"] for k in range(3)]
        assert shapes == ["sphere"] * len(found) + ["none"] * (3 - len(found))
        for k, (_, r, shape, _) in enumerate(found):
            assert shape == "sphere" and 0.02 <= r <= 0.025
            assert dom[f"distractors/{k}/size"] == pytest.approx(r)
            assert env.model.geom_group[slot_ids(env.model)[k][0]] == 0  # drawn
    assert counts == {1, 2}


def test_parked_slots_stay_still_and_out_of_sight():
    env = robo_asym.make("push", randomization=clutter(count=[1, 1]), obs_mode="state")
    env.reset(seed=0)
    parked = [adr for geom, adr in slot_ids(env.model) if env.model.geom_group[geom] == 3]
    assert len(parked) == DISTRACTOR_SLOTS - 1
    before = np.concatenate([env.data.qpos[a : a + 7] for a in parked])
    inside_table = [(TABLE_X[0] < env.data.qpos[a] < TABLE_X[1]) and env.data.qpos[a + 2] < TABLE_TOP for a in parked]
    for _ in range(20):
        env.step(np.array([0.5, -0.5, 0.0, 0.0], np.float32))
    np.testing.assert_allclose(np.concatenate([env.data.qpos[a : a + 7] for a in parked]), before, atol=1e-9)
    assert all(inside_table)


def test_strength_scales_the_count_and_zero_strength_is_the_empty_table():
    half = robo_asym.make("push", randomization=clutter(count=[2, 2]), obs_mode="state", strength=0.5)
    assert half.reset(seed=0)[1]["domain"]["distractors/count"] == 1
    off = robo_asym.make("push", randomization=clutter(), obs_mode="state", group_strength={"distractors": 0.0})
    _, info = off.reset(seed=0)
    assert not any(k.startswith("distractors/") for k in info["domain"])
    assert visible_distractors(off) == []


def test_bad_entries_name_the_valid_choices():
    group = get_group("distractors")
    with pytest.raises(ValueError, match=re.escape("distractors.count: need whole numbers in 0..3")):
        group.validate({**CLUTTER, "count": [0, 4]})
    with pytest.raises(ValueError, match=re.escape("valid: ['box', 'cylinder', 'sphere']")):
        group.validate({**CLUTTER, "shapes": ["cone"]})
    with pytest.raises(ValueError, match="half-extents must lie in"):
        group.validate({**CLUTTER, "size": [0.0, 0.03]})
    with pytest.raises(ValueError, match=re.escape("distractors.clearance")):
        group.validate({**CLUTTER, "clearance": -0.01})
    assert group.validate(CLUTTER) == CLUTTER


# ---------------------------------------------------------------------- seeds and restore
def test_same_seed_same_clutter_and_the_other_groups_draw_as_before():
    base = {k: v for k, v in get_split("train").to_dict()["groups"].items() if k != "distractors"}
    with_clutter = {"groups": {**base, "distractors": CLUTTER}}
    a, b = (robo_asym.make("push", randomization=with_clutter, obs_mode="state") for _ in range(2))
    plain = robo_asym.make("push", randomization={"groups": base}, obs_mode="state")
    positions = []
    for seed in range(4):
        (oa, ia), (_, ib), (op, ip) = a.reset(seed=seed), b.reset(seed=seed), plain.reset(seed=seed)
        assert ia["domain"] == ib["domain"]
        np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
        # the new group's stream comes last: the other groups' draws and the layout are unchanged
        assert {k: v for k, v in ia["domain"].items() if not k.startswith(("distractors/", "strength/distractors"))} \
            == {k: v for k, v in ip["domain"].items() if k != "strength/distractors"}
        np.testing.assert_array_equal(oa["desired_goal"], op["desired_goal"])
        np.testing.assert_array_equal(oa["achieved_goal"], op["achieved_goal"])
        positions.append(tuple(xy.round(6).tobytes() for xy, *_ in visible_distractors(a)))
    assert len(set(positions)) == 4


def _model_arrays(model):
    out = {}
    for name in dir(model):
        value = getattr(model, name, None)
        if not name.startswith("_") and isinstance(value, np.ndarray):
            out[name] = value.copy()
    return out


def test_restore_parks_the_slots_exactly():
    env, fresh = (robo_asym.make("push", randomization=clutter(), obs_mode="state") for _ in range(2))
    want, flags = _model_arrays(fresh.model), int(fresh.model.opt.enableflags)  # built, never reset
    env.reset(seed=3)
    assert set(env.modder.changed_fields()) >= {"geom_type", "geom_size", "body_mass", "tree_sleep_policy"}
    assert env.model.opt.enableflags != flags
    env.modder.restore()
    assert env.modder.changed_fields() == []
    got = _model_arrays(env.model)
    for name, value in want.items():
        np.testing.assert_array_equal(got[name], value, err_msg=name)
    assert int(env.model.opt.enableflags) == flags
    assert visible_distractors(env) == []


# ---------------------------------------------------------------------- the canonical scene
def _rollout(env, seed, nq, steps=15):
    """Images and the first ``nq`` qpos entries (robot and block) under fixed random actions."""
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(steps, 4)).astype(np.float32)
    images, qpos = [obs["image"]], [env.data.qpos[:nq].copy()]
    for a in actions:
        obs, *_ = env.step(a)
        images.append(obs["image"])
        qpos.append(env.data.qpos[:nq].copy())
    return np.stack(images), np.stack(qpos)


@pytest.mark.parametrize("task", ["push", "pick_and_place"])
def test_canonical_scene_is_the_scene_without_slots(task, monkeypatch):
    """Parked slots are invisible and inert: images are identical and the robot and block move as in a
    scene compiled without them (to ~1e-9: the extra free joints only change rounding in the solver)."""
    train = {k: v for k, v in get_split("train").to_dict()["groups"].items() if k != "distractors"}
    worlds = [("none", {}), ({"groups": train}, {}), (clutter(), {"group_strength": {"distractors": 0.0}})]
    for split, kw in worlds:
        with_slots = robo_asym.make(task, randomization=split, image_size=48, **kw)
        monkeypatch.setattr(robo_asym.scenes, "build_model", functools.partial(builder.build_model, distractor_slots=0))
        without = robo_asym.make(task, randomization=split, image_size=48, **kw)
        monkeypatch.undo()
        nq = without.model.nq
        assert with_slots.model.nq == nq + 7 * DISTRACTOR_SLOTS
        for seed in range(2):
            img_a, q_a = _rollout(with_slots, seed, nq)
            img_b, q_b = _rollout(without, seed, nq)
            np.testing.assert_array_equal(img_a, img_b)
            np.testing.assert_allclose(q_a, q_b, rtol=0, atol=1e-8)
        with_slots.close()
        without.close()


# ---------------------------------------------------------------------- collisions
def test_a_distractor_in_the_grippers_path_is_pushed_away():
    """The push gripper drives into a box resting (and asleep) on the table: the box moves."""
    env = robo_asym.make("push", randomization=clutter(count=[1, 1], shapes=["box"], size=[0.025, 0.025]),
                         obs_mode="state")
    env.reset(seed=0)
    m, d = env.model, env.data
    geom, adr = slot_ids(m)[0]
    start = env.initial_gripper_xpos[:2] + np.array([0.09, 0.0])
    d.qpos[adr : adr + 7] = [*start, TABLE_TOP + 0.025, 1.0, 0.0, 0.0, 0.0]
    d.qpos[env._obj_qpos : env._obj_qpos + 2] = env.initial_gripper_xpos[:2] + np.array([0.0, -0.15])  # out of the way
    mujoco.mj_forward(m, d)
    for _ in range(3):
        env.step(np.zeros(4, np.float32))
    tree = m.body_treeid[m.geom_bodyid[geom]]
    assert d.tree_asleep[tree] >= 0  # resting clutter sleeps ...
    np.testing.assert_allclose(d.qpos[adr : adr + 2], start, atol=1e-4)
    for _ in range(8):
        env.step(np.array([1.0, 0.0, 0.0, 0.0], np.float32))
    assert d.qpos[adr] - start[0] > 0.03  # ... and a push wakes and moves it


# ---------------------------------------------------------------------- latency
def test_latency_applies_the_previous_action():
    late = robo_asym.make("push", obs_mode="state",
                          randomization={"groups": {"dynamics": {**NO_DYNAMICS, "latency_prob": [1.0, 1.0]}}})
    prompt = robo_asym.make("push", obs_mode="state",
                            randomization={"groups": {"dynamics": {**NO_DYNAMICS, "latency_prob": [0.0, 0.0]}}})
    o_late, i_late = late.reset(seed=1)
    o_prompt, i_prompt = prompt.reset(seed=1)
    assert (i_late["domain"]["dynamics/latency"], i_prompt["domain"]["dynamics/latency"]) == (1.0, 0.0)
    np.testing.assert_array_equal(o_late["state"], o_prompt["state"])
    a1 = np.array([1.0, -0.5, 0.3, 0.0], np.float32)
    a2 = np.array([-0.4, 0.8, 0.0, 0.0], np.float32)
    grip0 = o_late["proprio"][:3].copy()
    o_late, *_ = late.step(a1)  # applies a zero action
    o_prompt, *_ = prompt.step(np.zeros(4, np.float32))
    np.testing.assert_array_equal(o_late["state"], o_prompt["state"])
    assert np.abs(o_late["proprio"][:3] - grip0).max() < 5e-3  # a zero action: the gripper only settles
    o_late, *_ = late.step(a2)  # applies a1
    o_prompt, *_ = prompt.step(a1)
    np.testing.assert_array_equal(o_late["state"], o_prompt["state"])
    assert o_late["proprio"][0] - grip0[0] > 0.02  # it moved as a1 commanded
    late.reset(seed=2)  # a new episode starts from a zero action again
    prompt.reset(seed=2)
    np.testing.assert_array_equal(late.step(a2)[0]["state"], prompt.step(np.zeros(4, np.float32))[0]["state"])


def test_latency_is_optional_and_drawn_after_the_other_dynamics():
    group = get_group("dynamics")
    without = dict(get_split("train").groups["dynamics"])
    without.pop("latency_prob", None)
    assert group.validate(without) == without  # left out, it stays out
    with pytest.raises(ValueError, match=re.escape("dynamics.latency_prob: must lie in [0, 1]")):
        group.validate({**without, "latency_prob": [0.5, 1.5]})
    env = robo_asym.make("push", obs_mode="state")
    dyn = env.modder.groups["dynamics"]
    for seed in range(5):
        rng = np.random.default_rng(seed)  # the existing draws, in their order, unchanged
        want = [Range("log").draw(rng, without[k], 1.0) for k in ("object_mass", "friction", "damping", "action_gain")]
        old = dyn.sample(without, 1.0, np.random.default_rng(seed))
        assert [old.object_mass_scale, old.friction_scale, old.damping_scale, old.action_gain] == want
        new = dyn.sample({**without, "latency_prob": [1.0, 1.0]}, 1.0, np.random.default_rng(seed))
        assert (old.object_mass_scale, old.friction_scale, old.damping_scale, old.action_gain) == (
            new.object_mass_scale, new.friction_scale, new.damping_scale, new.action_gain)
        assert not old.latency and new.latency
    rates = [dyn.sample({**without, "latency_prob": [0.3, 0.3]}, 1.0, np.random.default_rng(s)).latency
             for s in range(400)]
    assert 0.22 < np.mean(rates) < 0.38
