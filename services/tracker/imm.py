"""Interacting multiple models: the mixing, mode probabilities and combination of the IMM
estimator (Bar-Shalom, Li & Kirubarajan, "Estimation with Applications to Tracking and
Navigation", Wiley 2001, section 11.6: the IMM estimator), for imm_model.ImmModel.

Modes j = 1 .. r with mode probabilities mu_j, a Markov chain between them with transition
probabilities p_ij = P(mode j at k | mode i at k-1) (the matrix ``Pi``). One cycle:

1. mixing: predicted mode probabilities and mixing probabilities::

       c_j = sum_i p_ij mu_i,          mu_i|j = p_ij mu_i / c_j

   and each mode's initial condition, a moment match of the posteriors weighted by mu_i|j::

       x0_j = sum_i mu_i|j x_i,        P0_j = sum_i mu_i|j (P_i + (x_i - x0_j)(x_i - x0_j)^T)

2. each mode's own predict from (x0_j, P0_j) and Kalman update on the measurement z, which
   gives its residual y_j and innovation covariance S_j (models.py);
3. mode probabilities from each mode's measurement likelihood::

       L_j = N(y_j; 0, S_j) = exp(-y_j^T S_j^-1 y_j / 2) / sqrt(det(2 pi S_j)),
       mu_j = L_j c_j / sum_l L_l c_l

4. the combined estimate, for output only (the modes carry on with their own
   posteriors)::

       x = sum_j mu_j x_j,             P = sum_j mu_j (P_j + (x_j - x)(x_j - x)^T)

The state's index ``angle`` (the heading psi) is an angle: every weighted mean above is taken
as the first state's angle plus the weighted mean of the wrapped differences from it, and
every spread (x_i - x) has that component wrapped, so two modes at +179 and -179 deg mix to
180 deg, not 0.

The tracker's samples are irregular (frames at 7-20 Hz, gaps of seconds) and its predictions
go to any time, so ``Pi`` is made for each interval: the chain is the continuous-time one
whose matrix over the nominal frame interval T is the configured [[1 - p_1, p_1], [p_2, 1 -
p_2]] (p_i: the probability of leaving mode i within T; its matrix logarithm exists for p_1 +
p_2 < 1), for two modes (:func:`transition_matrix`)::

    p_12(dt) = p_1 / (p_1 + p_2) (1 - (1 - p_1 - p_2)^(dt / T)),   p_21 alike,  p_ii = 1 - p_ij

which is the configured matrix at dt = T and tends to the chain's stationary probabilities
(p_2, p_1) / (p_1 + p_2) over a long gap (a long prediction weighs the modes by how much of
the time a walker spends in each, not by the last few frames).

Written out rather than driven through ``filterpy.kalman.IMMEstimator``: that class mixes
with plain sums (no angle wrap, so the mixed heading of two modes either side of +-pi is
wrong by pi), keeps one fixed transition matrix (no interval), and commits each predict into
its filters' ``x``/``P``, while the tracker predicts to any time without committing and gates
the measurement between predict and update (ekf.py); wrapping the models in filterpy's
``KalmanFilter`` objects would need per-call ``F``/``Q``, a heading-wrapping residual and
rollbacks. And importing ``filterpy.kalman`` costs a restarting tracker about 1.8 s of CPU
(scipy.stats; models.correct's docstring). What is here is a few lines of numpy.
"""
from __future__ import annotations

import math

import numpy as np

from shared.geometry import wrap_angle as wrap


def transition_matrix(p_leave: tuple[float, float], nominal_dt: float, dt: float) -> np.ndarray:
    """The two-mode ``Pi`` over ``dt`` (s): row i the mode at the start, column j at the end.

    ``p_leave[i]``: the probability of leaving mode i within ``nominal_dt`` (the configured
    Markov matrix is [[1 - p_0, p_0], [p_1, 1 - p_1]] at dt = nominal_dt), each in (0, 1),
    their sum below 1."""
    p0, p1 = p_leave
    settle = 1.0 - (1.0 - p0 - p1) ** (max(dt, 0.0) / nominal_dt)
    p01 = p0 / (p0 + p1) * settle
    p10 = p1 / (p0 + p1) * settle
    return np.array([[1.0 - p01, p01], [p10, 1.0 - p10]])


def stationary(p_leave: tuple[float, float]) -> np.ndarray:
    """The chain's stationary mode probabilities (p_1, p_0) / (p_0 + p_1)."""
    p0, p1 = p_leave
    return np.array([p1, p0]) / (p0 + p1)


def weighted_mean(weights: np.ndarray, xs: list[np.ndarray], angle: int) -> np.ndarray:
    """sum_i w_i x_i (weights summing to 1), the component ``angle`` averaged on the circle's
    short way round from the first state's."""
    ref = xs[0][angle]
    mean = sum(w * x for w, x in zip(weights, xs))
    mean[angle] = wrap(ref + sum(w * wrap(x[angle] - ref) for w, x in zip(weights, xs)))
    return mean


def moment_match(weights: np.ndarray, xs: list[np.ndarray], Ps: list[np.ndarray], angle: int):
    """The Gaussian with the mixture's first two moments: x = sum w_i x_i, P = sum w_i (P_i +
    d_i d_i^T), d_i = x_i - x with the ``angle`` component wrapped (steps 1 and 4)."""
    x = weighted_mean(weights, xs, angle)
    P = np.zeros_like(Ps[0])
    for w, xi, Pi in zip(weights, xs, Ps):
        d = xi - x
        d[angle] = wrap(d[angle])
        P += w * (Pi + np.outer(d, d))
    return x, P


def mix(mu: np.ndarray, Pi: np.ndarray, xs: list[np.ndarray], Ps: list[np.ndarray], angle: int):
    """Step 1: the predicted mode probabilities c_j and each mode's initial condition (x0_j,
    P0_j). Returns (c, [x0_j], [P0_j])."""
    c = mu @ Pi
    mixed = []
    for j in range(len(mu)):
        weights = Pi[:, j] * mu / c[j]  # mu_i|j
        mixed.append(moment_match(weights, xs, Ps, angle))
    return c, [m[0] for m in mixed], [m[1] for m in mixed]


def log_likelihood(y: np.ndarray, S: np.ndarray) -> float:
    """ln N(y; 0, S) = -(y^T S^-1 y + ln det(2 pi S)) / 2."""
    sign, logdet = np.linalg.slogdet(2.0 * math.pi * S)
    if sign <= 0:
        return -math.inf
    return -0.5 * (float(y @ np.linalg.solve(S, y)) + logdet)


def mode_probabilities(c: np.ndarray, log_likelihoods: list[float]) -> np.ndarray:
    """Step 3: mu_j = L_j c_j / sum_l L_l c_l, computed from ln L_j (shifted by the largest, so
    that a measurement far from every mode does not underflow to 0 / 0). With no finite
    likelihood at all the predicted probabilities c are kept."""
    logs = np.asarray(log_likelihoods, dtype=float)
    if not np.isfinite(logs).any():
        return np.asarray(c, dtype=float) / float(np.sum(c))
    weights = np.asarray(c, dtype=float) * np.exp(logs - logs[np.isfinite(logs)].max())
    return weights / weights.sum()
