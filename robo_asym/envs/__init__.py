"""Gymnasium environments (no torch here)."""

from robo_asym.envs.fetch import FetchEnv, validate_options
from robo_asym.envs.tasks import TASKS, TaskSpec, get_task

__all__ = ["TASKS", "FetchEnv", "TaskSpec", "get_task", "make", "validate_options"]


def make(
    task: str,
    *,
    randomization="train",
    image_size: int = 84,
    obs_mode: str = "pixels",
    seed: int | None = None,
    flicker: float = 0.0,
    **overrides,
) -> FetchEnv:
    """Build a randomised Fetch env. ``overrides``: camera, strength, groups, group_strength, render_mode."""
    valid = {"camera", "strength", "groups", "group_strength", "render_mode"}
    unknown = set(overrides) - valid
    if unknown:
        raise ValueError(f"unknown option(s) {sorted(unknown)}; valid: {sorted(valid)}")
    return FetchEnv(
        task,
        randomization=randomization,
        image_size=image_size,
        obs_mode=obs_mode,
        seed=seed,
        flicker=flicker,
        **overrides,
    )
