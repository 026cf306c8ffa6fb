"""The ``hold`` law: the person's velocity fed forward holds the distance where the PI trails."""
import math

import pytest

from services.controller import laws
from services.controller.hold import hold_command
from services.controller.law_registry import make_law


def test_feed_forward_matches_the_persons_speed_at_the_set_point():
    v, omega = hold_command(0.0, 1.5, 0.0, target_vx=0.0, target_vz=1.2, desired_range_m=1.5)
    assert v == pytest.approx(1.2) and omega == pytest.approx(0.0)
    v, _ = hold_command(0.0, 1.8, 0.0, target_vz=0.0, desired_range_m=1.5)  # standing 0.3 m too far
    assert v == pytest.approx(1.5 * 0.3)
    v, _ = hold_command(0.0, 1.0, 0.0, target_vz=-0.5, desired_range_m=1.5)  # stepping back, too close
    assert v == pytest.approx(-0.5 - 1.5 * 0.5)


def test_the_turn_is_the_hybrids():
    geo = laws.geometry(0.4, 1.2, 0.3, 1.5)
    _, omega = hold_command(0.4, 1.2, 0.3, desired_range_m=1.5)
    assert omega == pytest.approx(float(laws.omega_hybrid_prose(geo)))


def closed_loop(name, speed=1.0, duration=20.0, dt=1 / 12):
    """The robot starts 1.5 m behind a target walking straight along x at ``speed``; the laws
    get the exact target state and velocity. Returns the mean range error of the last 10 s."""
    law = make_law(name, desired_range_m=1.5)
    xr = yr = th = 0.0
    xt = 1.5
    v = w = integral = 0.0
    errors = []
    for k in range(int(duration / dt)):
        tz = (xt - xr) * math.cos(th) + (0.0 - yr) * math.sin(th)
        tx = (xt - xr) * math.sin(th) - (0.0 - yr) * math.cos(th)
        phi = float(laws.wrap(th))  # target heading 0
        geo = law.geometry(tx, tz, phi)
        vx, vz = speed * math.sin(th), speed * math.cos(th)  # the target's velocity, base-aligned frame
        v_raw, w_raw = law(tx, tz, phi, integral, vx, vz, 0.0)
        integral = laws.integrate(integral, geo.range_error_m, dt, v_raw, laws.DESIGN_LIMITS)
        v, w = (float(a) for a in laws.limit(v_raw, w_raw, v, w, dt, laws.DESIGN_LIMITS))
        xr += v * math.cos(th) * dt
        yr += v * math.sin(th) * dt
        th += w * dt
        xt += speed * dt
        if k * dt >= duration - 10.0:
            errors.append(float(geo.range_error_m))
    return sum(errors) / len(errors)


def test_hold_keeps_the_distance_where_the_thesis_pi_trails():
    """The issue's finding: the PI (eq. 3.6.7) trails a straight walk; hold does not."""
    assert abs(closed_loop("hold")) < 0.02
    assert closed_loop("hybrid") > 0.1
