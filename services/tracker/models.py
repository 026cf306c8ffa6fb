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

Models (one class each, filterpy's names: ``x``, ``P`` the posterior, ``F`` the state
transition's Jacobian, ``Q`` the process noise, ``R`` the measurement noise, ``H`` the
measurement matrix; both measurements are linear in their own frame, z = H x)
-----------------------------------------------------------------------------------------
- ``ThesisModel`` (``thesis``, thesis_model.py): x = p = [tx, tz, phi] in the base-aligned frame,
  predicted from the two previous posteriors (eqs. 3.5.1, 3.5.2)::

      p_k|k-1 = (1 + r) p_k-1|k-1 - r p_k-2|k-2,          r = dt_k / dt_k-1
      P_k|k-1 = (1 + r)^2 P_k-1|k-1 + r^2 P_k-2|k-2 + Q_k

  i.e. F = [(1 + r) I, -r I] on the stacked [x; x_prev] with blockdiag(P, P_prev) (the
  thesis neglects the cross-covariance); H = I (eq. 3.5.3).
- :class:`CtrvModel` (``ctrv``, this project's): the person walks with constant speed and
  turn rate, x = [px, py, psi, v, omega, delta] in the odometry frame (delta: the torso's
  offset from the walking direction psi, a Gauss-Markov process; the class docstring)::

      px += v / omega (sin(psi + omega dt) - sin psi),  py += v / omega (cos psi - cos(psi + omega dt))
      psi += omega dt,  v, omega constant (white acceleration noise sigma_a, sigma_alpha)
      P <- F P F^T + Q   (F = d f / d x, Q = G diag(sigma_a^2, sigma_alpha^2) G^T)

  A measurement is converted to the odometry frame with the robot pose at capture
  (ego-motion compensation), where the model's measurement is linear: z = [px, py, psi +
  delta].

