import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import robo_asym  # noqa: E402,F401  (picks the GL backend before anything imports mujoco)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def no_env(monkeypatch):
    """A distillation that builds an environment (or any code calling robo_asym.make) fails the test: for the
    tests that check bad input is refused before any env work."""
    from robo_asym.distill import dagger

    def refuse(*args, **kwargs):
        raise AssertionError("an environment was built before the input was checked")

    for owner, name in ((dagger, "EnvPool"), (dagger, "ModulePerceptPool"), (robo_asym, "make")):
        monkeypatch.setattr(owner, name, refuse)
