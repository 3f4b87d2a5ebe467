import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import robo_asym  # noqa: E402,F401  (picks the GL backend before anything imports mujoco)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
