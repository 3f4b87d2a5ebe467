"""Scripted experts keep every task solvable under randomisation (CI-sized episode counts;
the 100-episode figures are in eval/RESULTS.md)."""

import numpy as np
import pytest

import robo_asym
from robo_asym.experts import scripted

#: Heldout-like clutter and dynamics: shapes and sizes train never draws, magnitudes beyond train's,
#: and every action applied one step late.
HELDOUT_CLUTTER = {
    "count": [1, 3], "shapes": ["sphere", "box", "cylinder"], "size": [0.03, 0.045],
    "families": ["gradient", "stripes"], "hues": [[0.0, 1.0]], "saturation": [0.2, 0.9], "value": [0.3, 0.95],
    "clearance": 0.02,
}
LATE_HELDOUT_DYNAMICS = {
    "object_mass": [0.4, 0.6], "friction": [0.4, 0.6], "damping": [0.3, 0.45], "action_gain": [0.1, 0.15],
    "latency_prob": [1.0, 1.0],
}


def success_rate(task, split, episodes, seed0=2000):
    env = robo_asym.make(task, randomization=split, obs_mode="state")
    expert = scripted(task)
    wins = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed0 + ep)
        expert.reset()
        for _ in range(50):
            obs, _, _, _, info = env.step(expert.act(obs))
        wins.append(info["is_success"])
    return float(np.mean(wins))


@pytest.mark.parametrize("task", ["reach", "push", "pick_and_place"])
@pytest.mark.parametrize("split", ["train", "heldout"])
def test_expert_succeeds(task, split):
    assert success_rate(task, split, episodes=15) >= 0.9


@pytest.mark.parametrize("task", ["reach", "push", "pick_and_place"])
def test_expert_succeeds_among_clutter_with_latency(task):
    split = {"groups": {"distractors": HELDOUT_CLUTTER, "dynamics": LATE_HELDOUT_DYNAMICS}}
    assert success_rate(task, split, episodes=10) >= 0.95


@pytest.mark.parametrize("latency", [0.0, 1.0])
def test_push_expert_detects_latency(latency):
    dynamics = {**LATE_HELDOUT_DYNAMICS, "latency_prob": [latency, latency]}
    env = robo_asym.make("push", randomization={"groups": {"dynamics": dynamics}}, obs_mode="state")
    expert = scripted("push")
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        expert.reset()
        for _ in range(3):
            obs, *_ = env.step(expert.act(obs))
        assert expert.latency.latency is bool(latency)


@pytest.mark.parametrize("student,latency,want", [(0.1, 0.0, None), (0.8, 0.0, False), (0.8, 1.0, True)])
def test_push_expert_judges_latency_by_the_action_that_ran(student, latency, want):
    """Under DAgger another policy drives while the expert labels. Told what ran (``executed``), the expert
    judges latency by that action: a slow student on a prompt robot is not mistaken for a late robot (a
    command below the detector's minimum leaves it undecided, None; judged by the expert's own larger
    command, the small motion would read as latency)."""
    dynamics = {**LATE_HELDOUT_DYNAMICS, "latency_prob": [latency, latency]}
    env = robo_asym.make("push", randomization={"groups": {"dynamics": dynamics}}, obs_mode="state")
    expert = scripted("push")
    ran = np.array([student, 0.0, 0.0, 0.0], dtype=np.float32)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        expert.reset()
        for _ in range(3):
            expert.act(obs)
            expert.executed(ran)
            obs, *_ = env.step(ran)
        assert expert.latency.latency is want


def test_unknown_expert():
    with pytest.raises(ValueError, match="valid"):
        scripted("stack")


def test_pick_events_and_failure_modes():
    """pick_and_place's episode events, as evaluation reads them: the expert lifts the block in its fingers for
    an in-air goal and succeeds; a policy that does nothing never lifts it; a push with the fingers open never
    lifts it in a grasp; rows classify as off the table, never lifted, dropped or
    held off target, and summarise counts them."""
    from robo_asym.envs import EnvConfig
    from robo_asym.evaluation import ExpertPolicy, evaluate
    from robo_asym.evaluation.core import pick_failure, summarise

    world = EnvConfig(task="pick_and_place", randomization="none", obs_mode="state")
    res = evaluate(ExpertPolicy("pick_and_place"), world, episodes=6, seed=0, per_episode=True)
    rows = res["per_episode"]
    assert all(r["success"] == 1.0 and pick_failure(r) is None and r["held"] == 1.0 for r in rows)
    assert any(r["goal_height_m"] > 0.05 for r in rows)
    assert all(r["max_grasped_lift_m"] > 0.03 for r in rows if r["goal_height_m"] > 0.05)
    assert res["failures"] == dict.fromkeys(("never_lifted", "dropped", "held_off_target", "off_table"), 0)
    assert res["in_air"]["episodes"] == res["in_air"]["successes"] == sum(r["goal_height_m"] >= 0.01 for r in rows)

    class Still:
        def reset(self, batch_size):
            pass

        def act(self, obs, first):
            return np.zeros((1, 4), np.float32)

    still = evaluate(Still(), world, episodes=3, seed=0)
    assert still["failures"]["never_lifted"] == 3 - still["successes"]
    pusher = ExpertPolicy("push")  # the push expert on pick: fingers open, block shoved along the table
    shoved = evaluate(pusher, world, episodes=4, seed=0, per_episode=True)["per_episode"]
    assert all(r["max_grasped_lift_m"] < 0.01 and r["held"] == 0.0 for r in shoved)
    base = {"success": 0.0, "goal_height_m": 0.1, "max_lift_m": 0.08}
    assert pick_failure({**base, "max_grasped_lift_m": 0.0, "final_lift_m": 0.0, "held": 0.0}) == "never_lifted"
    assert pick_failure({**base, "max_grasped_lift_m": 0.08, "final_lift_m": 0.0, "held": 0.0}) == "dropped"
    assert pick_failure({**base, "max_grasped_lift_m": 0.08, "final_lift_m": 0.05, "held": 1.0}) == "held_off_target"
    assert pick_failure({**base, "max_grasped_lift_m": 0.08, "final_lift_m": -0.4, "held": 0.0}) == "off_table"
    assert pick_failure({"success": 0.0, "max_lift_m": 0.0, "final_lift_m": 0.0}) is None  # push: no modes
    rows = [{**base, "max_grasped_lift_m": m, "final_lift_m": f, "held": h, "final_distance": 0.1, "return": -50.0}
            for m, f, h in ((0.0, 0.0, 0.0), (0.08, 0.0, 0.0), (0.08, 0.05, 1.0), (0.08, 0.05, 1.0))]
    assert summarise(rows, seed=0)["failures"] == {"never_lifted": 1, "dropped": 1, "held_off_target": 2,
                                                    "off_table": 0}
