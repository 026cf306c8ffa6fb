"""Motion models and frames of the target tracker (thesis section 3.5, appendix D.1).

Frames
------
- *Camera optical frame at capture* (REP-103, z forward, x right, y down): the
  PoseMeasurement's tx, ty, tz (template origin) and yaw (eq. 3.3.12, positive when the
  target faces to the right of the optical axis), with the PTU at frame_pan/frame_tilt.
- *Base-aligned camera frame* (the tracker state's frame): the camera frame with the PTU
  pan and tilt removed, i.e. a level camera on the pan axis looking along the robot's
  forward axis, at the robot pose of the state's time. ``tz`` is forward (base +x), ``tx``
  to the right (base -y), ``phi`` = robot heading - target heading (the yaw such a camera
  would measure). The PTU's offset from the base origin is neglected (the thesis's plant,
  eq. 3.6.3, does the same).
- *Odometry frame*: the platform's dead-reckoned world frame (x, y, theta), in which the
  constant-turn-rate model lives so that the robot's own motion is removed.

Models
------
- :class:`ThesisModel` (``thesis``): p = [tx, tz, phi] in the base-aligned frame,
  predicted from the two previous estimates (eqs. 3.5.1, 3.5.2)::

      p_k|k-1 = (1 + r) p_k-1|k-1 - r p_k-2|k-2,          r = dt_k / dt_k-1
      P_k|k-1 = (1 + r)^2 P_k-1|k-1 + r^2 P_k-2|k-2 + Q_k

- :class:`CtrvModel` (``ctrv``, this project's): the person walks with constant speed and
  turn rate, x = [px, py, psi, v, omega] in the odometry frame::

      px += v / omega (sin(psi + omega dt) - sin psi),  py += v / omega (cos psi - cos(psi + omega dt))
      psi += omega dt,  v, omega constant (white acceleration noise sigma_a, sigma_alpha)

  A measurement is converted to the odometry frame with the robot pose at capture
  (ego-motion compensation), where the model's measurement is linear: z = [px, py, psi].
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shared.geometry import wrap_angle as wrap  # the one angle wrap; ekf and tests use it as models.wrap


@dataclass(frozen=True)
class PoseSample:
    """One detection in the base-aligned frame at capture time ``t`` (seconds)."""

    t: float
    tx: float
    tz: float
    phi: float
    weight: float = 1.0  # w = 1 - n_i / n_t (section 3.5)

    def vector(self) -> np.ndarray:
        return np.array([self.tx, self.tz, self.phi], dtype=float)

    def is_finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.t, self.tx, self.tz, self.phi, self.weight))


def camera_to_base(tx: float, ty: float, tz: float, yaw: float, pan: float, tilt: float) -> tuple[float, float, float]:
    """Camera-frame pose at capture -> base-aligned (tx, tz, phi), removing pan and tilt.

    A camera-frame vector c maps to the base frame (x fwd, y left, z up) as
    ``b = Rz(pan) Ry(-tilt) M0 c`` with M0 = [[0,0,1],[-1,0,0],[0,-1,0]] (optical frame at
    zero pan/tilt). The target's facing direction in the camera frame is
    (sin yaw, 0, cos yaw) (eq. 3.3.12); its heading in the base frame is atan2(b_y, b_x).
    """
    m0 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    cp, sp, ct, st = math.cos(pan), math.sin(pan), math.cos(tilt), math.sin(tilt)
    rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[ct, 0.0, -st], [0.0, 1.0, 0.0], [st, 0.0, ct]])  # Ry(-tilt): tilt up looks up
    rot = rz @ ry @ m0
    position = rot @ np.array([tx, ty, tz])
    facing = rot @ np.array([math.sin(yaw), 0.0, math.cos(yaw)])
    heading = math.atan2(facing[1], facing[0])
    return float(-position[1]), float(position[0]), wrap(-heading)


def base_to_odom(sample_xyz: np.ndarray, robot: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Base-aligned (tx, tz, phi) -> odometry-frame (px, py, psi), and its Jacobian."""
    tx, tz, phi = sample_xyz
    xr, yr, th = robot
    c, s = math.cos(th), math.sin(th)
    z = np.array([xr + tz * c + tx * s, yr + tz * s - tx * c, wrap(th - phi)])
    jac = np.array([[s, c, 0.0], [-c, s, 0.0], [0.0, 0.0, -1.0]])
    return z, jac


def odom_to_base(pxpy_psi: np.ndarray, robot: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Odometry-frame (px, py, psi) -> base-aligned (tx, tz, phi) at robot pose, and its Jacobian."""
    px, py, psi = pxpy_psi
    xr, yr, th = robot
    c, s = math.cos(th), math.sin(th)
    dx, dy = px - xr, py - yr
    out = np.array([dx * s - dy * c, dx * c + dy * s, wrap(th - psi)])
    jac = np.array([[s, -c, 0.0], [c, s, 0.0], [0.0, 0.0, -1.0]])
    return out, jac


def ctrv_predict(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """CTRV state transition over ``dt`` and its Jacobian F (series form near omega = 0)."""
    px, py, psi, v, om = x
    s0, c0 = math.sin(psi), math.cos(psi)
    s1, c1 = math.sin(psi + om * dt), math.cos(psi + om * dt)
    if abs(om) > 1e-4:
        a = (s1 - s0) / om
        b = (c0 - c1) / om
        # d/d omega of a and b
        da = (c1 * dt) / om - (s1 - s0) / om**2
        db = (s1 * dt) / om - (c0 - c1) / om**2
    else:  # second-order series of the above in omega
        a = c0 * dt - s0 * om * dt**2 / 2
        b = s0 * dt + c0 * om * dt**2 / 2
        da = -s0 * dt**2 / 2
        db = c0 * dt**2 / 2
    new = np.array([px + v * a, py + v * b, wrap(psi + om * dt), v, om])
    f = np.eye(5)
    # d(px)/d(psi) = v (c1 - c0) / om = -v b ... exact: d a / d psi = (c1 - c0)/om = -b
    f[0, 2], f[0, 3], f[0, 4] = -v * b, a, v * da
    f[1, 2], f[1, 3], f[1, 4] = v * a, b, v * db
    f[2, 4] = dt
    return new, f


def ctrv_process_noise(x: np.ndarray, dt: float, sigma_accel: float, sigma_yaw_accel: float) -> np.ndarray:
    """Q = G diag(sigma_a^2, sigma_alpha^2) G^T for white acceleration and turn-rate noise."""
    psi = x[2]
    g = np.array(
        [
            [0.5 * dt**2 * math.cos(psi), 0.0],
            [0.5 * dt**2 * math.sin(psi), 0.0],
            [0.0, 0.5 * dt**2],
            [dt, 0.0],
            [0.0, dt],
        ]
    )
    return g @ np.diag([sigma_accel**2, sigma_yaw_accel**2]) @ g.T


def thesis_extrapolate(p1: np.ndarray, P1: np.ndarray, p2: np.ndarray, P2: np.ndarray, ratio: float, Q: np.ndarray):
    """Eqs. 3.5.1 and 3.5.2: extrapolate from the two previous estimates (1: k-1, 2: k-2)."""
    step = np.array(p1, dtype=float) - np.array(p2, dtype=float)
    step[2] = wrap(step[2])  # phi is an angle: extrapolate along the short way round
    p = np.array(p1, dtype=float) + ratio * step
    p[2] = wrap(p[2])
    P = (1 + ratio) ** 2 * P1 + ratio**2 * P2 + Q
    return p, P
