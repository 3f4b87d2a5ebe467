"""A perception read-out that finds things in the image and places them with the camera's geometry.

The usual read-out regresses the block's world position from the CNN's features, so a camera that sits or points
elsewhere than in training moves its answer with it. :class:`KeypointReadout` instead finds where the block and
the gripper are *in the image*, one score map each on the conv stack's last map (a 1x1 convolution), as the
softmax-weighted mean of the cells' centres in image pixels (a spatial softmax, Levine et al. 2016, supervised here
with the true pixels). A CNN finds a thing where it is, whatever the camera did. Geometry then places it:

    block  = where the block's pixel meets the table (its resting height) through the nominal camera
    seen   = where the gripper's pixel meets the plane of the gripper's known height, the same way
    block += (gripper - seen) in x and y

The nominal camera is the scene's without randomisation: what a robot's calibration says (robo_asym.geometry has
the conventions). A camera that is not where its calibration says misplaces the block and the gripper by nearly the
same amount where they are close, and the gripper's position is known from the proprioception, so the correction
takes that amount away. It assumes the block rests on the table: push, not a lifted block.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

from robo_asym.geometry import CameraGeometry
from robo_asym.networks.encoders import conv_cell_centres

#: How far in front of the camera (metres along its optical axis: the ray's length per unit of depth is not 1) a
#: placed point may lie: farther than any point of the table. A ray that points above the horizon meets the table
#: nowhere; the clamp keeps its answer finite.
MAX_RAY_M = 3.0


class KeypointReadout(nn.Module):
    """Conv maps ``(N, C, h, w)`` of an image ``size`` px square (conv ``strides``) -> the block's and the
    gripper's pixels (:meth:`pixels`), and with the gripper's world position the block's (:meth:`forward`)."""

    KEYPOINTS = ("block", "gripper")

    def __init__(self, channels: int, size: int, strides: Sequence[int], camera: CameraGeometry,
                 rest_z: float) -> None:
        super().__init__()
        if camera.size != size:
            raise ValueError(f"the nominal camera renders {camera.size} px images and the read-out reads {size} px")
        self.size = int(size)
        self.head = nn.Conv2d(channels, len(self.KEYPOINTS), kernel_size=1)
        c = conv_cell_centres(size, strides)
        v, u = torch.meshgrid(c, c, indexing="ij")
        self.register_buffer("cells", torch.stack([u.flatten(), v.flatten()], dim=1), persistent=False)
        self.reach = (float(c.min()), float(c.max()))  # where a keypoint can be predicted, in pixels
        # the calibration travels with the weights
        self.register_buffer("cam_position", torch.as_tensor(camera.position, dtype=torch.float32).clone())
        self.register_buffer("cam_rotation", torch.as_tensor(camera.rotation, dtype=torch.float32).clone())
        self.register_buffer("cam_focal", torch.tensor(float(camera.focal_px)))
        self.register_buffer("rest_z", torch.tensor(float(rest_z)))

    def pixels(self, maps: Tensor) -> Tensor:
        """``(N, C, h, w)`` -> ``(N, 4)``: u, v of the block, then of the gripper, in pixels."""
        scores = self.head(maps).flatten(2)  # (N, 2, cells)
        return (torch.softmax(scores, dim=-1) @ self.cells).flatten(1)

    def cast(self, uv: Tensor, z: Tensor) -> Tensor:
        """Pixels ``(N, 2)`` -> where their rays through the nominal camera meet the planes at heights ``z`` (N,)."""
        half = self.size / 2
        ray_cam = torch.stack([(uv[:, 0] - half) / self.cam_focal, -(uv[:, 1] - half) / self.cam_focal,
                               -torch.ones_like(uv[:, 0])], dim=-1)
        ray = ray_cam @ self.cam_rotation.T
        # a ray that never meets the plane below the camera (level or upwards) stops MAX_RAY_M away
        t = ((z - self.cam_position[2]) / ray[:, 2].clamp(max=-1e-6)).clamp(0.0, MAX_RAY_M)
        return self.cam_position + t[:, None] * ray

    def place(self, uv: Tensor, gripper: Tensor, correct: bool = True) -> Tensor:
        """The block's world position ``(N, 3)`` from pixels ``(N, 4)`` and the gripper's world position ``(N, 3)``
        (module docstring; ``correct=False`` leaves out the gripper's correction)."""
        block = self.cast(uv[:, :2], self.rest_z + torch.zeros_like(uv[:, 0]))  # a traced batch size stays free
        if not correct:
            return block
        seen = self.cast(uv[:, 2:], gripper[:, 2])
        shift = torch.cat([gripper[:, :2] - seen[:, :2], torch.zeros_like(gripper[:, 2:])], dim=1)
        return block + shift

    def forward(self, maps: Tensor, gripper: Tensor) -> Tensor:
        """Conv maps ``(N, C, h, w)`` and the gripper's world position ``(N, 3)`` -> the block's ``(N, 3)``."""
        return self.place(self.pixels(maps), gripper)
