"""Safety limits: the distance kept to the person, and the sonar's obstacle stop (also in a closed loop)."""
import math

import numpy as np
import pytest

from services.controller.loop import ControllerConfig, ControlLoop, SonarInput, StateInput
from services.controller.safety import (LeadSpeed, SafetyConfig, obstacle_clearance, obstacle_speed_limit,
                                        person_speed_limit, speed_behind)
from services.controller.laws import DESIGN_LIMITS
from services.hardware.sonar import P3AT_RING, P3AT_SONAR_MAX_RANGE_M

X = [t.x_m for t in P3AT_RING]
Y = [t.y_m for t in P3AT_RING]
H = [t.heading_rad for t in P3AT_RING]


def wall_ranges(distance_m: float, facing: float = 0.0) -> list[float]:
    """Each P3-AT transducer's range to a wall across the robot's path ``distance_m`` ahead of
    the base origin (facing 0) or behind it (facing pi); no echo beyond reach or looking away."""
    out = []
    for x, y, h in zip(X, Y, H):
        direction = math.cos(h - facing)
        along = distance_m - (x if facing == 0.0 else -x)
        r = along / direction if direction > 0.05 else math.inf
        out.append(min(r, P3AT_SONAR_MAX_RANGE_M) if r > 0 else P3AT_SONAR_MAX_RANGE_M)
    return out


def test_person_limit_is_zero_at_the_safe_distance_and_backs_away_inside_it():
    c = SafetyConfig()
    assert person_speed_limit(0.8, 0.0, 0.0, c) == pytest.approx(0.0)
    assert person_speed_limit(0.6, 0.0, 0.0, c) == pytest.approx(-0.3)
    assert person_speed_limit(2.0, 0.0, 0.0, c) == pytest.approx(1.8)
    assert person_speed_limit(1.0, math.radians(60), 0.0, c) == pytest.approx(0.6)  # closes at v cos(60)
    assert person_speed_limit(0.8, 0.0, -0.4, c) == pytest.approx(-0.4)  # stepping back: back away as fast


def test_obstacle_in_the_direction_of_travel_slows_then_stops_and_other_echoes_do_not():
    front_x = max(X)
    ranges = wall_ranges(front_x + 0.9)  # a wall 0.9 m ahead of the front sonars
    assert obstacle_clearance(0.5, ranges, X, Y, H, P3AT_SONAR_MAX_RANGE_M) == pytest.approx(0.9, abs=1e-6)
    assert obstacle_speed_limit(0.7, ranges, X, Y, H, P3AT_SONAR_MAX_RANGE_M) == pytest.approx(0.5, abs=1e-6)
    stop = wall_ranges(front_x + 0.35)
    assert obstacle_speed_limit(0.7, stop, X, Y, H, P3AT_SONAR_MAX_RANGE_M) == 0.0
    assert obstacle_speed_limit(-0.3, stop, X, Y, H, P3AT_SONAR_MAX_RANGE_M) == -0.3  # backing away: free
    # an echo off to the side (a passer-by 1 m to the left) is not in the corridor
    side = [P3AT_SONAR_MAX_RANGE_M] * len(X)
    side[0] = 0.5  # the leftmost front transducer points left
    assert obstacle_speed_limit(0.7, side, X, Y, H, P3AT_SONAR_MAX_RANGE_M) == 0.7
    # nothing within reach
    assert obstacle_speed_limit(0.7, [P3AT_SONAR_MAX_RANGE_M] * len(X), X, Y, H, P3AT_SONAR_MAX_RANGE_M) == 0.7
    # reversing toward a wall behind
    behind = wall_ranges(-min(X) + 0.3, facing=math.pi)
    assert obstacle_speed_limit(-0.3, behind, X, Y, H, P3AT_SONAR_MAX_RANGE_M) == 0.0


def test_closed_loop_stops_before_an_obstacle_between_robot_and_person():
    """The loop follows a person 3 m ahead (it wants to drive); a wall stands 2 m ahead of the
    robot's front: the robot slows and stands 0.4 m before it, never closer."""
    loop = ControlLoop(ControllerConfig(law="hold", desired_range_m=1.5))
    front_x = max(X)
    wall_x = front_x + 2.0  # world frame: the robot starts at x = 0 heading +x
    xr, t = 0.0, 0.0
    clearances = []
    for _ in range(200):  # 10 s at 20 Hz
        person_ahead = 3.0 + 0.5 * t - xr  # the person walks on at 0.5 m/s beyond the wall (a glass door)
        state = StateInput(t, "tracking", 0.0, person_ahead, 0.0, vz=0.5, capture_stamp=t)
        sonar = SonarInput(t, P3AT_SONAR_MAX_RANGE_M, tuple(wall_ranges(wall_x - xr)), tuple(X), tuple(Y), tuple(H))
        cmd = loop.step(state, t, sonar=sonar)
        xr += cmd.v_m_s * 0.05
        t += 0.05
        clearances.append(wall_x - xr - front_x)
    assert min(clearances) >= 0.4 - 0.02  # one tick of travel at the last speed
    assert clearances[-1] == pytest.approx(0.4, abs=0.05) and abs(cmd.v_m_s) < 0.01
    assert loop.counters["obstacle_limited"] > 0


