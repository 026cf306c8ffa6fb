"""World geometry (shared/geometry.py): camera and torso poses, the angle wrap."""
import math

import numpy as np
import pytest

from shared.geometry import CameraMount, base_point_to_odom, camera_pose, plane_in_camera, torso_pose, wrap_angle


def test_camera_pose_frames():
    T = camera_pose(2.0, 1.0, 0.0, 0.0, 0.0)
    np.testing.assert_allclose(T[:3, 3], [2.0, 1.0, 1.2])
    np.testing.assert_allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # lens along world x
    np.testing.assert_allclose(T[:3, 0], [0, -1, 0], atol=1e-12)  # image x = robot's right
    np.testing.assert_allclose(T[:3, 1], [0, 0, -1], atol=1e-12)  # image y = down
    T = camera_pose(0.0, 0.0, 0.3, 0.4, 0.0)  # pan left adds to the heading
    np.testing.assert_allclose(T[:3, 2], [math.cos(0.7), math.sin(0.7), 0], atol=1e-12)
    T = camera_pose(0.0, 0.0, 0.0, 0.0, 0.2)  # tilt up raises the lens
    assert T[2, 2] == pytest.approx(math.sin(0.2))
    mount = CameraMount(height_m=1.0, pan_forward_m=0.1, optical_forward_m=0.05)
    T = camera_pose(0.0, 0.0, math.pi / 2, 0.0, 0.0, mount)
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.15, 1.0], atol=1e-12)


def test_person_ahead_is_seen_fronto_parallel_on_the_axis():
    """A person 1.5 m straight ahead, walking away: the plane faces the camera (R = I) with its
    centre 0.1 m above the lens (torso at 1.3 m, camera at 1.2 m)."""
    R, t = plane_in_camera(camera_pose(0, 0, 0.6, 0, 0),
                                  torso_pose(1.5 * math.cos(0.6), 1.5 * math.sin(0.6), 0.6))
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(t, [0.0, -0.1, 1.5], atol=1e-12)
    # The person turning left (heading + 0.3) turns the plane's normal to the camera's left (-x).
    R, _ = plane_in_camera(camera_pose(0, 0, 0, 0, 0), torso_pose(1.5, 0, 0.3))
    assert R[0, 2] < 0 and math.atan2(R[0, 2], R[2, 2]) == pytest.approx(-0.3)


@pytest.mark.parametrize("angle,wrapped", [(0.0, 0.0), (math.pi, -math.pi), (-math.pi, -math.pi), (3 * math.pi / 2, -math.pi / 2),
                                           (-7.0, -7.0 + 2 * math.pi), (20.0, 20.0 - 6 * math.pi), (1, 1.0)])
def test_wrap_angle_maps_scalars_into_minus_pi_to_pi(angle, wrapped):
    out = wrap_angle(angle)
    assert isinstance(out, float) and out == pytest.approx(wrapped, abs=1e-12)
    assert -math.pi <= out < math.pi


def test_wrap_angle_maps_arrays_elementwise_and_keeps_their_shape():
    angles = np.array([[0.1, 4.0], [-4.0, 2 * math.pi + 0.2]])
    out = wrap_angle(angles)
    assert isinstance(out, np.ndarray) and out.shape == (2, 2)
    np.testing.assert_allclose(out, [[0.1, 4.0 - 2 * math.pi], [-4.0 + 2 * math.pi, 0.2]], atol=1e-12)
    np.testing.assert_allclose(np.sin(out), np.sin(angles), atol=1e-12)  # the same direction
    assert isinstance(wrap_angle(np.float64(4.0)), float)  # numpy scalars are floats too


def test_a_point_ahead_and_to_the_right_of_a_turned_robot_lands_where_a_hand_drawing_puts_it():
    # robot at (1, 2) facing +y: forward is +y, its right is +x
    x, y = base_point_to_odom(0.5, 2.0, 1.0, 2.0, math.pi / 2)
    assert (x, y) == pytest.approx((1.5, 4.0))
    assert base_point_to_odom(0.0, 0.0, -3.0, 7.0, 1.0) == pytest.approx((-3.0, 7.0))
