"""The target tracker: the thesis's filter (section 3.5) or a constant-turn-rate EKF, on filterpy.

Both models share the measurement handling of section 3.5:

- measurement noise ``R_k = w * diag(sigma^2)``, sigma = one third of the typical pose
  variation in straight-line walking (``typical_variation``), w = 1 - n_i / n_t the
  inlier weight of the PoseMeasurement (floored at ``min_weight`` so that a perfect
  consensus does not make R singular);
- prediction noise ``Q_k = diag(sigma^2) / 2`` per frame interval (half the measurement
  uncertainty without the weighting), for the thesis model;
- update (eqs. 3.5.3-3.5.6, D.1.3-D.1.6): y = z - h(x), S = H P H^T + R,
  K = P H^T S^-1, x += K y, P = (I - K H) P  (filterpy ``KalmanFilter.update`` /
  ``ExtendedKalmanFilter.update``; the predictions are this module's, see models.py).

Robustness (hand-written, filterpy has none of it):

- a Mahalanobis gate: a measurement with y^T S^-1 y above the chi-square quantile
  ``gate_probability`` (3 dof) is rejected; after ``max_gated`` consecutive rejections the
  filter re-initialises on the measurement (the target really moved, or the filter drifted);
- non-finite samples, samples behind the camera or beyond ``max_range_m``, samples older than the last fused one (time going backwards) and
  samples with a capture time in the future beyond ``max_future_s`` are refused and counted;
- a gap longer than ``lost_after_s`` makes the state ``lost``; the next measurement
  re-initialises the filter (no extrapolation across a huge gap);
- predictions are never committed: :meth:`Tracker.estimate` extrapolates from the last
  posterior to any time up to ``lost_after_s`` without touching it.
"""
from __future__ import annotations

import math
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter, KalmanFilter
from scipy.stats import chi2

from services.tracker import models
from services.tracker.models import PoseSample, wrap

MODELS = ("thesis", "ctrv")


@dataclass(frozen=True)
class TrackerConfig:
    """The [tracker] config section."""

    model: str = "ctrv"
    #: typical pose variation in straight-line walking: tx (m), tz (m), phi (rad); sigma = variation / 3
    typical_variation_tx_m: float = 0.3
    typical_variation_tz_m: float = 0.3
    typical_variation_phi_rad: float = math.radians(20.0)
    min_weight: float = 0.05
    nominal_rate_hz: float = 12.0  # Q_k is per frame interval at this rate
    lost_after_s: float = 1.0
    gate_probability: float = 0.999
    max_gated: int = 3
    max_future_s: float = 0.5
    max_range_m: float = 20.0  # a detection farther than this is not a person we can follow
    max_ratio: float = 4.0  # thesis extrapolation: largest dt_k / dt_k-1 used
    # ctrv
    sigma_accel_m_s2: float = 1.5
    sigma_yaw_accel_rad_s2: float = 2.0
    #: the torso turns about the walking direction while walking (thesis 3.4: within about
    #: 10 deg); the ctrv model's heading is the walking direction, so this sway (1 sigma) is
    #: added to the heading measurement noise, whatever the inlier weight
    torso_sway_rad: float = math.radians(5.0)
    initial_speed_sigma_m_s: float = 1.0
    initial_turn_sigma_rad_s: float = 1.0
    publish_rate_hz: float = 20.0  # service: state rate while predicting
    #: service: no pose message at all (detected or not) for this long while running means the
    #: chain upstream is broken (perception or capture stalled or dead), not an occlusion:
    #: the state says ``blind`` and the controller commands zero at once. Perception answers
    #: every frame: 50 ms apart at the sim's 20 fps, p99 161 ms and at most 189 ms apart in a
    #: `follow sim` run on 2 loaded cores (load 4.5), so 0.3 s is no slow frame but a silence
    silent_after_s: float = 0.3

    def validate(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"model {self.model!r}: choose from {', '.join(MODELS)}")
        if self.lost_after_s <= 0 or self.nominal_rate_hz <= 0 or self.publish_rate_hz <= 0:
            raise ValueError("lost_after_s, nominal_rate_hz and publish_rate_hz must be positive")
        if not 0 < self.silent_after_s <= self.lost_after_s:
            raise ValueError(f"silent_after_s {self.silent_after_s}: expected 0 < silent_after_s <= lost_after_s")
        if not 0 < self.gate_probability < 1 or self.max_gated < 1 or not 0 < self.min_weight <= 1:
            raise ValueError("need 0 < gate_probability < 1, max_gated >= 1, 0 < min_weight <= 1")

    def sigma(self) -> np.ndarray:
        return np.array([self.typical_variation_tx_m, self.typical_variation_tz_m, self.typical_variation_phi_rad]) / 3.0


@dataclass
class Estimate:
    """The tracker's output at time ``t``, base-aligned frame (models.py)."""

    t: float
    status: str  # tracking | predicting | lost
    tx: float = 0.0
    tz: float = 0.0
    phi: float = 0.0
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    vx: float = 0.0  # target ground velocity, base-aligned frame (right)
    vz: float = 0.0  # (forward)
    omega: float = 0.0  # target turn rate (rad/s, counter-clockwise)
    since_measurement_s: float = math.inf


