"""The thesis's motion model (services/tracker/thesis_model.py): eqs. 3.5.1 and 3.5.2."""
import math

import numpy as np
import pytest

from services.tracker import models, thesis_model


def test_thesis_extrapolation_is_eq_3_5_1_and_3_5_2():
    p1, p2 = np.array([1.0, 2.0, 0.1]), np.array([0.5, 2.5, 0.0])
    P1, P2, Q = np.eye(3) * 0.1, np.eye(3) * 0.2, np.eye(3) * 0.05
    p, P = thesis_model.thesis_extrapolate(p1, P1, p2, P2, 0.5, Q)
    assert p == pytest.approx(1.5 * p1 - 0.5 * p2)
    assert P == pytest.approx(1.5**2 * P1 + 0.5**2 * P2 + Q)
    # an angle crossing +-pi extrapolates the short way round
    p, _ = thesis_model.thesis_extrapolate(np.array([0, 1, 3.1]), P1, np.array([0, 1, -3.1]), P2, 1.0, Q)
    assert models.wrap(p[2] - (3.1 - (2 * math.pi - 6.2))) == pytest.approx(0.0, abs=1e-9)  # 3.183 -> 3.1 -> 3.017


def test_thesis_model_prior_is_F_on_the_stacked_posteriors():
    """Eq. 3.5.2 is F blockdiag(P, P_prev) F^T + Q with F = [(1 + r) I, -r I]."""
    sigma2 = np.array([0.01, 0.01, 0.004])
    m = thesis_model.ThesisModel(np.array([0.0, 1.5, 0.0]), sigma2, (0.0, 0.0, 0.0))
    x0, P0 = m.predict(0.1)
    assert x0 == pytest.approx([0.0, 1.5, 0.0]) and P0 == pytest.approx(np.diag(sigma2) * 1.5)  # held, P + Q
    y = models.residual(np.array([0.1, 1.6, 0.05]), x0, m.H)
    m.correct(x0, P0, y, np.diag(sigma2), 0.1)
    x, P = m.predict(0.05)  # r = 0.05 / 0.1
    F = m.F(0.05)
    stacked = np.block([[m.P, np.zeros((3, 3))], [np.zeros((3, 3)), m.P_prev]])
    assert x == pytest.approx(F @ np.concatenate([m.x, m.x_prev]))
    assert P == pytest.approx(F @ stacked @ F.T + m.Q)
    assert m.ratio(10.0) == 4.0  # capped
