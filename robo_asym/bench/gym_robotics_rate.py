"""Steps/s of gymnasium-robotics' Fetch env doing step + render("rgb_array").

Standalone on purpose (imports neither robo_asym nor anything that sets LP_NUM_THREADS), so
``robo-asym bench env`` can run it in a child process with the environment a user has today:
``python gym_robotics_rate.py TASK IMAGE_SIZE SECONDS SEED`` prints one number.
"""

from __future__ import annotations

import sys
import time

import numpy as np

GYM_IDS = {"reach": "FetchReach-v4", "push": "FetchPush-v4", "pick_and_place": "FetchPickAndPlace-v4"}


def gym_robotics_rate(task: str, image_size: int, seconds: float, seed: int) -> float:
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
    task, size, secs, seed = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
    print(gym_robotics_rate(task, size, secs, seed))
