"""robo_asym: sim-to-real asymmetric training for image-based manipulation.

Importing the package picks MuJoCo's off-screen GL backend (``MUJOCO_GL``) unless you set it,
so import robo_asym before mujoco.
"""

from robo_asym.rendering.backend import configure_gl

configure_gl()

__version__ = "0.1.0"



def make(task, **kwargs):
    """Build a randomised Fetch env from an EnvConfig or a task name: see :func:`robo_asym.envs.make`
    (imported lazily, so that the deploy layer can import ``robo_asym.deploy`` without MuJoCo)."""
    from robo_asym.envs import make as _make

    return _make(task, **kwargs)


_ENV_IDS = {"robo_asym/Reach-v0": "reach", "robo_asym/Push-v0": "push", "robo_asym/PeekPush-v0": "peek_push",
           "robo_asym/PickAndPlace-v0": "pick_and_place"}


def _register() -> None:
    import gymnasium

    for env_id, task in _ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="robo_asym.envs.fetch:FetchEnv", kwargs={"task": task})


_register()


def __getattr__(name: str):
    if name == "Policy":  # lazy: the deploy layer imports torch
        from robo_asym.deploy import Policy

        return Policy
    raise AttributeError(f"module 'robo_asym' has no attribute {name!r}")


__all__ = ["make", "__version__", "Policy"]