- ``ImmModel`` (``imm``, session 11; imm.py): an interacting multiple model estimator of a
  constant-velocity mode (CtrvModel's state with omega pinned at 0) and the CTRV mode, mixed
  through a Markov chain of the two (Bar-Shalom, Li & Kirubarajan, section 11.6); its ``x``,
  ``P`` are the combined estimate.

All share the update of eqs. 3.5.3-3.5.6 (:func:`correct`, filterpy's ``update``) with the
heading residual wrapped, and the interface the tracker (ekf.py) uses without knowing which
model it holds: ``measurement`` (z, R in the model's frame), ``predict`` (a non-committing
prior at dt after the posterior), ``correct``, ``coast`` (where a lost target is searched)
and ``output`` (the base-aligned estimate).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from shared.geometry import base_point_to_odom
from shared.geometry import wrap_angle as wrap  # the one angle wrap; ekf and tests use it as models.wrap


@dataclass(frozen=True)
class PoseSample:
    """One detection in the base-aligned frame at capture time ``t`` (seconds)."""

    t: float
    tx: float
    tz: float
    phi: float
    weight: float = 1.0  # w = 1 - n_i / n_t (section 3.5)
    #: False: phi was not measured (PoseMeasurement.yaw_measured): the position is fused, phi not
    phi_measured: bool = True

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
    z = np.array([*base_point_to_odom(tx, tz, xr, yr, th), wrap(th - phi)])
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


def residual(z: np.ndarray, x: np.ndarray, H: np.ndarray) -> np.ndarray:
    """y = z - H x with the heading (index 2 of both measurements) wrapped (eq. 3.5.3)."""
    y = np.asarray(z, dtype=float) - H @ x
    y[2] = wrap(y[2])
    return y


def bound_heading(x: np.ndarray, P: np.ndarray, camera_xy, max_off_rad: float) -> bool:
    """CtrvModel.bound_body_heading on (x, P), x changed in place."""
    los = math.atan2(x[1] - camera_xy[1], x[0] - camera_xy[0])
    off = float(wrap(x[2] + x[5] - los))
    if abs(off) <= max_off_rad:
        return False
    D = np.zeros(len(x))
    D[2] = D[5] = 1.0
    PD = P @ D
    x -= PD * ((off - math.copysign(max_off_rad, off)) / max(float(D @ PD), 1e-12))
    x[2] = wrap(x[2])
    return True


def correct(x: np.ndarray, P: np.ndarray, y: np.ndarray, R: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. 3.5.3-3.5.6 (filterpy's ``update``, Joseph form): S = H P H^T + R, K = P H^T S^-1,
    x + K y, (I - K H) P (I - K H)^T + K R K^T; the residual ``y`` given (already wrapped).
    The heading of the posterior is wrapped.

    Written out rather than called from filterpy: importing ``filterpy.kalman`` imports
    scipy.stats (about 1.8 s of CPU), which a restarted tracker pays before its first state,
    on a machine the other services keep busy (5-8 s wall on two cores, longer than the
    controller's stop and the robot's fault windows). tests/tracker/test_models.py checks it
    against filterpy's ``update``."""
    PHt = P @ H.T
    S = H @ PHt + R
    K = np.linalg.solve(S.T, PHt.T).T  # P H^T S^-1 (S is symmetric)
    x_post = np.asarray(x + K @ y, dtype=float).reshape(-1)
    x_post[2] = wrap(x_post[2])
    I_KH = np.eye(P.shape[0]) - K @ H
    P_post = I_KH @ P @ I_KH.T + K @ R @ K.T
    return x_post, P_post


class Output(NamedTuple):
    """A model's estimate in the base-aligned frame: pose, its covariance, target velocity."""

    pose: np.ndarray  # tx, tz, phi
    covariance: np.ndarray  # 3x3, of the pose
    vx: float = 0.0  # target ground velocity, base-aligned frame (right)
    vz: float = 0.0  # (forward)
    omega: float = 0.0  # target turn rate (rad/s, counter-clockwise)


class CtrvModel:
    """Constant turn rate and velocity of the person in the odometry frame (this project's),
    with the torso's slowly varying offset from the walking direction.

    x = [px, py, psi, v, omega, delta]: psi is the walking direction (the velocity's), delta =
    body heading - psi, the torso's offset from it. A walker faces where they go, within the
    gait's sway (thesis 3.4: about 10 deg, fast: ``torso_sway_rad``, white, on the heading
    measurement), but not always: a sidestep keeps the body's heading while the person moves
    sideways, and a curved shirt's print reads a few degrees off (measured in the realistic
    world: median -2 deg, 5 % below -11 deg). delta is a first-order Gauss-Markov process
    (stationary sigma ``torso_offset_sigma_rad``, correlation time ``torso_offset_time_s``)::

        delta <- a delta,  a = exp(-dt / tau),  Q_delta = sigma_delta^2 (1 - a^2)

    The measured heading is psi + delta (``H`` = [I 0] on (px, py) and [0 0 1 0 0 1] on the
    heading), so the walking direction comes from the position track where the two disagree
    for long, and the body heading (the output's phi, which the thesis's laws regulate) from
    the measurement. With the walking direction pinned to the body's (delta absent, session 7
    and before), a torso that faced 10 deg off the path sent a 1.5 s prediction 0.4 m astray.

    The turn rate relaxes toward zero with time constant ``turn_rate_time_s`` (tau; 0: a
    random walk, as the plain CTRV) between measurements, a first-order Gauss-Markov process
    driven by the same white turn acceleration (``sigma_yaw_accel_rad_s2``)::

        omega <- b omega,  b = exp(-dt / tau);  the heading turns by omega tau (1 - b)

    People walk straight and turn briefly: a turn rate read from a swaying torso and a noisy
    track (0.3-0.4 rad/s rms error in the realistic world, session 13) carried on at full through
    a 1.5 s crossing turned the prediction 30-50 deg past the person.

    ``F``, ``Q`` from :func:`ctrv_predict` and :func:`ctrv_process_noise` (and delta's),
    integrated in frame-sized steps (1 / ``nominal_rate_hz``) so that the linearisation holds
    over a gap; ``R`` rotated into the odometry frame with the robot pose at capture, plus the
    sway on the heading. The initial state: the measured pose, walking along the measured heading
    at ``initial_speed_m_s`` (0 for a new person; ekf.py carries a re-initialised track's speed
    over), no turn, no torso offset; the initial ``P``: the measurement's (rotated),
    ``initial_speed_sigma``, ``initial_turn_sigma`` and delta's stationary sigma.
    """

    name = "ctrv"
    uses_odometry = True
    H = np.array([[1.0, 0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0, 0], [0, 0, 1.0, 0, 0, 1.0]])

    def __init__(self, z: np.ndarray, sigma2: np.ndarray, robot: tuple[float, float, float], *,
                 nominal_rate_hz: float = 12.0, sigma_accel_m_s2: float = 1.5, sigma_yaw_accel_rad_s2: float = 0.5,
                 torso_sway_rad: float = math.radians(5.0), torso_offset_sigma_rad: float = math.radians(20.0),
                 torso_offset_time_s: float = 2.0, initial_speed_sigma_m_s: float = 1.0,
                 initial_turn_sigma_rad_s: float = 1.0, lost_turn_time_s: float = 2.0, initial_speed_m_s: float = 0.0,
                 turn_rate_time_s: float = 0.0, **_):
        self.nominal_rate_hz = nominal_rate_hz
        self.sigma_accel = sigma_accel_m_s2
        self.sigma_yaw_accel = sigma_yaw_accel_rad_s2
        self.torso_sway_rad = torso_sway_rad
        self.torso_offset_sigma = torso_offset_sigma_rad
        self.torso_offset_time = torso_offset_time_s
        self.lost_turn_time = lost_turn_time_s
        self.turn_rate_time = turn_rate_time_s
        self._prediction = None  # (dt, x, P) of the last _predicted call, with the posterior it came from
        zw, jac = base_to_odom(np.asarray(z, dtype=float), robot)
        self.x = np.array([zw[0], zw[1], zw[2], initial_speed_m_s, 0.0, 0.0])
        self.P = np.zeros((6, 6))
        self.P[:3, :3] = jac @ np.diag(sigma2) @ jac.T
        self.P[3, 3] = initial_speed_sigma_m_s**2
        self.P[4, 4] = initial_turn_sigma_rad_s**2
        self.P[5, 5] = torso_offset_sigma_rad**2

    @property
    def speed_m_s(self) -> float:
        """The walking speed of the posterior (m/s, along the walking direction psi)."""
        return float(self.x[3])

    def _decay(self, dt: float) -> float:
        return math.exp(-dt / self.torso_offset_time) if self.torso_offset_time > 0 else 0.0

    def _step(self, x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The state transition over ``dt`` (CTRV on the first five, delta decaying) and F."""
        a = self._decay(dt)
        F = np.eye(6)
        F[5, 5] = a
        if self.turn_rate_time > 0:
            # the turn rate relaxes over the step, omega(s) = omega e^(-s / tau): the heading turns
            # by omega tau (1 - b), b = e^(-dt / tau); the step is taken at the constant rate that
            # turns it as far, c omega with c = tau (1 - b) / dt, and ends at b omega
            b = math.exp(-dt / self.turn_rate_time)
            c = self.turn_rate_time * (1.0 - b) / dt
            x5, F5 = ctrv_predict(np.array([x[0], x[1], x[2], x[3], c * x[4]]), dt)
            F5[:, 4] *= c
            x5[4], F5[4, 4] = b * x[4], b
        else:
            x5, F5 = ctrv_predict(x[:5], dt)
        F[:5, :5] = F5
        return np.append(x5, a * x[5]), F

    def F(self, x: np.ndarray, dt: float) -> np.ndarray:
        return self._step(x, dt)[1]

    def Q(self, x: np.ndarray, dt: float) -> np.ndarray:
        q = np.zeros((6, 6))
        q[:5, :5] = ctrv_process_noise(x[:5], dt, self.sigma_accel, self.sigma_yaw_accel)
        q[5, 5] = self.torso_offset_sigma**2 * (1.0 - self._decay(dt) ** 2)
        return q

    def measurement(self, z: np.ndarray, R: np.ndarray, robot) -> tuple[np.ndarray, np.ndarray]:
        """Base-aligned z, R -> the odometry frame at the capture pose ``robot``."""
        zw, jac = base_to_odom(np.asarray(z, dtype=float), robot)
        R = R.copy()
        R[2, 2] += self.torso_sway_rad**2
        return zw, jac @ R @ jac.T

    def predict(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """x = f(x), P = F P F^T + Q, in ceil(dt * nominal_rate_hz) steps (at least one)."""
        x, P = self.x, self.P
        steps = max(1, int(math.ceil(dt * self.nominal_rate_hz)))
        h = dt / steps
        for _ in range(steps):
            Q = self.Q(x, h)
            x, F = self._step(x, h)
            P = F @ P @ F.T + Q
        return x, P

    def correct(self, x: np.ndarray, P: np.ndarray, y: np.ndarray, R: np.ndarray, dt: float) -> None:
        self.x, self.P = correct(x, P, y, R, self.H)

    def bound_body_heading(self, camera_xy: tuple[float, float], max_off_rad: float) -> bool:
        """A detected back faces away from the camera within the detector's range: the body
        heading psi + delta within ``max_off_rad`` of the line of sight from the camera to the
        person (odometry frame). A posterior outside it is projected onto the nearer bound
        (estimate projection, Simon & Chia 2002: x <- x - P D^T (D P D^T)^-1 (D x - d), D picking
        psi + delta; P kept); True when it was."""
        return bound_heading(self.x, self.P, camera_xy, max_off_rad)

    def coast(self, dt: float, walk_sigma_m_s: float, turn_for_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The pose a lost target is searched at ``dt`` after the posterior: the model's own
        prediction (turn rate and all) for the first ``turn_for_s``, then on at the estimated
        speed with the turn rate reached fading, omega(r) = omega e^(-r / tau), tau =
        ``lost_turn_time_s`` (a turn in progress ends; extrapolated at full rate for seconds it
        would spiral), so that the heading turns by at most omega tau more::

            psi(r) = psi + omega tau (1 - e^(-r / tau))

        integrated in 50 ms steps for the position; turn rate zero in the returned state;
        beyond ``turn_for_s`` the position variance grows by the speed's (P_vv r^2) and the
        walk's (walk_sigma r)^2, r the time past it.

        With ``turn_for_s`` the tracker's ``lost_after_s`` the pose searched at the moment of
        the loss is the one predicted until then: straight on from the last measurement
        instead (before session 9) jumped 30 deg of bearing at that moment on a circling
        person, and the search looked where the prediction had never been. Replayed over 110
        recorded realistic runs, 5-9 s into a gap: median error 5.71 m going straight on from
        the loss, 4.97 m with tau = 2 s (bearing 47 -> 35 deg); longer taus fit the sim's
        long circles better still (4.16 m at 8 s), which is the scenarios', not people's."""
        turning = min(max(turn_for_s, 0.0), dt)
        x, P = self._predicted(turning) if turning > 0 else (self.x, self.P)
        r = dt - turning
        px, py, psi, v, omega, delta = x
        tau = self.lost_turn_time
        if tau > 0 and r > 0:
            h = r / math.ceil(r / 0.05)
            # the heading at each step's middle, in closed form
            headings = psi + omega * tau * (1.0 - np.exp(-(np.arange(0.5, r / h) * h) / tau))
            px, py = px + v * h * float(np.cos(headings).sum()), py + v * h * float(np.sin(headings).sum())
            psi = psi + omega * tau * (1.0 - math.exp(-r / tau))
        else:
            px, py = px + v * math.cos(psi) * r, py + v * math.sin(psi) * r
        x = np.array([px, py, psi, v, 0.0, delta])
        P = P.copy()
        P[:2, :2] += np.eye(2) * (P[3, 3] * r**2 + (walk_sigma_m_s * r) ** 2)
        return x, P

    def _predicted(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """predict(dt), kept while the posterior stands: a lost track is searched at the same
        prediction at every publish for seconds."""
        key = (dt, self.x.tobytes(), self.P.tobytes())
        if self._prediction is None or self._prediction[0] != key:
            self._prediction = (key, *self.predict(dt))
        return self._prediction[1], self._prediction[2]

    def output(self, x: np.ndarray, P: np.ndarray, robot) -> Output:
        """The person's pose at the robot pose ``robot`` (base-aligned; phi from the body's
        heading psi + delta), and its ground velocity (along the walking direction psi)."""
        body = self.H @ x  # px, py, psi + delta
        pose, jac = odom_to_base(body, robot)
        heading_rel = x[2] - robot[2]  # walking direction in the base frame
        speed = float(x[3])
        covariance = self.H @ P @ self.H.T
        return Output(pose, jac @ covariance @ jac.T, -speed * math.sin(heading_rel), speed * math.cos(heading_rel),
                      float(x[4]))