@dataclass
class Counters:
    fused: int = 0
    gated: int = 0
    refused: int = 0
    resets: int = 0


class _Odometry:
    """A short history of odometry poses, interpolated at capture times."""

    def __init__(self, horizon_s: float = 5.0):
        self.samples: deque[tuple[float, float, float, float, float, float]] = deque()
        self.times: deque[float] = deque()  # the samples' times, for bisection
        self.horizon_s = horizon_s

    def add(self, t: float, x: float, y: float, theta: float, v: float = 0.0, omega: float = 0.0) -> bool:
        if not all(math.isfinite(a) for a in (t, x, y, theta, v, omega)):
            return False
        if self.samples and t < self.samples[-1][0]:
            return False
        self.samples.append((t, x, y, theta, v, omega))
        self.times.append(t)
        while self.times[0] < t - self.horizon_s:
            self.samples.popleft()
            self.times.popleft()
        return True

    def pose(self, t: float) -> tuple[float, float, float]:
        """Robot pose at ``t``: interpolated inside the history, extrapolated (<= 0.5 s) after it."""
        if not self.samples:
            return (0.0, 0.0, 0.0)
        i = len(self.times) if t > self.times[-1] else bisect_left(self.times, t)
        if i == 0:
            return self.samples[0][1:4]
        if i >= len(self.samples):
            t0, x, y, th, v, om = self.samples[-1]
            dt = min(max(t - t0, 0.0), 0.5)
            return (x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, wrap(th + om * dt))
        t0, x0, y0, th0 = self.samples[i - 1][:4]
        t1, x1, y1, th1 = self.samples[i][:4]
        a = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        return (x0 + a * (x1 - x0), y0 + a * (y1 - y0), wrap(th0 + a * wrap(th1 - th0)))


