"""The view augmentation's claim: warping a rendered frame equals rendering from the turned, zoomed camera.

A camera turned about its optical centre, with a changed field of view, sees a homography of what it
saw; ``view_grid`` is meant to be that homography.  Rendering the same scene from the turned camera
checks its conventions (axes, signs, the roll / zoom / tilt order, the focal length) against MuJoCo.
At 192 px the bilinear resampling's own error (about 2 of 255 per pixel) is small enough that a grid
without the perspective division (an affine approximation, about 4-5) is told apart, and is.
"""

import mujoco
import numpy as np
import pytest
import torch

import robo_asym
from robo_asym.networks import TILT_FOVY_DEG, view_grid

S = np.diag([1.0, -1.0, -1.0])  # MuJoCo's camera frame (x right, y up, looking along -z) <-> x right, y down, z forward


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, rot.flatten())
    return q


def _rot(r: np.ndarray) -> np.ndarray:
    """Rotation vector -> matrix (Rodrigues), written out independently of the code under test."""
    angle = np.linalg.norm(r)
    if angle == 0:
        return np.eye(3)
    k = r / angle
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


def _render(env, cam: int, quat: np.ndarray, fovy: float) -> np.ndarray:
    env.model.cam_quat[cam], env.model.cam_fovy[cam] = quat, fovy
    mujoco.mj_forward(env.model, env.data)
    return env.renderer.render(env.data).astype(np.float64)


def _affine_tilt_grid(h: int, w: int, roll: float, zoom: float, tilt: np.ndarray, fovy: float) -> torch.Tensor:
    """The tilt without the perspective division (q -> f R(q / f, 1)_xy): the affine approximation, which the
    test must tell apart from the exact homography."""
    grid = view_grid(h, w, torch.tensor([roll]), torch.tensor([1.0 / zoom]))[0].numpy().astype(np.float64)
    half = np.array([w / 2, h / 2])
    f = (h / 2) / np.tan(np.deg2rad(fovy) / 2)
    q = grid * half
    d = np.concatenate([q / f, np.ones_like(q[..., :1])], axis=-1) @ _rot(tilt).T
    return torch.tensor(f * d[..., :2] / half, dtype=torch.float32)[None]


def _warp(image: np.ndarray, roll: float, zoom: float, tilt: np.ndarray, fovy: float,
          grid: torch.Tensor | None = None) -> tuple[np.ndarray, np.ndarray]:
    h, w = image.shape[:2]
    if grid is None:
        grid = view_grid(h, w, torch.tensor([roll]), torch.tensor([1.0 / zoom]),
                         torch.tensor(tilt, dtype=torch.float32)[None], fovy_deg=fovy)
    x = torch.tensor(image, dtype=torch.float32).permute(2, 0, 1)[None]
    y = torch.nn.functional.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False)
    inside = (grid.abs() < 0.9).all(dim=-1)[0].numpy()  # pixels that read well inside the source frame
    return y[0].permute(1, 2, 0).numpy(), inside


@pytest.mark.parametrize("tilt_deg, roll_deg, zoom", [((10.0, 0.0), 0.0, 1.0), ((5.0, -6.0), 6.0, 1.12)])
def test_the_warped_frame_matches_a_render_from_the_turned_camera(tilt_deg, roll_deg, zoom) -> None:
    env = robo_asym.make("push", obs_mode="pixels", image_size=192, randomization="none")
    try:
        env.reset(seed=0)
        cam = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_CAMERA, "front")
        quat0, fovy0 = env.model.cam_quat[cam].copy(), float(env.model.cam_fovy[cam])
        assert fovy0 == TILT_FOVY_DEG  # the front camera: the augmentation's own assumption
        original = _render(env, cam, quat0, fovy0)
        tilt = np.deg2rad(np.array([*tilt_deg, 0.0]))
        roll = np.deg2rad(roll_deg)
        # The new camera's axes in the old camera's frame: R_tilt R_roll (x right, y down, z forward).
        turn = _rot(tilt) @ _rot(np.array([0.0, 0.0, roll]))
        rot0 = np.empty(9)
        mujoco.mju_quat2Mat(rot0, quat0)
        fovy = float(np.rad2deg(2 * np.arctan(np.tan(np.deg2rad(fovy0) / 2) / zoom)))
        turned = _render(env, cam, _quat(rot0.reshape(3, 3) @ S @ turn @ S), fovy)

        warped, inside = _warp(original, roll, zoom, tilt, fovy0)
        wrong, _ = _warp(original, roll, zoom, -tilt, fovy0)  # the opposite tilt: a check that the test can see signs
        h = original.shape[0]
        affine, _ = _warp(original, roll, zoom, tilt, fovy0, _affine_tilt_grid(h, h, roll, zoom, tilt, fovy0))
        err = lambda a: float(np.abs(a - turned)[inside].mean())  # noqa: E731
        assert inside.mean() > 0.6
        assert err(warped) < 0.045 * err(original), (err(warped), err(original))
        assert err(warped) < 0.5 * err(wrong), (err(warped), err(wrong))
        assert err(affine) > 1.8 * err(warped), (err(affine), err(warped))  # the perspective division shows
    finally:
        env.close()
