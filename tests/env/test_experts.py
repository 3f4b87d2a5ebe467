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
