"""Control laws (thesis 3.6): signs, the hybrid weighting, closed-loop behaviour, limits."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.controller import laws
from services.controller.law_registry import LAW_NAMES, make_law


def test_geometry_of_a_target_ahead_left_facing_like_the_robot():
    g = laws.geometry(-0.5, 1.0, 0.0)
    assert g.alpha_rad == pytest.approx(math.atan2(0.5, 1.0))  # pan left to centre it
    assert g.cross_track_m == pytest.approx(-0.5)  # the robot is right of the target's line
    assert g.along_m == pytest.approx(1.0) and g.theta_rad == 0.0
    assert g.yaw_rad == pytest.approx(g.alpha_rad)  # the centred camera sees it turned right


def test_each_law_turns_the_physically_right_way():
    left_target = laws.geometry(-0.5, 1.0, 0.0)
    assert laws.omega_p2p(left_target) > 0  # towards the target
    assert laws.omega_direction(left_target) > 0  # back onto the target's line (to the left)
    # robot on the target's line but heading 30 deg left of the target's heading: turn right
    a = math.radians(30)
    on_line = laws.geometry(math.sin(a), math.cos(a), a)  # target 1 m along its own heading (-30 deg)
    assert on_line.cross_track_m == pytest.approx(0.0, abs=1e-12)
    assert laws.omega_direction(on_line) == pytest.approx(-3.0 * a)
    # too far: forward; too close: backward (eq. 3.6.7)
    assert laws.v_pi(laws.geometry(0.0, 1.5, 0.0), 0.0) == pytest.approx(0.75)
    assert laws.v_pi(laws.geometry(0.0, 0.8, 0.0), 0.0) < 0
    # the integral (figure 3.24's tau_i Ts / (z - 1)) adds 0.075 m/s per metre-second
    assert laws.v_pi(laws.geometry(0.0, 1.0, 0.0), 2.0) == pytest.approx(0.15)


def test_hybrid_weightings_are_the_printed_and_the_prose_reading_of_eq_3_6_14():
    g = laws.geometry(-0.3, 1.0, 0.2)
    w = float(laws.hybrid_weight(g))
    w1, w2 = laws.omega_p2p(g), laws.omega_direction(g)
    assert laws.omega_hybrid_printed(g) == pytest.approx(w * w1 + (1 - w) * w2)
    assert laws.omega_hybrid_prose(g) == pytest.approx((1 - w) * w1 + w * w2)
    assert laws.LAWS["hybrid"] is laws.LAWS["hybrid-prose"]
    # beyond phi_max the weight saturates at 1
    assert laws.hybrid_weight(laws.geometry(0.0, 1.0, math.radians(80))) == 1.0


def test_unknown_law_is_refused():
    with pytest.raises(ValueError, match="unknown control law"):
        make_law("zigzag")


def closed_loop(law, target, heading_rad, duration, dt=1 / 12):
    """Noise-free kinematic loop with the PTU centred: the target (x, y, psi, speed) walks
    straight along psi; the robot starts at the origin heading ``heading_rad``. Returns the
    final Geometry and the largest bearing |alpha| seen on the way."""
    xt, yt, psi, vt = target
    xr = yr = v = w = integral = 0.0
    th = heading_rad
    largest_bearing = 0.0
    for _ in range(int(duration / dt)):
        dx, dy = xt - xr, yt - yr
        tz = dx * math.cos(th) + dy * math.sin(th)
        tx = dx * math.sin(th) - dy * math.cos(th)
        phi = laws.wrap(th - psi)
        g = law.geometry(tx, tz, phi)
        largest_bearing = max(largest_bearing, abs(float(g.alpha_rad)))
        # the target's ground velocity in the base-aligned frame (what the ctrv tracker reports)
        vx, vz = -vt * math.sin(psi - th), vt * math.cos(psi - th)
        v_raw, w_raw = law(tx, tz, phi, integral, vx, vz, 0.0)
        integral = laws.integrate(integral, g.range_error_m, dt, v_raw)
        v, w = (float(a) for a in laws.limit(v_raw, w_raw, v, w, dt, laws.DESIGN_LIMITS))  # the thesis's platform
        xr += v * math.cos(th) * dt
        yr += v * math.sin(th) * dt
        th = float(laws.wrap(th + w * dt))
        xt += vt * math.cos(psi) * dt
        yt += vt * math.sin(psi) * dt
    return g, largest_bearing


@pytest.mark.parametrize("name", LAW_NAMES)
def test_every_law_settles_behind_a_straight_walking_target(name):
    # figure 3.28/3.32/3.33's disturbance: the target 0.5 m too far and 0.5 m to the right,
    # walking straight at 1 m/s, the platform turned 45 deg away
    g, _ = closed_loop(make_law(name), (1.5, -0.5, 0.0, 1.0), math.radians(45), 20.0)
    # 1 m/s under a PI with a slow integral: some lag remains, but bounded and behind
    assert abs(float(g.range_error_m)) < 0.7
    assert abs(float(g.cross_track_m)) < 0.1 and abs(float(g.theta_rad)) < math.radians(5)


def after_a_left_turn(gains):
    """The `follow sim` turn scenario's moment of failure: the target has just turned 90 deg
    left and walks north at 1 m/s along x = 1.5 m; the robot, at the origin heading east, is
    1.5 m to the left of that line. Direction-based law. Returns the largest bearing |alpha|
    seen and the final (cross-track, theta, range error)."""
    g, largest_bearing = closed_loop(make_law("direction", gains), (1.5, 0.3, math.pi / 2, 1.0), 0.0, 12.0)
    return largest_bearing, float(g.cross_track_m), float(g.theta_rad), float(g.range_error_m)


def test_bounded_approach_angle_rejoins_the_line_where_eq_3_6_11_as_printed_turns_away():
    bearing, cross, theta, range_error = after_a_left_turn(laws.Gains())
    assert bearing < math.radians(70)  # the person stays well inside the PTU's reach
    assert abs(cross) < 0.05 and abs(theta) < math.radians(3) and abs(range_error) < 0.7
    # the linear law saturates towards the wrong side and ends up with the person behind it
    bearing, cross, theta, range_error = after_a_left_turn(laws.Gains(approach_max_rad=math.inf))
    assert bearing > math.radians(120) and range_error > 3.0


def test_bounded_approach_equals_eq_3_6_11_near_the_line_and_saturates_far_from_it():
    printed = laws.Gains(approach_max_rad=math.inf)
    near = laws.geometry(0.02, 1.0, 0.01)
    assert laws.omega_direction(near) == pytest.approx(laws.omega_direction(near, printed), rel=1e-3)
    # far off the line the heading reference is the approach angle (90 deg) and no more:
    # heading straight at the line (theta = -90 deg, robot left of it) asks for no turn at all
    a = math.radians(-90)
    x, y = _base_position(cross=50.0, along=1.0, theta=a)
    far = laws.geometry(-y, x, a)  # base-aligned camera frame: tx = -y (right), tz = x
    assert far.cross_track_m == pytest.approx(50.0)
    assert abs(float(laws.omega_direction(far))) < 0.02
    with pytest.raises(ValueError):
        laws.Gains(approach_max_rad=0.0).validate()


def _base_position(cross, along, theta):
    """Target position (x forward, y left) in the robot's base frame when the robot stands
    ``along`` behind and ``cross`` to the left of the target's line, heading theta relative
    to the target's heading."""
    psi = -theta  # target heading in the base frame
    hx, hy = math.cos(psi), math.sin(psi)
    nx, ny = -hy, hx  # the target's left
    return along * hx - cross * nx, along * hy - cross * ny


