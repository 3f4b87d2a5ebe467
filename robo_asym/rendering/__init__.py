"""Off-screen rendering: GL backend choice (:mod:`.backend`, imported before mujoco) and the
per-env renderer (:mod:`.renderer`). This package's ``__init__`` must not import mujoco."""

from robo_asym.rendering.backend import configure_gl, gl_backend

__all__ = ["configure_gl", "gl_backend"]
