"""Gymnasium environments (no torch here)."""

from __future__ import annotations

from typing import Any

from robo_asym.envs.config import OBS_MODES, EnvConfig
from robo_asym.envs.fetch import FetchEnv
from robo_asym.envs.tasks import TASKS, TaskSpec, get_task

__all__ = ["OBS_MODES", "TASKS", "EnvConfig", "FetchEnv", "TaskSpec", "get_task", "make"]


def make(task: str | EnvConfig, *, seed: int | None = None, render_mode: str | None = None,
         **options: Any) -> FetchEnv:
    """Build a randomised Fetch env from an :class:`EnvConfig`, or from a task name and EnvConfig's
    fields as keywords (``randomization``, ``image_size``, ``camera``, ``strength``, ``group_strength``,
    ``groups``, ``flicker``, ``obs_mode``). ``seed`` seeds the env's generator (as ``reset(seed=...)``)."""
    return FetchEnv(task, seed=seed, render_mode=render_mode, **options)
