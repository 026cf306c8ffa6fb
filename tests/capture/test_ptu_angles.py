"""The PTU's angles at a frame's capture instant from its reports (services/capture/ptu_angles.py)."""
import math

import pytest

from services.capture.ptu_angles import PtuHistory


def turning(rate=1.0, period=0.1, n=5, t0=100.0):
    """A PTU panning at ``rate`` rad/s (tilt -rate/2), reported every ``period`` s."""
    history = PtuHistory()
    for k in range(n):
        t = t0 + k * period
        history.add(t, True, rate * (t - t0), -0.5 * rate * (t - t0))
    return history


def test_between_reports_the_angles_are_interpolated():
    history = turning()
    assert history.at(100.25, now=100.45) == pytest.approx((0.25, -0.125))
    assert history.at(100.1, now=100.45) == pytest.approx((0.1, -0.05))  # at a report


def test_beyond_the_newest_report_they_are_extrapolated_at_its_rate_for_a_bounded_time():
    history = turning()  # newest at 100.4 (0.4 rad)
    assert history.at(100.45, now=100.5) == pytest.approx((0.45, -0.225))
    # no further than 0.15 s beyond the newest report, however late the frame
    assert history.at(101.0, now=100.6) == pytest.approx((0.55, -0.275))
    # before the oldest kept report: the oldest (never extrapolated backwards)
    assert history.at(99.0, now=100.5) == pytest.approx((0.0, 0.0))


def test_no_fresh_report_or_a_disconnected_ptu_gives_zero():
    history = turning()
    assert history.at(100.4, now=100.4 + 0.51) == (0.0, 0.0)  # the newest is older than 0.5 s
    assert PtuHistory().at(100.0, now=100.0) == (0.0, 0.0)  # never reported
    history.add(100.5, False, 0.0, 0.0)
    assert history.at(100.45, now=100.5) == (0.0, 0.0)
    history.add(100.6, True, 0.2, 0.1)  # connected again: one report, held
    assert history.at(100.7, now=100.7) == pytest.approx((0.2, 0.1))


def test_a_report_not_newer_than_the_last_is_ignored():
    history = turning()
    history.add(100.2, True, math.pi, math.pi)  # out of order
    history.add(100.4, True, math.pi, math.pi)  # a duplicate stamp
    assert history.at(100.3, now=100.45) == pytest.approx((0.3, -0.15))
