"""Odometry errors of the emulated P3-AT in the realistic world: wheel-scale error, heading drift and noise.

Pure (no bus, no asyncio). :class:`OdometryErrors` integrates the robot's true motion
increments into the pose its encoders would report (hand-written: a dead-reckoning error
model, no library needed):

    theta_r += d_theta + drift * dt + N(0, heading_noise^2 dt)
    x_r     += (1 + scale_error) d_s cos(theta_r),  y_r likewise with sin

``d_s`` is the true distance along the heading and ``d_theta`` the true rotation over the
step. Defaults: a 2 % scale error (tyre wear, load), 0.05 deg/s heading drift (3 deg a
minute), 0.02 rad/sqrt(s) heading noise (wheel slip). The emulator's SIPs report this pose
(``PioneerEmulator.odometry``); ``SimTruth`` keeps the true pose.
"""
from __future__ import annotations

import math

import numpy as np

from shared.geometry import wrap_angle


class OdometryErrors:
    """The reported pose of a robot whose true pose is fed in at every step. Deterministic given ``seed``."""

    def __init__(self, x_m: float = 0.0, y_m: float = 0.0, theta_rad: float = 0.0, *, scale_error: float = 0.02,
                 heading_drift_rad_s: float = math.radians(0.05), heading_noise_rad_sqrt_s: float = 0.02, seed: int = 0):
        self.scale_error = scale_error
        self.heading_drift_rad_s = heading_drift_rad_s
        self.heading_noise_rad_sqrt_s = heading_noise_rad_sqrt_s
        self.rng = np.random.default_rng(seed + 104729)
        self._true = (x_m, y_m, theta_rad)
        self.pose = (x_m, y_m, theta_rad)

    def update(self, x_m: float, y_m: float, theta_rad: float, dt_s: float) -> tuple[float, float, float]:
        """Advance by the true motion from the last pose to this one over ``dt_s``; the reported pose."""
        x0, y0, th0 = self._true
        self._true = (x_m, y_m, theta_rad)
        if not dt_s > 0:
            return self.pose
        d_theta = wrap_angle(theta_rad - th0)
        d_s = (x_m - x0) * math.cos(th0 + 0.5 * d_theta) + (y_m - y0) * math.sin(th0 + 0.5 * d_theta)
        xr, yr, thr = self.pose
        noise = self.heading_noise_rad_sqrt_s * math.sqrt(dt_s) * float(self.rng.standard_normal())
        th_new = thr + d_theta + self.heading_drift_rad_s * dt_s + noise
        mid = 0.5 * (thr + th_new)
        step = (1.0 + self.scale_error) * d_s
        self.pose = (xr + step * math.cos(mid), yr + step * math.sin(mid), wrap_angle(th_new))
        return self.pose

    def reported(self) -> tuple[float, float, float]:
        return self.pose