def test_stale_sonar_is_not_used_and_counted():
    loop = ControlLoop(ControllerConfig(law="hold", desired_range_m=1.5))
    stop = wall_ranges(max(X) + 0.2)
    old = SonarInput(-5.0, P3AT_SONAR_MAX_RANGE_M, tuple(stop), tuple(X), tuple(Y), tuple(H))
    for k in range(20):
        cmd = loop.step(StateInput(k * 0.05, "tracking", 0.0, 3.0, 0.0, capture_stamp=k * 0.05), k * 0.05, sonar=old)
    assert cmd.v_m_s > 0.3 and loop.counters["sonar_stale"] == 20


def walk_back(safety: SafetyConfig):
    """A thesis law set to follow at 0.5 m (closer than safe) behind a person 1.5 m ahead who
    stands 2 s, then steps back toward the robot at 0.25 m/s: the distances over 8 s."""
    loop = ControlLoop(ControllerConfig(law="p2p", desired_range_m=0.5, safety=safety))
    xr, xp, t = 0.0, 1.5, 0.0
    distances = []
    for _ in range(160):
        back = 0.25 if t > 2.0 else 0.0
        xp -= back * 0.05
        state = StateInput(t, "tracking", 0.0, xp - xr, 0.0, vz=-back, capture_stamp=t)
        xr += loop.step(state, t).v_m_s * 0.05
        t += 0.05
        distances.append(xp - xr)
    return np.array(distances)


def test_the_loop_never_drives_closer_than_the_safe_distance_whatever_the_law_asks():
    kept = walk_back(SafetyConfig())
    assert kept.min() >= 0.8 - 0.03 and kept[-20:].mean() == pytest.approx(0.8, abs=0.08)
    assert walk_back(SafetyConfig(safe_distance_m=0.01)).min() < 0.6  # the law alone closes in


def person_ranges(px: float, py: float, radius: float = 0.2) -> list[float]:
    """Each transducer's range to a torso (a circle of ``radius``) at (px, py) in the base frame."""
    out = []
    for x, y, h in zip(X, Y, H):
        d = np.array([math.cos(h), math.sin(h)])
        rel = np.array([px - x, py - y])
        along = float(rel @ d)
        miss = float(np.linalg.norm(rel - along * d))
        r = along - math.sqrt(radius ** 2 - miss ** 2) if along > 0 and miss < radius else math.inf
        out.append(min(r, P3AT_SONAR_MAX_RANGE_M))
    return out


def test_the_followed_persons_echo_is_not_an_obstacle():
    ranges = person_ranges(1.2, 0.0)
    assert min(ranges) < 1.1  # the front sonars do hear the person
    # without knowing where the person is, the echo is an obstacle in the corridor ...
    assert obstacle_speed_limit(0.7, ranges, X, Y, H, P3AT_SONAR_MAX_RANGE_M) < 0.7
    # ... at the person's estimated position it is the person, kept by the person limit instead
    assert obstacle_speed_limit(0.7, ranges, X, Y, H, P3AT_SONAR_MAX_RANGE_M, person_xy=(1.2, 0.05)) == 0.7
    # an obstacle between the robot and the person (beyond the person's echo radius) still counts
    wall = [min(a, b) for a, b in zip(ranges, wall_ranges(max(X) + 0.3))]
    assert obstacle_speed_limit(0.7, wall, X, Y, H, P3AT_SONAR_MAX_RANGE_M, person_xy=(1.2, 0.0)) == 0.0


def test_closed_loop_following_is_not_braked_by_the_persons_own_echo():
    loop = ControlLoop(ControllerConfig(law="hold", desired_range_m=1.5))
    for k in range(40):
        t = k * 0.05
        sonar = SonarInput(t, P3AT_SONAR_MAX_RANGE_M, tuple(person_ranges(2.0, 0.0)), tuple(X), tuple(Y), tuple(H))
        loop.step(StateInput(t, "tracking", 0.0, 2.0, 0.0, vz=1.0, capture_stamp=t), t, sonar=sonar)
    assert loop.counters["obstacle_limited"] == 0


