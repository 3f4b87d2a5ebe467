"""eval/percept_noise.py's error model: what the table's rows mean (bias per episode, noise per step)."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest


def _module():
    spec = importlib.util.spec_from_file_location("percept_noise",
                                                  Path(__file__).parents[2] / "eval" / "percept_noise.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


class _Recorder:
    """Stands in for an agent's policy: keeps the percepts it is shown."""

    def __init__(self):
        self.seen = []

    def reset(self, batch_size):
        pass

    def act(self, obs, first):
        self.seen.append(obs["percept"].copy())
        return np.zeros((1, 4), dtype=np.float32)


def _errors(bias_cm, noise_cm, seed, episodes=3, steps=4):
    """The ``(episodes, steps, 3)`` errors the wrapped policy saw, for a block at a fixed position."""
    inner = _Recorder()
    policy = _module().PerceptError(inner, bias_cm, noise_cm, np.random.default_rng(seed))
    block = np.array([[1.3, 0.75, 0.425]], dtype=np.float32)
    for _ in range(episodes):
        policy.reset(1)
        for t in range(steps):
            policy.act({"percept": block.copy(), "proprio": np.zeros((1, 2))}, np.array([t == 0]))
    return (np.stack(inner.seen)[:, 0] - block[0]).reshape(episodes, steps, 3)


def test_bias_is_a_fixed_offset_in_the_table_plane_per_episode():
    err = _errors(3.0, 0.0, seed=0)
    assert np.allclose(err, err[:, :1], atol=1e-6)  # constant within an episode
    assert np.allclose(np.linalg.norm(err[..., :2], axis=-1), 0.03, atol=1e-5)  # 3 cm, in x-y
    assert np.allclose(err[..., 2], 0.0, atol=1e-6)  # the table's height is not perturbed
    assert not np.allclose(err[0, 0], err[1, 0], atol=1e-4)  # a new direction each episode


def test_noise_is_fresh_each_step_with_the_given_sigma():
    err = _errors(0.0, 2.0, seed=1, episodes=50, steps=40).reshape(-1, 3)
    assert not np.allclose(err[0], err[1])
    assert np.std(err, axis=0) == pytest.approx([0.02] * 3, rel=0.1)
    assert np.abs(err.mean(axis=0)).max() < 0.002


def test_zero_error_passes_the_percept_through_and_a_seed_repeats():
    assert np.abs(_errors(0.0, 0.0, seed=0)).max() < 1e-6
    assert np.array_equal(_errors(2.0, 1.0, seed=7), _errors(2.0, 1.0, seed=7))
