"""Camera group: move, turn and zoom the actor's camera.

``cam_fovy`` takes effect at the next render; a moved camera needs ``mj_forward`` (the env's reset
does it) or the old pose is drawn.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from robo_asym.randomisation.group import Binding, RandomisationGroup, axis_angle_quat, random_unit
from robo_asym.randomisation.params import Range

#: The field of view a sample may reach (degrees).
MIN_FOVY, MAX_FOVY = 1.0, 179.0


@dataclass
class CameraParams:
    values: dict[str, np.ndarray]  # cam_* field -> the camera's row
    offset_m: float
    rotation_deg: float
    fovy_delta_deg: float


class CameraGroup(RandomisationGroup):
    """An offset in a random direction, a rotation about a random axis and a signed field-of-view change."""

    name = "camera"
    sweep_factor = "camera"
    params = {"position": Range(), "rotation_deg": Range(), "fovy_deg": Range("signed")}
    fields = ("cam_pos", "cam_quat", "cam_fovy")

    def __init__(self, model: mujoco.MjModel, binding: Binding) -> None:
        super().__init__(model, binding)
        self.camera_id = binding.camera_id

    def sample(self, spec: Mapping[str, Any], strength: float, rng: np.random.Generator) -> CameraParams:
        d, c = self.defaults, self.camera_id
        offset = random_unit(rng) * self.params["position"].draw(rng, spec["position"], strength)
        angle = np.deg2rad(self.params["rotation_deg"].draw(rng, spec["rotation_deg"], strength))
        qoff = axis_angle_quat(random_unit(rng), angle)
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, qoff, d["cam_quat"][c])
        dfov = self.params["fovy_deg"].draw(rng, spec["fovy_deg"], strength)
        # clamped: a narrow camera_fovy with a large sweep level would otherwise reach 0 or below
        fovy = np.clip(d["cam_fovy"][c] + dfov, MIN_FOVY, MAX_FOVY)
        values = {"cam_pos": d["cam_pos"][c] + offset, "cam_quat": quat, "cam_fovy": np.array(fovy)}
        return CameraParams(
            values=values,
            offset_m=float(np.linalg.norm(offset)),
            rotation_deg=float(np.rad2deg(angle)),
            fovy_delta_deg=float(fovy - d["cam_fovy"][c]),
        )

    def apply(self, params: CameraParams) -> None:
        for name, value in params.values.items():
            getattr(self.model, name)[self.camera_id] = value

    def summary(self, params: CameraParams) -> dict[str, float | str]:
        return {
            "camera/offset_m": params.offset_m,
            "camera/rotation_deg": params.rotation_deg,
            "camera/fovy_delta_deg": params.fovy_delta_deg,
        }