def test_speed_behind_a_standing_echo_is_the_static_rule_and_a_moving_one_is_followed():
    c = SafetyConfig()  # k = 1/s, stop 0.4 m, time gap 0.5 s
    assert speed_behind(2.0, 0.9, 0.0, c) == pytest.approx(0.5)  # k (c - stop)
    assert speed_behind(2.0, 0.3, 0.0, c) == 0.0
    # an echo walking on at 1 m/s, 0.9 m ahead: u + k (c - stop - T u) = 1 + 0.9 - 0.4 - 0.5
    assert speed_behind(2.0, 0.9, 1.0, c) == pytest.approx(1.0)
    assert speed_behind(2.0, 0.5, 1.0, c) == pytest.approx(0.6)  # inside the time gap: slower than it, the gap opens
    assert speed_behind(2.0, 0.1, 1.0, c) == pytest.approx(0.2)
    assert speed_behind(0.3, 0.9, 1.0, c) == 0.3  # never faster than asked
    assert speed_behind(2.0, 0.9, -1.0, c) == speed_behind(2.0, 0.9, 0.0, c)  # an oncoming echo: no credit
    assert speed_behind(2.0, 0.9, math.nan, c) == speed_behind(2.0, 0.9, 0.0, c)


def test_lead_speed_is_the_robots_speed_plus_the_clearances_slope_and_unknown_until_it_is_measured():
    lead = LeadSpeed(SafetyConfig())
    assert lead.speed() == 0.0
    # the robot drives at 0.5 m/s; the echo ahead opens at 0.3 m/s: it walks at 0.8 m/s
    for k in range(4):
        lead.add(0.1 * k, 1.0 + 0.03 * k, 0.5)
    assert lead.speed() == 0.0  # three readings over 0.3 s: not yet half the window
    for k in range(4, 11):
        lead.add(0.1 * k, 1.0 + 0.03 * k, 0.5)
    assert lead.speed() == pytest.approx(0.8, abs=1e-9)
    # a wall: the clearance closes at the robot's own speed
    wall = LeadSpeed(SafetyConfig())
    for k in range(11):
        wall.add(0.1 * k, 2.0 - 0.05 * k, 0.5)
    assert wall.speed() == pytest.approx(0.0, abs=1e-9)
    # another echo (a jump), no echo, or time going back: start over
    lead.add(1.1, 2.0, 0.5)
    assert lead.speed() == 0.0
    for k in range(12, 23):
        lead.add(0.1 * k, 2.0, 0.5)
    assert lead.speed() == pytest.approx(0.5)
    lead.add(2.3, math.inf, 0.5)
    assert lead.speed() == 0.0
    lead.add(2.4, 1.0, 0.5)
    lead.add(2.0, 1.0, 0.5)
    assert len(lead._t) == 1


def test_closed_loop_follows_a_person_walking_ahead_in_its_path_at_their_speed():
    """A passer-by walks at 0.8 m/s 1.2 m ahead of the robot's front, straight in its corridor,
    between it and the followed person (who walks at 1 m/s): the robot follows the passer-by at
    their speed, a time gap behind, rather than standing 0.4 m behind a wall that is not there;
    when the passer-by stops, the robot stops short of them."""
    loop = ControlLoop(ControllerConfig(law="hold", desired_range_m=1.5, limits=DESIGN_LIMITS))  # 2 m/s, as the sim
    front_x = max(X)
    xr, xo, t = 0.0, front_x + 1.2, 0.0
    gaps, speeds = [], []
    for k in range(400):  # 20 s at 20 Hz; the passer-by stops at 12 s
        walker_v = 0.8 if t < 12.0 else 0.0
        xo += walker_v * 0.05
        person_ahead = 4.0 + 1.0 * t - xr
        state = StateInput(t, "tracking", 0.0, person_ahead, 0.0, vz=1.0, capture_stamp=t)
        ranges = person_ranges(xo - xr + 0.2, 0.0)  # the sonar hears the passer-by's front
        sonar = SonarInput(t, P3AT_SONAR_MAX_RANGE_M, tuple(ranges), tuple(X), tuple(Y), tuple(H)) if k % 2 == 0 else sonar
        cmd = loop.step(state, t, sonar=sonar)
        xr += cmd.v_m_s * 0.05
        t += 0.05
        gaps.append(obstacle_clearance(1.0, ranges, X, Y, H, P3AT_SONAR_MAX_RANGE_M))  # as the sonar sees it
        speeds.append(cmd.v_m_s)
    walking = np.array(speeds[160:240])  # 8-12 s: settled behind the walker
    assert walking.mean() == pytest.approx(0.8, abs=0.05)
    # a time gap behind: stop + T u = 0.8 m (the static rule, k (c - stop) = u, hangs back at 1.2 m)
    assert np.mean(gaps[160:240]) == pytest.approx(0.4 + 0.5 * 0.8, abs=0.03)
    assert min(gaps) >= 0.4  # never nearer than the stop distance
    assert abs(speeds[-1]) < 0.01 and gaps[-1] >= 0.4