class Tracker:
    """Filters PoseSamples (base-aligned frame) into Estimates. Not thread-safe; one per target."""

    def __init__(self, config: TrackerConfig = TrackerConfig()):
        self.config = config
        self.counters = Counters()
        self.odometry = _Odometry()
        self._gate = float(chi2.ppf(config.gate_probability, 3))
        self._sigma2 = config.sigma() ** 2
        self._R_unit = np.diag(self._sigma2)
        self._reset_state()

    # -- inputs -----------------------------------------------------------------------------
    def add_odometry(self, t: float, x: float, y: float, theta: float, v: float = 0.0, omega: float = 0.0) -> bool:
        """Robot pose in the odometry frame at ``t`` (used by the ctrv model); False if refused."""
        ok = self.odometry.add(t, x, y, theta, v, omega)
        if not ok:
            self.counters.refused += 1
        return ok

    def update(self, sample: PoseSample) -> str:
        """Fuse one detection. Returns 'init', 'fused', 'gated', 'reset' or 'refused'."""
        c = self.config
        if not sample.is_finite() or sample.tz <= 0.0 or math.hypot(sample.tx, sample.tz) > c.max_range_m:
            self.counters.refused += 1
            return "refused"
        if self._t_last is not None and sample.t <= self._t_last:
            self.counters.refused += 1  # time going backwards, or a duplicate
            return "refused"
        newest_odom = self.odometry.samples[-1][0] if self.odometry.samples else None
        if newest_odom is not None and sample.t > newest_odom + c.max_future_s and c.model == "ctrv":
            self.counters.refused += 1  # capture stamp from the future of our clock
            return "refused"
        weight = min(max(sample.weight, c.min_weight), 1.0)
        R = self._R_unit * weight
        if self._t_last is None or sample.t - self._t_last > c.lost_after_s:
            self._init(sample, R)
            return "init"
        if c.model == "thesis":
            verdict = self._update_thesis(sample, R)
        else:
            verdict = self._update_ctrv(sample, R)
        if verdict == "gated":
            self.counters.gated += 1
            self._gated_in_a_row += 1
            if self._gated_in_a_row >= c.max_gated:
                self.counters.resets += 1
                self._init(sample, R)
                return "reset"
            return "gated"
        self._gated_in_a_row = 0
        self.counters.fused += 1
        return "fused"

    def reset(self) -> None:
        self.counters.resets += 1
        self._reset_state()

    # -- output -----------------------------------------------------------------------------
    def estimate(self, t: float) -> Estimate:
        """The state at ``t`` (a non-committing prediction from the last posterior)."""
        c = self.config
        if self._t_last is None or not math.isfinite(t):
            return Estimate(t, "lost")
        gap = t - self._t_last
        if gap > c.lost_after_s:
            return Estimate(t, "lost", since_measurement_s=gap)
        status = "tracking" if gap <= 1.5 / c.nominal_rate_hz else "predicting"
        horizon = max(gap, 0.0)  # never predict backwards: a stale query gets the posterior
        if c.model == "thesis":
            p, P = self._thesis_prior(self._t_last + horizon) if horizon > 0 else (self._p1, self._P1)
            return Estimate(t, status, float(p[0]), float(p[1]), float(p[2]), P.copy(), since_measurement_s=gap)
        x, P = self._ctrv_prior(horizon)
        robot = self.odometry.pose(t)
        out, jac = models.odom_to_base(x[:3], robot)
        cov = jac @ P[:3, :3] @ jac.T
        heading_rel = x[2] - robot[2]  # target heading in the base frame
        speed = float(x[3])
        return Estimate(
            t, status, float(out[0]), float(out[1]), float(out[2]), cov,
            vx=-speed * math.sin(heading_rel), vz=speed * math.cos(heading_rel), omega=float(x[4]),
            since_measurement_s=gap,
        )

    @property
    def last_measurement_t(self) -> Optional[float]:
        return self._t_last

    # -- internals --------------------------------------------------------------------------
    def _reset_state(self) -> None:
        self._t_last: Optional[float] = None
        self._gated_in_a_row = 0
        # thesis: two previous posteriors and the interval between them
        self._p1 = self._P1 = self._p2 = self._P2 = None
        self._dt_prev: Optional[float] = None
        self._kf: Optional[KalmanFilter] = None
        self._ekf: Optional[ExtendedKalmanFilter] = None

    def _q_thesis(self) -> np.ndarray:
        return np.diag(self._sigma2 / 2.0)

    def _init(self, sample: PoseSample, R: np.ndarray) -> None:
        c = self.config
        self._reset_state()
        self._t_last = sample.t
        z = sample.vector()
        if c.model == "thesis":
            self._kf = KalmanFilter(dim_x=3, dim_z=3)
            self._kf.H = np.eye(3)
            self._p1, self._P1 = z.copy(), np.diag(self._sigma2)
            return
        zw, jac = models.base_to_odom(z, self.odometry.pose(sample.t))
        ekf = ExtendedKalmanFilter(dim_x=5, dim_z=3)
        ekf.x = np.array([zw[0], zw[1], zw[2], 0.0, 0.0])
        P = np.zeros((5, 5))
        P[:3, :3] = jac @ np.diag(self._sigma2) @ jac.T
        P[3, 3] = c.initial_speed_sigma_m_s**2
        P[4, 4] = c.initial_turn_sigma_rad_s**2
        ekf.P = P
        self._ekf = ekf

    # thesis model ----------------------------------------------------------------------------
    def _thesis_prior(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        dt = t - self._t_last
        if self._p2 is None or not self._dt_prev:
            return self._p1.copy(), self._P1 + self._q_thesis()
        ratio = min(dt / self._dt_prev, self.config.max_ratio)
        return models.thesis_extrapolate(self._p1, self._P1, self._p2, self._P2, ratio, self._q_thesis())

    def _update_thesis(self, sample: PoseSample, R: np.ndarray) -> str:
        p, P = self._thesis_prior(sample.t)
        z = sample.vector()
        y = z - p
        y[2] = wrap(y[2])
        S = P + R
        if float(y @ np.linalg.solve(S, y)) > self._gate:
            return "gated"
        kf = self._kf
        kf.x, kf.P = p.reshape(3, 1), P
        # filterpy's update with the wrapped residual: shift z so that z - x == y
        kf.update((p + y).reshape(3, 1), R=R)
        post = kf.x.reshape(3).copy()
        post[2] = wrap(post[2])
        self._p2, self._P2 = self._p1, self._P1
        self._p1, self._P1 = post, kf.P.copy()
        self._dt_prev = sample.t - self._t_last
        self._t_last = sample.t
        return "fused"

    # ctrv model ------------------------------------------------------------------------------
    def _ctrv_prior(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        c = self.config
        x = self._ekf.x.reshape(5)
        P = self._ekf.P
        # integrate in frame-sized steps so the linearisation stays good over a gap
        steps = max(1, int(math.ceil(dt * c.nominal_rate_hz)))
        h = dt / steps
        for _ in range(steps):
            q = models.ctrv_process_noise(x, h, c.sigma_accel_m_s2, c.sigma_yaw_accel_rad_s2)
            x, F = models.ctrv_predict(x, h)
            P = F @ P @ F.T + q
        return x, P

    def _update_ctrv(self, sample: PoseSample, R: np.ndarray) -> str:
        zw, jac = models.base_to_odom(sample.vector(), self.odometry.pose(sample.t))
        R = R.copy()
        R[2, 2] += self.config.torso_sway_rad**2
        Rw = jac @ R @ jac.T
        x, P = self._ctrv_prior(sample.t - self._t_last)
        H = np.zeros((3, 5))
        H[0, 0] = H[1, 1] = H[2, 2] = 1.0
        y = zw - x[:3]
        y[2] = wrap(y[2])
        S = H @ P @ H.T + Rw
        if float(y @ np.linalg.solve(S, y)) > self._gate:
            return "gated"
        ekf = self._ekf
        ekf.x, ekf.P = x.reshape(5, 1), P

        def residual(a, b):
            r = a - b
            r[2] = wrap(r[2])
            return r

        ekf.update(zw.reshape(3, 1), HJacobian=lambda _x: H, Hx=lambda s: H @ s, R=Rw, residual=residual)
        ekf.x[2, 0] = wrap(ekf.x[2, 0])
        self._t_last = sample.t
        return "fused"
