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
