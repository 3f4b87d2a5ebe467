"""Gymnasium environments (no torch here).

:class:`EnvConfig` and the task table import no simulator; :class:`FetchEnv` (MuJoCo, the renderer and
the randomisation) is imported on first access (module ``__getattr__``) or by :func:`make`, so that the
command-line help and configs stay light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from robo_asym._lazy import lazy_exports
from robo_asym.envs.config import OBS_MODES, EnvConfig
from robo_asym.envs.tasks import TASKS, TaskSpec, get_task

if TYPE_CHECKING:
    from robo_asym.envs.fetch import FetchEnv

__all__ = ["OBS_MODES", "TASKS", "EnvConfig", "FetchEnv", "TaskSpec", "get_task", "make"]


def make(task: str | EnvConfig, *, seed: int | None = None, render_mode: str | None = None,
         **options: Any) -> FetchEnv:
    """Build a randomised Fetch env from an :class:`EnvConfig`, or from a task name and EnvConfig's
    fields as keywords (``randomization``, ``image_size``, ``camera``, ``strength``, ``group_strength``,
    ``groups``, ``flicker``, ``obs_mode``). ``seed`` seeds the env's generator (as ``reset(seed=...)``)."""
    from robo_asym.envs.fetch import FetchEnv

    return FetchEnv(task, seed=seed, render_mode=render_mode, **options)


__getattr__, __dir__ = lazy_exports(__name__, {"FetchEnv": "fetch"}, __all__)
