"""Scripted experts keep every task solvable under randomisation (CI-sized episode counts;
the 100-episode figures are in eval/RESULTS.md)."""

import numpy as np
import pytest

import robo_asym
from robo_asym.experts import scripted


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


def test_unknown_expert():
    with pytest.raises(ValueError, match="valid"):
        scripted("stack")
