"""One lazily created off-screen renderer per environment.

Built on ``mujoco.Renderer``. Notes that silently go wrong otherwise:
- ``vis.quality.offsamples`` and ``shadowsize`` are read when the GL context is created; the
  scene sets both to 0 (MSAA off: ~9 ms -> ~3 ms per 84x84 frame).
- Texture pixels edited in ``model.tex_data`` reach the image only after
  ``mjr_uploadTexture`` on this renderer's context: :meth:`upload_texture`. The upload goes to
  whichever GL context is current, so it makes this renderer's context current first: several
  envs in one process (a training env and its in-run evaluation env) each have their own.
- Camera and light poses must be propagated by ``mj_forward`` before :meth:`render`; the env
  does that after applying a domain sample.
"""

from __future__ import annotations

import atexit
import weakref

import mujoco
import numpy as np

from robo_asym.rendering.backend import render_setup_error

#: User-facing camera names -> MJCF camera names.
CAMERAS: dict[str, str] = {
    "front": "front",
    "side": "side",
    "wrist": "gripper_camera_rgb",
}


_LIVE: weakref.WeakSet[OffscreenRenderer] = weakref.WeakSet()
_exit_hook_registered = False


def _close_all() -> None:
    for r in list(_LIVE):
        r.close()


def _register_exit_hook() -> None:
    # EGL prints errors if contexts outlive mujoco's own atexit eglTerminate, which is registered
    # when the first context is made; atexit runs last-in-first-out, so register after it.
    global _exit_hook_registered
    if not _exit_hook_registered:
        atexit.register(_close_all)
        _exit_hook_registered = True


class OffscreenRenderer:
    """Renders one camera of one model into uint8 (H, W, 3) colour arrays, or with ``depth=True`` into
    float32 (H, W) depth maps in metres (distance from the camera's image plane). Not thread-safe."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, camera: str, *, depth: bool = False) -> None:
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r}; valid: {sorted(CAMERAS)}")
        self.model = model
        self.height = height
        self.width = width
        self.camera_name = CAMERAS[camera]
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, self.camera_name)
        if self.camera_id < 0:
            raise ValueError(f"camera {self.camera_name!r} is not in the model")
        self.depth = bool(depth)
        self._renderer: mujoco.Renderer | None = None
        _LIVE.add(self)

    def _ensure(self) -> mujoco.Renderer:
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            except Exception as exc:  # noqa: BLE001 - re-raised with the fix
                raise render_setup_error(exc) from exc
            if self.depth:
                self._renderer.enable_depth_rendering()
            _register_exit_hook()
        return self._renderer

    @property
    def started(self) -> bool:
        """Whether the GL context exists yet (it is created on first use)."""
        return self._renderer is not None

    def upload_texture(self, texture_id: int) -> None:
        """Push ``model.tex_data`` of one texture to the GPU context (no-op before the context exists:
        creating the context uploads every texture)."""
        if self._renderer is None:
            return
        self._renderer._gl_context.make_current()  # noqa: SLF001 - else it lands in another env's context
        mujoco.mjr_uploadTexture(self.model, self._renderer._mjr_context, texture_id)  # noqa: SLF001

    def render(self, data: mujoco.MjData, out: np.ndarray | None = None) -> np.ndarray:
        r = self._ensure()
        r.update_scene(data, camera=self.camera_id)
        return r.render(out=out)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
