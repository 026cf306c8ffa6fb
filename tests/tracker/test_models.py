"""Frames and motion models of the tracker."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.tracker import models

angles = st.floats(-3.0, 3.0)


def test_camera_to_base_without_pan_is_the_identity_on_tx_tz_phi():
    assert models.camera_to_base(0.2, 0.1, 1.5, 0.3, 0.0, 0.0) == pytest.approx((0.2, 1.5, 0.3))


def test_pan_left_moves_a_centred_target_to_the_left_and_adds_to_phi():
    # camera panned 90 deg left sees the target 2 m ahead of it: it is 2 m to the robot's left
    tx, tz, phi = models.camera_to_base(0.0, 0.0, 2.0, 0.1, math.pi / 2, 0.0)
    assert tx == pytest.approx(-2.0) and tz == pytest.approx(0.0, abs=1e-12)
    # phi_base = robot heading - target heading = yaw_camera - pan
    assert phi == pytest.approx(0.1 - math.pi / 2)


def test_tilt_removes_the_vertical_part_of_the_range():
    # camera tilted up 30 deg; target on the optical axis 2 m away: 2 cos 30 forward
    tx, tz, phi = models.camera_to_base(0.0, 0.0, 2.0, 0.0, 0.0, math.radians(30))
    assert tz == pytest.approx(2 * math.cos(math.radians(30))) and tx == pytest.approx(0.0)
    assert phi == pytest.approx(0.0)


@given(st.floats(-3, 3), st.floats(0.2, 5), angles, st.floats(-10, 10), st.floats(-10, 10), angles)
def test_base_and_odometry_frames_round_trip(tx, tz, phi, xr, yr, th):
    z, jac = models.base_to_odom(np.array([tx, tz, phi]), (xr, yr, th))
    back, jac_back = models.odom_to_base(z, (xr, yr, th))
    assert back[:2] == pytest.approx([tx, tz], abs=1e-9)
    assert models.wrap(back[2] - phi) == pytest.approx(0.0, abs=1e-9)
    assert jac_back @ jac == pytest.approx(np.eye(3), abs=1e-9)


@settings(max_examples=50)
@given(st.floats(-5, 5), st.floats(-5, 5), angles, st.floats(0, 2), st.floats(-1.6, 1.6), st.floats(0.01, 0.5))
def test_ctrv_jacobian_matches_finite_differences(px, py, psi, v, om, dt):
    x = np.array([px, py, psi, v, om])
    _, F = models.ctrv_predict(x, dt)
    eps = 1e-6
    numeric = np.zeros((5, 5))
    for j in range(5):
        d = np.zeros(5)
        d[j] = eps
        a, _ = models.ctrv_predict(x + d, dt)
        b, _ = models.ctrv_predict(x - d, dt)
        diff = a - b
        diff[2] = models.wrap(diff[2])
        numeric[:, j] = diff / (2 * eps)
    assert F == pytest.approx(numeric, abs=2e-4)


def test_ctrv_prediction_drives_a_circle():
    x = np.array([0.0, 0.0, 0.0, 1.0, 1.0])  # 1 m/s, 1 rad/s: a 1 m radius circle about (0, 1)
    for _ in range(100):
        x, _ = models.ctrv_predict(x, math.pi / 100)  # half a turn
    assert x[:3] == pytest.approx([0.0, 2.0, -math.pi], abs=1e-9) or x[:3] == pytest.approx([0.0, 2.0, math.pi], abs=1e-9)


def test_thesis_extrapolation_is_eq_3_5_1_and_3_5_2():
    p1, p2 = np.array([1.0, 2.0, 0.1]), np.array([0.5, 2.5, 0.0])
    P1, P2, Q = np.eye(3) * 0.1, np.eye(3) * 0.2, np.eye(3) * 0.05
    p, P = models.thesis_extrapolate(p1, P1, p2, P2, 0.5, Q)
    assert p == pytest.approx(1.5 * p1 - 0.5 * p2)
    assert P == pytest.approx(1.5**2 * P1 + 0.5**2 * P2 + Q)
    # an angle crossing +-pi extrapolates the short way round
    p, _ = models.thesis_extrapolate(np.array([0, 1, 3.1]), P1, np.array([0, 1, -3.1]), P2, 1.0, Q)
    assert models.wrap(p[2] - (3.1 - (2 * math.pi - 6.2))) == pytest.approx(0.0, abs=1e-9)  # 3.183 -> 3.1 -> 3.017
