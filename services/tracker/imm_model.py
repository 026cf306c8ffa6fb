"""The IMM motion model of the tracker ([tracker] model = "imm"): a constant-velocity and the
CTRV mode of models.CtrvModel's state, mixed by the equations of imm.py."""
from __future__ import annotations

import math

import numpy as np

from services.tracker import imm
from services.tracker.models import CtrvModel, bound_heading, correct, residual
from shared.geometry import wrap_angle as wrap


class ImmModel(CtrvModel):
    """An interacting multiple model estimator (Bar-Shalom, Li & Kirubarajan, "Estimation with
    Applications to Tracking and Navigation", section 11.6; the mixing in imm.py) of two modes on
    CtrvModel's state x = [px, py, psi, v, omega, delta]:

    - CV (mode 0): constant velocity, the same state with omega held at 0: omega's process
      noise 0 and omega and its covariance row and column pinned at 0 after the mixing (so the
      states mix at one size), F and Q otherwise CtrvModel's (at omega = 0 the transition is
      px += v cos(psi) dt, py += v sin(psi) dt), plus, with ``imm_cv_lateral_sigma_accel_m_s2``,
      white acceleration across the walking direction (:meth:`cv_lateral_noise`);
    - CT (mode 1): CtrvModel's constant turn rate and velocity, unchanged.

    The mode chain leaves CV with probability ``imm_cv_switch_probability`` and CT with
    ``imm_ct_switch_probability`` per nominal frame interval 1 / ``nominal_rate_hz``
    (imm.transition_matrix carries them to any interval); the mode probabilities start at
    the chain's stationary ones. Each measurement: mix, predict and update each mode (the
    residual's heading wrapped, models.residual), mu_j from each mode's likelihood N(y_j; 0,
    S_j), and ``x``, ``P`` the combined estimate, which the tracker (ekf.py) gates on and
    outputs like any model's posterior. ``predict`` is the IMM's prior at ``dt`` (mixing with
    Pi(dt), each mode predicted, combined with the predicted probabilities c_j); ``coast`` is
    CtrvModel's on that combined prediction (its turn rate is mu_CT omega_CT).

    Why: a few bad heading measurements (an occluded or curved back read 20-40 deg off, a
    zigzag's corner) give a single CTRV filter a turn rate, which a prediction over a 2 s
    occlusion turns into a spiral. Here the CV mode explains a straight walker better
    (its likelihood is higher until the track really turns), and a long prediction weighs
    the modes by how long a walker stays in each rather than by the last few frames."""

    name = "imm"
    CV, CT = 0, 1
    OMEGA = 4  # omega's index in x
    ANGLE = 2  # psi's

    def __init__(self, z: np.ndarray, sigma2: np.ndarray, robot: tuple[float, float, float], *,
                 imm_cv_switch_probability: float = 0.005, imm_ct_switch_probability: float = 0.005, imm_cv_lateral_sigma_accel_m_s2: float = 0.5, **options):
        super().__init__(z, sigma2, robot, **options)
        self.cv_lateral_sigma = imm_cv_lateral_sigma_accel_m_s2
        self.p_leave = (imm_cv_switch_probability, imm_ct_switch_probability)
        self.mu = imm.stationary(self.p_leave)
        self.modes = [self._pinned(self.x, self.P), (self.x.copy(), self.P.copy())]
        self.x, self.P = imm.moment_match(self.mu, *zip(*self.modes), self.ANGLE)
        self._version = 0  # counts the posteriors, so a cached cycle belongs to one
        self._cycle = None  # (dt, version, c, priors) of the last predict

    def bound_body_heading(self, camera_xy: tuple[float, float], max_off_rad: float) -> bool:
        """CtrvModel's, on each mode (in place), then combined again."""
        bounded = [bound_heading(xj, Pj, camera_xy, max_off_rad) for xj, Pj in self.modes]
        if not any(bounded):
            return False
        self.x, self.P = imm.moment_match(self.mu, [m[0] for m in self.modes], [m[1] for m in self.modes], self.ANGLE)
        self._version += 1
        self._cycle = None
        return True

    @classmethod
    def _pinned(cls, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The CV mode's state: omega and its covariance row and column 0."""
        x, P = np.array(x, dtype=float), np.array(P, dtype=float)
        x[cls.OMEGA] = 0.0
        P[cls.OMEGA, :] = 0.0
        P[:, cls.OMEGA] = 0.0
        return x, P

    def cv_lateral_noise(self, x: np.ndarray, dt: float) -> np.ndarray:
        """The CV mode's white acceleration across the walking direction (sigma_n
        ``imm_cv_lateral_sigma_accel_m_s2``), which turns the velocity: Q_n = g g^T sigma_n^2,
        g = [-sin(psi) dt^2 / 2, cos(psi) dt^2 / 2, dt / max(v, 0.5 m/s), 0, 0, 0]."""
        psi, v = x[2], max(abs(float(x[3])), 0.5)
        g = np.array([-0.5 * dt**2 * math.sin(psi), 0.5 * dt**2 * math.cos(psi), dt / v, 0.0, 0.0, 0.0])
        return np.outer(g, g) * self.cv_lateral_sigma**2

    def _mode_predict(self, mode: int, x: np.ndarray, P: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One mode's x = f(x), P = F P F^T + Q in frame-sized steps (CtrvModel.predict), the CV
        mode's Q without omega's row and column, plus its lateral acceleration."""
        steps = max(1, int(math.ceil(dt * self.nominal_rate_hz)))
        h = dt / steps
        for _ in range(steps):
            Q = self.Q(x, h)
            if mode == self.CV:
                Q[self.OMEGA, :] = 0.0
                Q[:, self.OMEGA] = 0.0
                if self.cv_lateral_sigma > 0:
                    Q += self.cv_lateral_noise(x, h)
            x, F = self._step(x, h)
            P = F @ P @ F.T + Q
        return x, P

    def _predict_modes(self, dt: float):
        """Mix with Pi(dt) and predict each mode: (c, [(x_j, P_j) prior])."""
        Pi = imm.transition_matrix(self.p_leave, 1.0 / self.nominal_rate_hz, dt)
        c, x0, P0 = imm.mix(self.mu, Pi, [m[0] for m in self.modes], [m[1] for m in self.modes], self.ANGLE)
        x0[self.CV], P0[self.CV] = self._pinned(x0[self.CV], P0[self.CV])
        priors = [self._mode_predict(j, x0[j], P0[j], dt) for j in (self.CV, self.CT)]
        self._cycle = (dt, self._version, c, priors)
        return c, priors

    def predict(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """The combined prior at ``dt``: x = sum_j c_j x_j, P = sum_j c_j (P_j + d_j d_j^T)."""
        c, priors = self._predict_modes(dt)
        return imm.moment_match(c, [p[0] for p in priors], [p[1] for p in priors], self.ANGLE)

    def correct(self, x: np.ndarray, P: np.ndarray, y: np.ndarray, R: np.ndarray, dt: float) -> None:
        """The measurement z = H x + y (``x``, ``y``: the combined prior and its residual, as the
        tracker gated them) updates each mode's prior at ``dt``; mu_j from the modes'
        likelihoods; ``x``, ``P`` the combined posterior."""
        z = self.H @ x + y
        z[2] = wrap(z[2])
        cycle = self._cycle
        if cycle is not None and cycle[0] == dt and cycle[1] == self._version:
            c, priors = cycle[2], cycle[3]
        else:
            c, priors = self._predict_modes(dt)
        posteriors, logs = [], []
        for xj, Pj in priors:
            yj = residual(z, xj, self.H)
            logs.append(imm.log_likelihood(yj, self.H @ Pj @ self.H.T + R))
            posteriors.append(correct(xj, Pj, yj, R, self.H))
        posteriors[self.CV] = self._pinned(*posteriors[self.CV])
        self.mu = imm.mode_probabilities(c, logs)
        self.modes = posteriors
        self.x, self.P = imm.moment_match(self.mu, [m[0] for m in posteriors], [m[1] for m in posteriors], self.ANGLE)
        self._version += 1
        self._cycle = None
