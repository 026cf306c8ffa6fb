"""The walking-person scenarios: speeds, headings, continuity, determinism."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from services.sim.scenarios import SCENARIOS, WALKING_FORWARD, Scenario, ScenarioError


def track(scenario: Scenario, duration: float = 40.0, dt: float = 0.02):
    states = [scenario.state(t) for t in np.arange(0.0, duration, dt)]
    return states, np.array([[s.path_x_m, s.path_y_m, s.path_heading_rad, s.speed_m_s, s.yaw_rate_rad_s,
                              s.x_m, s.y_m, s.heading_rad, s.vx_m_s, s.vy_m_s] for s in states])


@pytest.fixture(scope="module", params=SCENARIOS)
def walked(request):
    scenario = Scenario(request.param, speed_m_s=0.9, seed=5, horizon_s=60.0)
    return scenario, *track(scenario)


@pytest.fixture(scope="module", params=WALKING_FORWARD)
def walked_forward(request):
    scenario = Scenario(request.param, speed_m_s=0.9, seed=5, horizon_s=60.0)
    return scenario, *track(scenario)


def test_starts_from_standing_at_the_start_pose_and_reaches_the_speed(walked_forward):
    scenario, states, a = walked_forward
    assert states[0].speed_m_s == 0.0 and (states[0].path_x_m, states[0].path_y_m) == (0.0, 0.0)
    assert a[:, 3].max() == pytest.approx(0.9, abs=1e-6)
    assert np.all(a[:, 3] >= 0.0) and np.all(a[:, 3] <= 0.9 + 1e-9)


def test_path_is_continuous_and_moves_at_the_stated_speed(walked):
    scenario, states, a = walked
    dt = 0.02
    step = np.hypot(np.diff(a[:, 0]), np.diff(a[:, 1]))
    np.testing.assert_allclose(step / dt, 0.5 * (a[1:, 3] + a[:-1, 3]), atol=0.02)
    assert np.all(np.abs(np.diff(a[:, 2])) < 2.0 * dt + 1e-9)  # heading never jumps (|yaw rate| < 2 rad/s)
    integrated = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:, 4] + a[:-1, 4]) * dt)])
    np.testing.assert_allclose(a[:, 2] - a[0, 2], integrated, atol=0.02)  # yaw rate is the heading's rate


def test_velocity_points_along_the_heading(walked_forward):
    scenario, states, a = walked_forward
    np.testing.assert_allclose(a[:, 8], a[:, 3] * np.cos(a[:, 2]), atol=1e-9)
    np.testing.assert_allclose(a[:, 9], a[:, 3] * np.sin(a[:, 2]), atol=1e-9)


def test_torso_sways_a_little_about_the_path(walked):
    scenario, states, a = walked
    offset = np.hypot(a[:, 5] - a[:, 0], a[:, 6] - a[:, 1])
    yaw = np.abs(a[:, 7] - a[:, 2])
    assert 0.015 < offset.max() <= 0.025 + 1e-9
    assert math.radians(2.0) < yaw.max() <= math.radians(3.0) + 1e-9
    still = a[:, 3] == 0.0
    assert np.all(offset[still] < 1e-9)


def test_deterministic_given_seed_and_seed_matters():
    a = track(Scenario("zigzag", 1.0, seed=1), 30)[1]
    b = track(Scenario("zigzag", 1.0, seed=1), 30)[1]
    c = track(Scenario("zigzag", 1.0, seed=2), 30)[1]
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1


def test_shapes():
    # straight: along the start heading.
    s = Scenario("straight", 1.0, start=(1.0, 2.0, math.pi / 2)).state(20.0)
    assert s.path_x_m == pytest.approx(1.0, abs=1e-9) and s.path_y_m == pytest.approx(2.0 + 19.5, abs=0.01)
    # circle: 3 m radius about (0, 3), heading advances by speed / radius.
    _, a = track(Scenario("circle", 0.8), 60)
    np.testing.assert_allclose(np.hypot(a[:, 0], a[:, 1] - 3.0), 3.0, atol=0.01)
    np.testing.assert_allclose(a[100:, 4], 0.8 / 3.0, atol=1e-9)
    # turn: after a few segments the heading is always 0 or +90 deg.
    _, a = track(Scenario("turn", 1.0), 60)
    headings = np.degrees(a[:, 2])
    assert headings.max() == pytest.approx(90.0, abs=0.5) and headings.min() == pytest.approx(0.0, abs=0.5)
    assert a[-1, 0] > 15 and a[-1, 1] > 10  # a staircase to the north-east
    # figure8: comes back near the start and turns both ways; heading stays bounded.
    sc = Scenario("figure8", 1.0)
    _, a = track(sc, 2 * 2 * math.pi * 2.5 / 1.0 + 0.5)
    assert a[:, 4].max() > 0.35 and a[:, 4].min() < -0.35
    assert np.hypot(a[-1, 0], a[-1, 1]) < 1.0
    # zigzag: swings +-35 deg about the start heading.
    _, a = track(Scenario("zigzag", 1.0), 60)
    assert np.degrees(a[:, 2]).max() == pytest.approx(35.0, abs=0.5)
    assert np.degrees(a[:, 2]).min() == pytest.approx(-35.0, abs=0.5)
    # stop-go: stands still for at least a second several times.
    _, a = track(Scenario("stop-go", 1.0), 60)
    still = a[:, 3] < 1e-9
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], still[50:].astype(int), [0]]))))[::2]
    assert len(runs) >= 4 and runs.min() * 0.02 >= 1.0


def test_speed_scales_the_path_not_its_shape():
    slow, fast = Scenario("circle", 0.5), Scenario("circle", 1.0)
    for d in (5.0, 10.0):
        a, b = slow.state(0.5 + d / 0.5), fast.state(0.5 + d / 1.0)  # the 1 s ramp covers v/2
        assert (a.path_x_m, a.path_y_m) == pytest.approx((b.path_x_m, b.path_y_m), abs=0.02)


def test_after_the_horizon_the_person_stands():
    sc = Scenario("straight", 1.0, horizon_s=10.0)
    s = sc.state(50.0)
    assert sc.horizon_s >= 10.0 and s.speed_m_s == 0.0 and s.path_x_m == pytest.approx(sc.state(sc.horizon_s).path_x_m)


@pytest.mark.parametrize("kwargs", [dict(name="moonwalk"), dict(speed_m_s=0.0), dict(speed_m_s=-1.0), dict(speed_m_s=9.0),
                                    dict(speed_m_s=float("nan")), dict(start=(0.0, float("inf"), 0.0)), dict(horizon_s=-1.0)])
def test_bad_parameters_are_refused(kwargs):
    with pytest.raises(ScenarioError):
        Scenario(**kwargs)


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(SCENARIOS), speed=st.floats(0.05, 2.5), seed=st.integers(0, 2**31), t=st.floats(0.0, 70.0))
def test_any_scenario_speed_and_seed_gives_a_sane_walk(name, speed, seed, t):
    scenario = Scenario(name, speed, seed=seed, horizon_s=60.0)
    a, b = scenario.state(t), scenario.state(t + 0.01)
    values = [getattr(a, f) for f in a.__dataclass_fields__]
    assert all(math.isfinite(v) for v in values)
    assert 0.0 <= a.speed_m_s <= (speed if name in WALKING_FORWARD else speed + 2.6) + 1e-9
    step_bound = speed * 0.01 + 1e-9 if name in WALKING_FORWARD else max(a.speed_m_s, b.speed_m_s) * 0.01 + 1e-3
    assert math.hypot(b.path_x_m - a.path_x_m, b.path_y_m - a.path_y_m) <= step_bound
    assert abs(b.path_heading_rad - a.path_heading_rad) <= 0.02  # |yaw rate| < 2 rad/s
    assert math.hypot(a.x_m - a.path_x_m, a.y_m - a.path_y_m) <= 0.025 + 1e-9


def test_approach_stops_then_steps_back_toward_the_robot_still_facing_away():
    from services.sim.scenarios import Scenario

    sc = Scenario("approach", 1.0, 0)
    stopped, backed = sc.state(8.0), sc.state(11.0)
    assert stopped.speed_m_s == 0.0
    assert stopped.x_m - backed.x_m == pytest.approx(1.1, abs=0.15)  # 0.5 m/s for 2.5 s, ramps included
    assert abs(backed.heading_rad) < 0.1 and abs(backed.y_m) < 0.05  # the back still faces the robot
    assert sc.state(14.0).x_m > backed.x_m + 0.5  # and walks on


def test_escape_sidesteps_about_60_deg_of_bearing_within_a_second_and_walks_on():
    from services.sim.scenarios import ESCAPE_FIRST_S, Scenario

    for speed in (1.0, 1.5):
        sc = Scenario("escape", speed, 0)
        before, after = sc.state(ESCAPE_FIRST_S), sc.state(ESCAPE_FIRST_S + 1.0)
        # a robot 1.5 m behind that drove on at the person's speed meanwhile
        robot_x = before.x_m - 1.5 + speed * 1.0
        bearing = math.degrees(math.atan2(after.y_m - before.y_m, after.x_m - robot_x))
        assert bearing >= 59.0
        assert abs(after.heading_rad) < 0.1  # a sidestep: still facing the walking direction
        later = sc.state(ESCAPE_FIRST_S + 4.0)
        assert later.x_m - after.x_m == pytest.approx(3 * speed, abs=0.1) and later.y_m == pytest.approx(after.y_m, abs=0.05)
