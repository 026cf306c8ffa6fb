"""The person's trail (services/controller/trail.py) and the loop's turn along it."""
import math

import pytest

from services.controller.loop import ControllerConfig, ControlLoop, StateInput
from services.controller.trail import Trail, TrailConfig, pursuit_omega


def test_points_closer_than_the_spacing_or_not_finite_are_not_kept_and_old_ones_expire():
    trail = Trail(TrailConfig(lookahead_m=0.5, spacing_m=0.1, max_age_s=2.0))
    trail.add(0.0, 1.0, 0.0)
    trail.add(0.1, 1.05, 0.0)  # 5 cm on: the same breadcrumb
    trail.add(0.2, math.nan, 0.0)
    assert len(trail) == 1
    trail.add(0.3, 1.2, 0.0)
    trail.add(2.5, 1.4, 0.0)  # the first two are older than 2 s now
    assert len(trail) == 1


def test_the_aim_is_the_oldest_point_ahead_beyond_the_lookahead_and_passed_points_are_dropped():
    trail = Trail(TrailConfig(lookahead_m=0.7))
    for k, x in enumerate((-0.5, 0.3, 1.0, 1.5)):  # one behind the robot, one nearer than the lookahead
        trail.add(0.1 * k, x, 0.5)
    x, y = trail.aim(0.0, 0.0, 0.0)
    assert (x, y) == pytest.approx((1.0, 0.5))
    assert len(trail) == 2
    # a robot at (1.0, -0.5) facing +y has (1.0, 0.5) 1 m straight ahead
    assert trail.aim(1.0, -0.5, math.pi / 2) == pytest.approx((1.0, 0.0))
    # moved on to (0.8, 0): (1.0, 0.5) is nearer than the lookahead and goes; (1.5, 0.5) is the aim
    assert trail.aim(0.8, 0.0, 0.0) == pytest.approx((0.7, 0.5)) and len(trail) == 1
    assert Trail(TrailConfig(lookahead_m=0.7)).aim(0.0, 0.0, 0.0) is None


def test_pure_pursuit_turns_toward_the_point_with_curvature_2y_over_d2():
    assert pursuit_omega(1.0, 1.0, 1.0) == pytest.approx(1.0)  # kappa = 2 * 1 / 2
    assert pursuit_omega(1.0, 1.0, -1.0) == pytest.approx(-1.0)
    assert pursuit_omega(1.0, 2.0, 0.0) == 0.0 and pursuit_omega(1.0, 0.0, 0.0) == 0.0


def _turn(config: ControllerConfig, aim, status="tracking", tx=0.0):
    loop = ControlLoop(config)
    cmd = None
    for k in range(40):  # let the acceleration limits settle
        cmd = loop.step(StateInput(0.05 * k, status, tx, 2.5, 0.0, 0.0, 1.0, 0.0, 0.05 * k), 0.05 * k, aim=aim)
    return cmd.omega_rad_s


def test_the_loop_steers_along_the_trail_only_when_on_tracked_and_the_person_is_ahead():
    on = ControllerConfig(trail=TrailConfig(lookahead_m=0.7))
    assert _turn(ControllerConfig(), (1.0, 0.5)) == pytest.approx(0.0, abs=1e-6)  # off: the law's (straight ahead)
    assert _turn(on, (1.0, 0.5)) > 0.3  # along the trail, to the left
    assert _turn(on, (1.0, 0.5), status="predicting") == pytest.approx(0.0, abs=1e-6)  # never on a prediction
    # the person 45 deg to the right: beyond max_bearing the law turns toward them, whatever the trail
    assert _turn(on, (1.0, 0.5), tx=2.5) == pytest.approx(_turn(ControllerConfig(), None, tx=2.5))


def test_config_refuses_bad_trail_settings():
    for bad in (dict(lookahead_m=-1.0), dict(spacing_m=0.0), dict(max_age_s=math.inf), dict(max_bearing_rad=math.nan)):
        with pytest.raises(ValueError):
            TrailConfig(**bad).validate()
