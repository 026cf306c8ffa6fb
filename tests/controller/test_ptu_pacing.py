"""PTU pacing (services/controller/ptu.py): the speed ladder, the paced speed, the measured
interval between set-points; and in the kinematic loop, what pacing is for."""
import math

import pytest

from kinematic_loop import run
from services.controller.ptu import PtuConfig, PtuPacing, paced_speed, speed_ladder

DEG = math.radians(1.0)


def test_the_ladder_climbs_by_sqrt_2_from_the_slowest_to_the_top_speed():
    ladder = speed_ladder(10 * DEG, 100 * DEG)
    assert ladder[0] == pytest.approx(10 * DEG) and ladder[-1] == pytest.approx(100 * DEG)
    assert all(b / a == pytest.approx(math.sqrt(2)) for a, b in zip(ladder[:-2], ladder[1:-1]))
    assert ladder[-2] < 100 * DEG <= ladder[-2] * math.sqrt(2) + 1e-12
    assert speed_ladder(100 * DEG, 100 * DEG) == [100 * DEG]


def test_the_paced_speed_is_the_slowest_rung_that_arrives_in_time():
    ladder = speed_ladder(10 * DEG, 100 * DEG)
    assert paced_speed(3 * DEG, 0.1, ladder) == pytest.approx(40 * DEG)  # needs 30 deg/s: 28.3 is short
    assert paced_speed(0.0, 0.1, ladder) == pytest.approx(10 * DEG)
    assert paced_speed(-30 * DEG, 0.1, ladder) == pytest.approx(100 * DEG)  # too far to arrive: the top
    assert paced_speed(3 * DEG, 0.0, ladder) == pytest.approx(100 * DEG)
    assert paced_speed(float("nan"), 0.1, ladder) == pytest.approx(100 * DEG)


def test_pacing_measures_the_interval_between_set_points_and_restarts_after_a_pause():
    pacing = PtuPacing(PtuConfig(speed_rad_s=100 * DEG, min_speed_rad_s=10 * DEG, pace_intervals=1.0), smoothing=0.5)
    assert pacing.speed(3 * DEG, 10.0) == pytest.approx(100 * DEG)  # no interval yet: the top speed
    assert pacing.speed(3 * DEG, 10.1) == pytest.approx(40 * DEG) and pacing.interval_s == pytest.approx(0.1)
    pacing.speed(3 * DEG, 10.3)
    assert pacing.interval_s == pytest.approx(0.15)  # 0.1 + 0.5 (0.2 - 0.1)
    assert pacing.speed(3 * DEG, 20.0) == pytest.approx(100 * DEG) and pacing.interval_s is None
    off = PtuPacing(PtuConfig(pace_intervals=0.0))
    off.speed(0.0, 1.0)
    assert off.speed(0.1 * DEG, 1.1) == PtuConfig().speed_rad_s


def test_config_refuses_bad_pacing():
    for bad in (dict(pace_intervals=-1.0), dict(pace_intervals=math.inf), dict(min_speed_rad_s=0.0),
                dict(min_speed_rad_s=math.radians(200.0))):
        with pytest.raises(ValueError):
            PtuConfig(**bad).validate()


def test_a_paced_ptu_keeps_a_zigzag_at_1_5_m_s_that_the_top_speed_loses():
    """At the top speed every correction is a 100 deg/s jump that smears the frames it spans
    (the kinematic loop's detector misses a person whose image moves faster than 0.6 rad/s):
    a zigzag's corner at 1.5 m/s is lost on one of seeds 0-1 (on both before the trail's
    turn). Paced (the default), the person is kept on both."""
    top = [run("zigzag", 1.5, seed, "hold", ptu_config=PtuConfig(pace_intervals=0.0)) for seed in (0, 1)]
    paced = [run("zigzag", 1.5, seed, "hold") for seed in (0, 1)]
    print("zigzag 1.5 top speed", top, "paced", paced)
    assert any(any(s["found_after_s"] is None for s in r.searches) for r in top)
    assert all(all(s["found_after_s"] is not None for s in r.searches) and r.range_error_rms_m < 0.15 for r in paced)
