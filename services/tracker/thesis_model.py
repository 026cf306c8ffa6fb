"""The thesis's motion model of the target tracker ([tracker] model = "thesis"): eqs.
3.5.1-3.5.6, the pose extrapolated from the two previous posteriors in the base-aligned frame
(models.py: the frames, the shared update and the other models)."""
from __future__ import annotations

import numpy as np

from services.tracker.models import Output, correct
from shared.geometry import wrap_angle as wrap


def thesis_extrapolate(p1: np.ndarray, P1: np.ndarray, p2: np.ndarray, P2: np.ndarray, ratio: float, Q: np.ndarray):
    """Eqs. 3.5.1 and 3.5.2: extrapolate from the two previous estimates (1: k-1, 2: k-2)."""
    step = np.array(p1, dtype=float) - np.array(p2, dtype=float)
    step[2] = wrap(step[2])  # phi is an angle: extrapolate along the short way round
    p = np.array(p1, dtype=float) + ratio * step
    p[2] = wrap(p[2])
    P = (1 + ratio) ** 2 * P1 + ratio**2 * P2 + Q
    return p, P


class ThesisModel:
    """Eqs. 3.5.1-3.5.6: the two-step extrapolation of the pose in the base-aligned frame.

    ``Q = diag(sigma^2) / 2`` (half the unweighted measurement uncertainty, section 3.5),
    ``H = I``; the initial ``P = diag(sigma^2)``. Needs no odometry.
    """

    name = "thesis"
    uses_odometry = False
    H = np.eye(3)

    #: the model has no velocity: a re-initialised track has no speed to carry over
    speed_m_s = 0.0

    def __init__(self, z: np.ndarray, sigma2: np.ndarray, robot: tuple[float, float, float], max_ratio: float = 4.0, **_):
        self.Q = np.diag(sigma2 / 2.0)
        self.x = np.array(z, dtype=float)
        self.P = np.diag(sigma2)
        self.x_prev: np.ndarray | None = None  # p_k-2|k-2
        self.P_prev: np.ndarray | None = None
        self.dt_prev: float | None = None  # dt_k-1
        self.max_ratio = max_ratio

    def ratio(self, dt: float) -> float:
        """r = dt_k / dt_k-1 of eq. 3.5.1, capped at ``max_ratio`` (a long gap must not
        multiply one step's noise without bound)."""
        return min(dt / self.dt_prev, self.max_ratio)

    def F(self, dt: float) -> np.ndarray:
        """[(1 + r) I, -r I]: the transition of eq. 3.5.1 on the stacked [x; x_prev]."""
        r = self.ratio(dt)
        return np.hstack([(1 + r) * np.eye(3), -r * np.eye(3)])

    def measurement(self, z: np.ndarray, R: np.ndarray, robot) -> tuple[np.ndarray, np.ndarray]:
        """The measurement is the state's own frame: z, R unchanged."""
        return np.asarray(z, dtype=float), R

    def predict(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Eqs. 3.5.1, 3.5.2 (x_prior, P_prior) at ``dt`` after the posterior; with a single
        posterior so far, the pose held and P + Q."""
        if self.x_prev is None or not self.dt_prev:
            return self.x.copy(), self.P + self.Q
        return thesis_extrapolate(self.x, self.P, self.x_prev, self.P_prev, self.ratio(dt), self.Q)

    def correct(self, x: np.ndarray, P: np.ndarray, y: np.ndarray, R: np.ndarray, dt: float) -> None:
        """Commit the posterior of eqs. 3.5.3-3.5.6; the old one becomes p_k-2."""
        self.x_prev, self.P_prev = self.x, self.P
        self.x, self.P = correct(x, P, y, R, self.H)
        self.dt_prev = dt

    def coast(self, dt: float, walk_sigma_m_s: float, turn_for_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """The pose a lost target is searched at ``dt`` after the posterior: held (the model
        has no velocity; ``turn_for_s`` has nothing to act on), its position variance grown by (walk_sigma dt)^2. In the
        base-aligned frame: a robot turning meanwhile is not compensated (ctrv is)."""
        P = self.P.copy()
        P[:2, :2] += np.eye(2) * (walk_sigma_m_s * dt) ** 2
        return self.x.copy(), P

    def output(self, x: np.ndarray, P: np.ndarray, robot) -> Output:
        """The state is the output (the model has no velocity)."""
        return Output(np.asarray(x, dtype=float), P.copy())
