"""The fixed-rate loop's step: stale, lost, invalid input, limits, config; and PTU aiming."""
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.controller.loop import ControllerConfig, ControlLoop, StateInput
from services.controller.ptu import PtuAim, PtuConfig
from shared import config as configlib


def state(stamp, status="tracking", tx=0.0, tz=2.0, phi=0.0, capture=None):
    return StateInput(stamp, status, tx, tz, phi, capture_stamp=stamp - 0.1 if capture is None else capture)


def test_tracks_then_zero_when_stale_and_capture_stamp_is_inherited():
    loop = ControlLoop(ControllerConfig(law="p2p"))
    s = state(10.0)
    cmds = [loop.step(s, 10.0 + k * 0.05) for k in range(6)]  # ages 0 .. 0.25 s
    assert all(c.reason == "track" and c.capture_stamp == pytest.approx(9.9) for c in cmds)
    assert cmds[-1].v_m_s > cmds[0].v_m_s > 0  # accelerating within the limit
    stale = loop.step(s, 10.35)
    assert (stale.reason, stale.v_m_s, stale.omega_rad_s) == ("stale", 0.0, 0.0)
    assert loop.step(None, 10.4).reason == "stale"


def up_to_speed(loop):
    """Two seconds of tracking a target 3 m ahead: (the next tick's time, the last command)."""
    t = 0.0
    for _ in range(40):
        cmd = loop.step(state(t, tz=3.0), t)
        t += 0.05
    assert cmd.v_m_s == pytest.approx(loop.config.limits.v_max_m_s)  # at the (safe default) limit
    return t, cmd


def test_lost_target_ramps_down_within_the_deceleration_limit():
    loop = ControlLoop(ControllerConfig(law="p2p"))
    t, cmd = up_to_speed(loop)
    reasons, speeds = [], [cmd.v_m_s]
    for _ in range(40):
        cmd = loop.step(state(t, status="lost"), t)
        reasons.append(cmd.reason)
        speeds.append(cmd.v_m_s)
        t += 0.05
    assert reasons[0] == "ramp" and reasons[-1] == "lost" and speeds[-1] == 0.0
    decel = loop.config.limits.decel_m_s2 * 0.05
    assert all(0 <= a - b <= decel + 1e-9 for a, b in zip(speeds, speeds[1:]))


def test_blind_state_is_zero_at_once_not_a_ramp():
    loop = ControlLoop(ControllerConfig(law="p2p"))
    t, _ = up_to_speed(loop)
    blind = loop.step(state(t, status="blind", tz=3.0), t)
    assert (blind.reason, blind.v_m_s, blind.omega_rad_s) == ("blind", 0.0, 0.0)
    assert loop.integral == 0.0 and loop.counters["blind"] == 1
    # following resumes from standstill, within the acceleration limit
    again = loop.step(state(t + 0.05, tz=3.0), t + 0.05)
    assert again.reason == "track" and 0.0 < again.v_m_s <= loop.config.limits.accel_m_s2 * 0.05 + 1e-9


def test_invalid_input_and_backward_time_command_zero():
    loop = ControlLoop()
    loop.step(state(5.0), 5.0)
    assert loop.step(state(5.0, tx=math.nan), 5.05).reason == "invalid"
    assert loop.step(state(9.0), 5.1).reason == "invalid"  # stamped in the future
    assert loop.step(state(5.1, status="confused"), 5.1).reason == "invalid"
    assert loop.step(state(5.1), 4.0).reason == "invalid"  # the clock went backwards
    assert loop.step(state(5.2), math.inf).reason == "invalid"
    cmd = loop.step(state(5.25), 5.25)
    assert cmd.reason == "track" and math.isfinite(cmd.v_m_s)


