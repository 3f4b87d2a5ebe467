"""Fails loudly if the Fetch model stops loading (the mujoco<3.12 pin for gymnasium-robotics 1.4.2)."""

import gymnasium as gym
import mujoco
import pytest

from robo_asym.envs import TASKS
from robo_asym.scenes import build_model


@pytest.mark.parametrize("task", sorted(TASKS))
def test_our_scene_compiles(task):
    spec = TASKS[task]
    model = build_model(has_object=spec.has_object, gripper_actuated=spec.gripper_actuated)
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot0:gripper_link") >= 0
    assert (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object0") >= 0) == spec.has_object
    assert model.nu == (2 if spec.gripper_actuated else 0)


def test_gymnasium_robotics_fetch_builds():
    """gymnasium-robotics 1.4.2 crashes here on mujoco >= 3.12 (see pyproject.toml)."""
    import gymnasium_robotics  # noqa: F401

    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchPush-v4")
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == (25,)
    env.close()
