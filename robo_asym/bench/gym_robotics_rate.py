"""Steps/s of gymnasium-robotics' Fetch env doing step + render("rgb_array").

Standalone on purpose (imports neither robo_asym nor anything that sets LP_NUM_THREADS), so
``robo-asym bench env`` can run it in a child process with the environment a user has today:
``python gym_robotics_rate.py TASK IMAGE_SIZE SECONDS SEED`` prints one number.

gymnasium-robotics 1.4.2, the newest release, cannot build its Fetch envs on mujoco >= 3.12 (its
joint-type assertion compares a numpy integer with a ``mjtJoint`` member, which is False from 3.12 on).
:func:`unsupported_reason` says so in one line, and both this script and
``eval/oracle_on_gym_robotics.py`` refuse with it instead of failing inside gymnasium-robotics.
The project's own env runs on newer MuJoCo; ``make setup`` keeps mujoco 3.11 so this comparison runs.
"""

from __future__ import annotations

import re
import sys
import time

import numpy as np

GYM_IDS = {"reach": "FetchReach-v4", "push": "FetchPush-v4", "pick_and_place": "FetchPickAndPlace-v4"}
#: First mujoco release on which gymnasium-robotics' Fetch envs break, and the newest gymnasium-robotics
#: release known to break there (a later release may carry the upstream fix, so it is let through).
BROKEN_FROM_MUJOCO = (3, 12)
LAST_BROKEN_GYM_ROBOTICS = (1, 4, 2)


def _version(text: str) -> tuple[int, ...]:
    """Leading release numbers of a version string: "3.11.0" -> (3, 11, 0), "1.4.2.post1" -> (1, 4, 2)."""
    match = re.match(r"\d+(?:\.\d+)*", text.strip())
    return tuple(int(p) for p in match.group(0).split(".")) if match else ()


def unsupported_reason(mujoco_version: str | None = None, gym_robotics_version: str | None = None) -> str | None:
    """One line saying why gymnasium-robotics' Fetch envs cannot run here, or None if they can.

    Reads the installed versions unless given (without importing gymnasium-robotics).
    """
    if mujoco_version is None:
        import mujoco

        mujoco_version = mujoco.__version__
    if gym_robotics_version is None:
        from importlib.metadata import version

        gym_robotics_version = version("gymnasium-robotics")
    if _version(mujoco_version) < BROKEN_FROM_MUJOCO or _version(gym_robotics_version) > LAST_BROKEN_GYM_ROBOTICS:
        return None
    return (f"gymnasium-robotics {gym_robotics_version} cannot build its Fetch envs on mujoco {mujoco_version} "
            f"(>= {'.'.join(map(str, BROKEN_FROM_MUJOCO))}: its joint-type check compares a numpy integer with "
            "mjtJoint); use mujoco < 3.12 for this comparison (`make setup` installs 3.11)")


def gym_robotics_rate(task: str, image_size: int, seconds: float, seed: int) -> float:
    reason = unsupported_reason()
    if reason is not None:
        raise RuntimeError(reason)
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(4096, 4)).astype(np.float32)
    env = gym.make(GYM_IDS[task], render_mode="rgb_array", width=image_size, height=image_size)
    env.reset(seed=seed)
    i = 0

    def step() -> None:
        nonlocal i
        _, _, term, trunc, _ = env.step(actions[i % len(actions)])
        frame = env.render()
        if frame.shape[:2] != (image_size, image_size):
            raise RuntimeError(f"gymnasium-robotics rendered {frame.shape}, expected {image_size}")
        i += 1
        if term or trunc:
            env.reset()

    step()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step()
        n += 1
    rate = n / (time.perf_counter() - t0)
    env.close()
    return rate


if __name__ == "__main__":
    why = unsupported_reason()
    if why is not None:
        sys.exit(f"gym_robotics_rate: {why}")
    task, size, secs, seed = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
    print(gym_robotics_rate(task, size, secs, seed))
