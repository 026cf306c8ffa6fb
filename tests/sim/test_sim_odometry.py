"""Odometry errors of the emulated P3-AT (services/sim/odometry.py)."""
import math

import pytest

from services.sim.odometry import OdometryErrors
from shared.geometry import wrap_angle


def drive(odometry, v, w, seconds, dt=0.01):
    x = y = th = 0.0
    for _ in range(int(seconds / dt)):
        x += v * math.cos(th + 0.5 * w * dt) * dt
        y += v * math.sin(th + 0.5 * w * dt) * dt
        th = wrap_angle(th + w * dt)
        reported = odometry.update(x, y, th, dt)
    return (x, y, th), reported


def test_the_reported_distance_is_two_percent_long():
    odometry = OdometryErrors(heading_drift_rad_s=0.0, heading_noise_rad_sqrt_s=0.0)
    true, reported = drive(odometry, 1.0, 0.0, 10.0)
    assert math.hypot(reported[0], reported[1]) == pytest.approx(1.02 * math.hypot(true[0], true[1]), rel=1e-6)


def test_the_heading_drifts_and_wanders_deterministically():
    a = drive(OdometryErrors(seed=3), 0.5, 0.2, 60.0)[1]
    b = drive(OdometryErrors(seed=3), 0.5, 0.2, 60.0)[1]
    c = drive(OdometryErrors(seed=4), 0.5, 0.2, 60.0)[1]
    assert a == b and a != c
    true, drifted = drive(OdometryErrors(heading_noise_rad_sqrt_s=0.0), 0.0, 0.0, 60.0)
    assert drifted[2] - true[2] == pytest.approx(math.radians(0.05) * 60.0, rel=1e-3)  # 3 deg a minute
    true, noisy = drive(OdometryErrors(seed=1, heading_drift_rad_s=0.0), 0.0, 0.0, 60.0)
    assert 0.005 < abs(noisy[2] - true[2]) < 0.6  # a random walk of 0.02 rad/sqrt(s) over a minute (1 sigma 0.15)
