"""Pinhole geometry of the actor's camera, in MuJoCo's conventions (numpy only: the env, the probe and an
exported policy can all use it).

A MuJoCo camera at world position ``c`` with rotation ``R`` (its columns are the camera's x axis, pointing
right in the image, its y axis, pointing up, and its z axis, pointing backwards: the camera looks along -z)
and vertical field of view ``fovy`` renders a square ``S x S`` image in which a world point ``p`` appears at

    q = R^T (p - c),   f = (S / 2) / tan(fovy / 2),
    u = S / 2 + f q_x / (-q_z),   v = S / 2 - f q_y / (-q_z)

in continuous pixel coordinates: ``u`` to the right and ``v`` down from the image's top-left corner, so the
pixel ``image[i, j]`` covers ``j <= u < j + 1`` and ``i <= v < i + 1``. :func:`back_project` inverts it for
a point known to lie on the horizontal plane at height ``z`` (a block resting on the table).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CameraGeometry:
    """Where a camera is and what it sees: ``position`` (3,) and ``rotation`` (3, 3) in the world (columns:
    right, up, backwards), vertical field of view ``fovy_deg`` and the square image's side ``size`` (pixels)."""

    position: np.ndarray
    rotation: np.ndarray
    fovy_deg: float
    size: int

    def __post_init__(self) -> None:
        pos, rot = np.asarray(self.position, np.float64), np.asarray(self.rotation, np.float64)
        if pos.shape != (3,) or rot.shape != (3, 3) or not (np.isfinite(pos).all() and np.isfinite(rot).all()):
            raise ValueError(f"a camera needs a finite position (3,) and rotation (3, 3), got {pos.shape} and "
                             f"{rot.shape}")
        if not 0 < float(self.fovy_deg) < 180 or int(self.size) < 1:
            raise ValueError(f"a camera needs 0 < fovy_deg < 180 and size >= 1, got {self.fovy_deg} and "
                             f"{self.size}")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "rotation", rot)

    @property
    def focal_px(self) -> float:
        """The focal length in pixels: ``(size / 2) / tan(fovy / 2)``."""
        return 0.5 * self.size / np.tan(np.deg2rad(self.fovy_deg) / 2)

    def to_dict(self) -> dict[str, Any]:
        return {"position": self.position.tolist(), "rotation": self.rotation.tolist(),
                "fovy_deg": float(self.fovy_deg), "size": int(self.size)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CameraGeometry:
        return cls(np.asarray(d["position"]), np.asarray(d["rotation"]), float(d["fovy_deg"]), int(d["size"]))


def project(points: np.ndarray, camera: CameraGeometry) -> np.ndarray:
    """World points ``(..., 3)`` -> their pixel coordinates ``(..., 2)`` (u right, v down; module docstring).
    A point behind the camera is a ValueError: it appears nowhere in the image."""
    q = (np.asarray(points, np.float64) - camera.position) @ camera.rotation
    if (q[..., 2] >= 0).any():
        raise ValueError("a point lies behind the camera (or in its plane): it has no pixel")
    f, half = camera.focal_px, camera.size / 2
    return np.stack([half + f * q[..., 0] / -q[..., 2], half - f * q[..., 1] / -q[..., 2]], axis=-1)


def back_project(uv: np.ndarray, z: np.ndarray | float, camera: CameraGeometry) -> np.ndarray:
    """Pixel coordinates ``(..., 2)`` -> the world points ``(..., 3)`` on the horizontal plane at height ``z``
    (a scalar or one per point) that the camera sees there. A ray that never meets the plane in front of the
    camera (parallel to it, or meeting it behind) is a ValueError."""
    uv = np.asarray(uv, np.float64)
    f, half = camera.focal_px, camera.size / 2
    ray_cam = np.stack([(uv[..., 0] - half) / f, -(uv[..., 1] - half) / f, -np.ones(uv.shape[:-1])], axis=-1)
    ray = ray_cam @ camera.rotation.T  # (..., 3) in the world
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (np.asarray(z, np.float64) - camera.position[2]) / ray[..., 2]
    if not (np.isfinite(t) & (t > 0)).all():
        raise ValueError("a pixel's ray does not meet the plane in front of the camera")
    return camera.position + t[..., None] * ray