limits = laws.DEFAULT_LIMITS
speeds = st.floats(-limits.v_reverse_max_m_s, limits.v_max_m_s)
turns = st.floats(-limits.omega_max_rad_s, limits.omega_max_rad_s)
anything = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=300)
@given(anything, anything, speeds, turns, st.floats(0.0, 0.2))
def test_limit_is_finite_and_within_speed_and_acceleration(v, w, v_prev, w_prev, dt):
    out_v, out_w = (float(a) for a in laws.limit(v, w, v_prev, w_prev, dt))
    assert math.isfinite(out_v) and math.isfinite(out_w)
    assert -limits.v_reverse_max_m_s <= out_v <= limits.v_max_m_s
    assert abs(out_w) <= limits.omega_max_rad_s
    assert abs(out_v - v_prev) <= max(limits.accel_m_s2, limits.decel_m_s2) * dt + 1e-9
    assert abs(out_w - w_prev) <= limits.angular_accel_rad_s2 * dt + 1e-9


@settings(max_examples=200)
@given(st.sampled_from(LAW_NAMES), st.floats(-50, 50), st.floats(0.01, 50), st.floats(-10, 10),
       st.floats(-1e3, 1e3), st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))
def test_every_law_gives_finite_raw_commands(name, tx, tz, phi, integral, vx, vz, om):
    v, w = make_law(name)(tx, tz, phi, integral, vx, vz, om)
    assert np.isfinite(v) and np.isfinite(w)