@pytest.mark.parametrize("law", ["hold", "p2p", "fov"])
def test_a_person_behind_the_base_is_turned_toward_in_place(law):
    """tz < 0: the person seen with the PTU turned past 90 deg. Forward drives away from them,
    back drives into them: the robot slows to a stand within its limits and turns toward them
    (until session 17 such a state was invalid: zero, the robot turned away from nobody)."""
    loop = ControlLoop(ControllerConfig(law=law))
    t, _ = up_to_speed(loop) if law == "p2p" else (0.0, None)
    cmds = []
    for _ in range(60):  # 2.5 m behind, to the right
        cmds.append(loop.step(state(t, tx=1.0, tz=-2.3), t))
        t += 0.05
    assert all(c.reason == "track" for c in cmds) and loop.counters["behind"] == 60
    assert cmds[-1].v_m_s == 0.0 and cmds[-1].omega_rad_s < 0.0  # standing, turning right, toward them
    decel = loop.config.limits.decel_m_s2 * 0.05
    assert all(abs(a.v_m_s) - abs(b.v_m_s) <= decel + 1e-9 for a, b in zip(cmds, cmds[1:]))


def test_config_section():
    cfg = configlib.section(ControllerConfig, {"law": "fov", "rate_hz": 30, "desired_range_m": 1.2,
                                               "gains": {"k2": 2.0}, "limits": {"accel_m_s2": 1.0}}, "controller")
    assert (cfg.law, cfg.rate_hz, cfg.desired_range_m, cfg.gains.k2, cfg.limits.accel_m_s2) == ("fov", 30.0, 1.2, 2.0, 1.0)
    for bad in ({"law": "zigzag"}, {"rate_hz": 0}, {"gains": {"k9": 1}}, {"stale_after_s": -1}, {"desired_range_m": 99}):
        with pytest.raises(configlib.ConfigError):
            configlib.section(ControllerConfig, bad, "controller")


values = st.floats(allow_nan=True, allow_infinity=True)
steps = st.lists(
    st.tuples(
        st.floats(-0.1, 0.5),  # clock step (may go backwards)
        st.floats(-1.0, 1.0),  # state age
        st.sampled_from(["tracking", "predicting", "lost", "bogus"]),
        values, st.floats(-5, 30), values, st.booleans(),
    ),
    min_size=1, max_size=60,
)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(["p2p", "direction", "hybrid", "hybrid-printed", "fov"]), steps)
def test_commands_are_finite_and_within_speed_and_acceleration_limits(law, sequence):
    loop = ControlLoop(ControllerConfig(law=law))
    lim = loop.config.limits
    now, prev, prev_now = 100.0, (0.0, 0.0), None
    for clock_step, age, status, tx, tz, phi, missing in sequence:
        now += clock_step
        s = None if missing else StateInput(now - age, status, tx, tz, phi)
        cmd = loop.step(s, now)
        assert math.isfinite(cmd.v_m_s) and math.isfinite(cmd.omega_rad_s)
        assert -lim.v_reverse_max_m_s <= cmd.v_m_s <= lim.v_max_m_s and abs(cmd.omega_rad_s) <= lim.omega_max_rad_s
        if cmd.reason in ("stale", "invalid"):
            # the safety stop: zero at once (stale data means zero velocity)
            assert cmd.v_m_s == 0.0 and cmd.omega_rad_s == 0.0
        else:
            dt = 1 / loop.config.rate_hz if prev_now is None else min(now - prev_now, 2 / loop.config.rate_hz)
            assert abs(cmd.v_m_s - prev[0]) <= max(lim.accel_m_s2, lim.decel_m_s2) * dt + 1e-9
            assert abs(cmd.omega_rad_s - prev[1]) <= lim.angular_accel_rad_s2 * dt + 1e-9
        if prev_now is None or now >= prev_now:  # the loop's reference clock only moves forward
            prev_now = now
        prev = (cmd.v_m_s, cmd.omega_rad_s)


