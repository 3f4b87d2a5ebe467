"""Choose MuJoCo's off-screen GL backend before ``mujoco`` is imported.

MuJoCo reads ``MUJOCO_GL`` once, at import time. :func:`configure_gl` runs when ``robo_asym``
is imported: if the user set ``MUJOCO_GL`` it is left alone; otherwise the first backend whose
library is found is chosen, EGL first (headless, and GPU-accelerated on a GPU machine, where
``MUJOCO_EGL_DEVICE_ID`` picks the device), then OSMesa. It also sets ``LP_NUM_THREADS=0``
unless set: Mesa's llvmpipe then renders on the calling thread, which at 84x84 is ~1.5x faster
than its thread pool (measured on 2-core llvmpipe). This module must not import mujoco.
"""

from __future__ import annotations

import ctypes.util
import os
import sys

#: Backends tried, in order, with the shared library that must be loadable.
_CANDIDATES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("egl", ("EGL",)),
    ("osmesa", ("OSMesa",)),
)
_tried: list[str] = []
_imported_too_late = False


def _library_found(names: tuple[str, ...]) -> bool:
    return any(ctypes.util.find_library(n) for n in names)


def configure_gl() -> str | None:
    """Pick ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) if the user has not. Returns the choice."""
    os.environ.setdefault("LP_NUM_THREADS", "0")
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    if "mujoco" in sys.modules:
        # Too late to influence mujoco's choice; the renderer's error says so.
        global _imported_too_late
        _imported_too_late = True
        return None
    _tried.clear()
    for name, libs in _CANDIDATES:
        _tried.append(name)
        if _library_found(libs):
            os.environ["MUJOCO_GL"] = name
            os.environ.setdefault("PYOPENGL_PLATFORM", name)
            return name
    return None


def gl_backend() -> str:
    """The backend MuJoCo was (or will be) loaded with, or ``"none"``."""
    return os.environ.get("MUJOCO_GL", "none")


def render_setup_error(cause: BaseException) -> RuntimeError:
    """The one clear error for 'no off-screen GL context could be created'."""
    if _imported_too_late:
        tried = "nothing: mujoco was imported before robo_asym with MUJOCO_GL unset, so it chose GLFW"
    else:
        tried = ", ".join(_tried) if _tried else f"MUJOCO_GL={gl_backend()} (set by the user)"
    return RuntimeError(
        f"Could not create an off-screen OpenGL context for MuJoCo (tried: {tried}; "
        f"error: {cause!r}). Fixes: install Mesa's EGL (`apt-get install libegl1 libgl1-mesa-dri`) "
        "or OSMesa (`apt-get install libosmesa6`) and set MUJOCO_GL=egl or MUJOCO_GL=osmesa before "
        "importing robo_asym; on a GPU machine set MUJOCO_EGL_DEVICE_ID to the GPU index. "
        "Or use obs_mode='state' or 'percept', which need no rendering."
    )
