"""robo_asym.geometry: the actor camera's pinhole model (project, back_project)."""

import numpy as np
import pytest

from robo_asym.geometry import CameraGeometry, back_project, project


def _camera(fovy=45.0, size=84):
    # looking down at 45 degrees along +x from 1 m behind and 1 m above the origin (columns: right, up, back)
    s = np.sqrt(0.5)
    rot = np.array([[0.0, s, -s], [-1.0, 0.0, 0.0], [0.0, s, s]])
    return CameraGeometry(np.array([-1.0, 0.0, 1.0]), rot, fovy, size)


def test_the_optical_axis_lands_on_the_image_centre_and_a_point_to_the_right_lands_right():
    cam = _camera()
    np.testing.assert_allclose(project(np.zeros(3), cam), [42.0, 42.0], atol=1e-9)
    right = project(np.array([0.0, -0.1, 0.0]), cam)  # -y is the camera's right here
    assert right[0] > 42 and abs(right[1] - 42) < 1e-9
    farther = project(np.array([0.2, 0.0, 0.0]), cam)  # farther along the table appears higher in the image
    assert farther[1] < 42
    # f = 42 / tan(22.5 deg): a point at 45 degrees off the axis would sit f px from the centre
    assert cam.focal_px == pytest.approx(42 / np.tan(np.deg2rad(22.5)))


def test_back_project_inverts_project_on_the_points_plane():
    cam = _camera(fovy=50.0, size=96)
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.uniform(-0.3, 0.3, (50, 2)), rng.uniform(0.0, 0.2, (50, 1))], axis=1)
    back = back_project(project(points, cam), points[:, 2], cam)
    np.testing.assert_allclose(back, points, atol=1e-9)
    # on the wrong plane it lands elsewhere along the same ray
    lower = back_project(project(points, cam), points[:, 2] - 0.05, cam)
    assert np.linalg.norm(lower - points, axis=1).min() > 0.01
    np.testing.assert_allclose(project(lower, cam), project(points, cam), atol=1e-9)
    d = CameraGeometry.from_dict(cam.to_dict())
    np.testing.assert_array_equal(d.rotation, cam.rotation)
    np.testing.assert_array_equal(d.position, cam.position)


def test_impossible_geometry_is_refused_with_the_reason():
    cam = _camera()
    with pytest.raises(ValueError, match="behind the camera"):
        project(np.array([-2.0, 0.0, 2.0]), cam)
    with pytest.raises(ValueError, match="does not meet the plane"):
        back_project(np.array([42.0, 0.0]), 1.5, cam)  # a ray upwards never meets a plane above the camera
    with pytest.raises(ValueError, match="fovy_deg"):
        CameraGeometry(np.zeros(3), np.eye(3), 0.0, 84)
    with pytest.raises(ValueError, match="position"):
        CameraGeometry(np.zeros(2), np.eye(3), 45.0, 84)


def test_the_keypoint_read_out_places_the_block_and_the_gripper_corrects_a_miscalibrated_camera():
    import torch

    from robo_asym.networks.keypoints import KeypointReadout

    rng = np.random.default_rng(0)
    nominal = _camera()
    a = np.deg2rad(3.0)
    turn = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    true = CameraGeometry(nominal.position + [0.02, 0.03, 0.0], turn @ nominal.rotation, 47.0, 84)
    block = np.concatenate([rng.uniform(-0.15, 0.15, (40, 2)), np.zeros((40, 1))], axis=1)
    gripper = block + np.concatenate([rng.uniform(-0.03, 0.03, (40, 2)), np.full((40, 1), 0.02)], axis=1)
    g = torch.as_tensor(gripper, dtype=torch.float32)

    def placed(readout_camera, seen_by, correct=True):
        readout = KeypointReadout(4, 84, (2, 2, 1, 1), readout_camera, 0.0)
        uv = np.concatenate([project(block, seen_by), project(gripper, seen_by)], axis=1)
        return readout.place(torch.as_tensor(uv, dtype=torch.float32), g, correct=correct).numpy()

    np.testing.assert_allclose(placed(true, true), block, atol=1e-4)  # the exact camera: exact
    np.testing.assert_allclose(placed(nominal, nominal, correct=False), block, atol=1e-4)
    plain = np.linalg.norm(placed(nominal, true, correct=False) - block, axis=1).mean()
    fixed = np.linalg.norm(placed(nominal, true) - block, axis=1).mean()
    assert plain > 0.02 and fixed < 0.2 * plain, (plain, fixed)
    # a ray above the horizon meets the table nowhere: the answer stays finite
    readout = KeypointReadout(4, 84, (2, 2, 1, 1), nominal, 0.0)
    far = readout.place(torch.tensor([[42.0, -500.0, 42.0, 42.0]]), torch.zeros(1, 3))
    assert torch.isfinite(far).all()
    with pytest.raises(ValueError, match="84 px"):
        KeypointReadout(4, 64, (2, 2, 1, 1), nominal, 0.0)


def test_the_geometry_imports_numpy_only():
    """The env, the learner and an exported policy all use it: it may import nothing of the simulator or torch."""
    import ast
    import pathlib

    import robo_asym.geometry as geometry

    tree = ast.parse(pathlib.Path(geometry.__file__).read_text())
    names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert names <= {"__future__", "dataclasses", "typing", "numpy"}, names