def test_ptu_setpoint_is_frame_angle_plus_centroid_error_clipped_with_deadband():
    aim = PtuAim(PtuConfig())
    sp = aim.from_centroid(0.3, 0.1, 0.05, -0.02)
    assert (sp.pan_rad, sp.tilt_rad, sp.source) == (pytest.approx(0.35), pytest.approx(0.08), "centroid")
    small = aim.from_centroid(0.35, 0.08, 0.001, 0.0)  # inside the deadband: hold
    assert small.pan_rad == pytest.approx(0.35)
    far = aim.from_centroid(2.7, 0.0, 0.5, 2.0)
    assert far.pan_rad == pytest.approx(math.radians(159)) and far.tilt_rad == pytest.approx(math.radians(31))
    assert aim.from_centroid(math.nan, 0, 0, 0) is None
    sp = aim.from_bearing(-1.0, 1.0)  # predicted target 45 deg left
    assert sp.pan_rad == pytest.approx(math.pi / 4) and sp.source == "tracker"
    assert aim.from_bearing(math.inf, 1.0) is None


def test_ptu_setpoint_takes_off_the_robots_turn_since_the_frame():
    """The pan is relative to the base: a robot that turned 0.2 rad left since the frame's capture
    needs the pan 0.2 rad further right to look where the frame saw the person."""
    aim = PtuAim(PtuConfig())
    sp = aim.from_centroid(0.3, 0.1, 0.05, -0.02, base_turn=0.2)
    assert (sp.pan_rad, sp.tilt_rad) == (pytest.approx(0.15), pytest.approx(0.08))
    assert aim.from_centroid(0.3, 0.1, 0.05, -0.02, base_turn=math.nan) is None
    with pytest.raises(ValueError):
        PtuConfig(speed_rad_s=0.0).validate()


def test_a_pursued_loss_drives_on_the_coasted_prediction_within_every_limit():
    """While the search pursues, a lost state with a coasted estimate is followed like a
    prediction (reason pursue), the safety limits included; without pursue, or without an
    estimate (tz 0), it ramps down as before."""
    loop = ControlLoop(ControllerConfig(law="hold"))
    t, cmd = up_to_speed(loop)
    coasted = lambda t, tz=3.0: StateInput(t, "lost", 0.0, tz, 0.0, vx=0.0, vz=1.0, capture_stamp=t - 0.1)  # noqa: E731
    pursued = [loop.step(coasted(t + k * 0.05), t + k * 0.05, pursue=True) for k in range(10)]
    assert {c.reason for c in pursued} == {"pursue"} and all(c.v_m_s > 0.5 for c in pursued)
    # a coasted person inside the safe distance (0.85 m, standing): the robot stands (it backs
    # away only from a measured person)
    near = ControlLoop(ControllerConfig(law="hold"))
    stop = [near.step(StateInput(k * 0.05, "lost", 0.0, 0.85, 0.0, capture_stamp=0.0), k * 0.05, pursue=True) for k in range(40)]
    assert stop[-1].reason == "pursue" and stop[-1].v_m_s == 0.0 and all(c.v_m_s >= 0.0 for c in stop)
    t += 0.5
    no_estimate = loop.step(coasted(t, tz=0.0), t, pursue=True)
    assert no_estimate.reason == "ramp" and no_estimate.v_m_s < pursued[-1].v_m_s
    t += 0.05
    assert loop.step(coasted(t), t, pursue=False).reason == "ramp"


def test_the_robot_backs_away_from_a_measured_person_but_only_stands_on_a_prediction():
    """Inside the safe distance: a measurement (``track``) backs the robot away; a coasted
    prediction (``predict``) at the same place at most stops it."""
    for status, backs in (("tracking", True), ("predicting", False)):
        loop = ControlLoop(ControllerConfig(law="hold"))
        cmds = [loop.step(state(k * 0.05, status=status, tz=0.5), k * 0.05) for k in range(40)]
        if backs:
            assert min(c.v_m_s for c in cmds) < -0.1
        else:
            assert all(c.v_m_s >= 0.0 for c in cmds) and cmds[-1].v_m_s == 0.0
