"""The odometry history: interpolation at capture times, short extrapolation, refusals, turns."""
import math

import pytest

from shared.odometry_history import OdometryHistory


def test_interpolates_inside_and_extrapolates_at_most_half_a_second_after():
    history = OdometryHistory()
    assert history.pose(1.0) == (0.0, 0.0, 0.0)  # nothing yet: the origin
    assert history.add(0.0, 0.0, 0.0, 3.0, 1.0, 0.0)
    assert history.add(1.0, 1.0, 0.0, -3.0, 1.0, 0.0)
    x, y, th = history.pose(0.5)
    assert (x, y) == pytest.approx((0.5, 0.0))
    assert th == pytest.approx(-math.pi, abs=1e-9) or th == pytest.approx(math.pi, abs=1e-9)  # short way round
    assert history.pose(-1.0) == (0.0, 0.0, 3.0)  # before the history: its first pose
    x, _, _ = history.pose(5.0)
    assert x == pytest.approx(1.0 + 1.0 * math.cos(-3.0) * 0.5)  # extrapolated 0.5 s, no more


def test_refuses_non_finite_and_backwards_samples_and_forgets_old_ones():
    history = OdometryHistory(horizon_s=2.0)
    assert history.add(10.0, 0.0, 0.0, 0.0)
    assert not history.add(math.nan, 0.0, 0.0, 0.0)
    assert not history.add(9.0, 0.0, 0.0, 0.0)
    for k in range(1, 6):
        assert history.add(10.0 + k, float(k), 0.0, 0.0)
    assert history.times[0] >= 15.0 - 2.0


def test_turned_is_the_heading_change_the_short_way_round():
    history = OdometryHistory()
    assert history.turned(0.0, 1.0) == 0.0  # no history: no turn known
    history.add(0.0, 0.0, 0.0, 3.0, 0.0, 0.4)
    history.add(1.0, 0.0, 0.0, -2.9, 0.0, 0.4)  # through +-pi: 0.383 rad to the left
    assert history.turned(0.0, 1.0) == pytest.approx(2 * math.pi - 5.9)
    assert history.turned(1.0, 0.0) == pytest.approx(5.9 - 2 * math.pi)
    assert history.turned(1.0, 1.25) == pytest.approx(0.1)  # extrapolated at the last turn rate
