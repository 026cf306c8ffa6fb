"""The emulator cores without I/O: protocol state machines, kinematics, watchdog."""
import math

import pytest

from services.hardware import arcos, odometry
from services.hardware.emulators import PioneerEmulator, PtuEmulator


def bodies(data: bytes) -> list[bytes]:
    return arcos.PacketReader(arcos.server_body_fault).feed(data)


def opened(**kw) -> PioneerEmulator:
    robot = PioneerEmulator(**kw)
    for n in (arcos.SYNC0, arcos.SYNC1, arcos.SYNC2, arcos.OPEN):
        robot.feed(arcos.command(n))
    robot.poll_output()
    return robot


def sips(robot: PioneerEmulator) -> list[arcos.RawSip]:
    return [arcos.parse_sip(b) for b in bodies(robot.poll_output()) if b[0] in arcos.SIP_TYPES]


def test_handshake_echoes_and_names_the_subclass():
    robot = PioneerEmulator(subclass="p3at-sh")
    robot.feed(arcos.command(arcos.SYNC0))
    assert robot.poll_output() == bytes.fromhex("FA FB 03 00 00 00")
    robot.feed(arcos.command(arcos.SYNC1))
    assert bodies(robot.poll_output()) == [b"\x01"]
    robot.feed(arcos.command(arcos.SYNC2))
    assert arcos.parse_sync2(bodies(robot.poll_output())[0]) == ("follow-emulator", "Pioneer", "p3at-sh")
    assert not robot.is_open
    robot.feed(arcos.command(arcos.OPEN))
    robot.advance(0.35)
    assert robot.is_open and len(sips(robot)) == 3


def test_out_of_order_sync_restarts():
    robot = PioneerEmulator()
    robot.feed(arcos.command(arcos.SYNC0) + arcos.command(arcos.SYNC2))  # SYNC1 skipped
    robot.poll_output()
    assert robot.sync_state == 0
    robot.feed(arcos.command(arcos.OPEN))
    robot.advance(0.5)
    assert not robot.is_open and robot.poll_output() == b""


def test_still_open_ignores_sync_and_keeps_streaming_until_close():
    robot = opened()
    robot.feed(arcos.command(arcos.SYNC0))  # a new client; PULSE to an open robot
    robot.advance(0.25)
    out = bodies(robot.poll_output())
    assert out and all(b[0] in arcos.SIP_TYPES for b in out)
    robot.feed(arcos.command(arcos.CLOSE))
    robot.advance(0.5)
    assert not robot.is_open and robot.poll_output() == b""


def test_acceleration_limited_unicycle():
    robot = opened(trans_accel_m_s2=1.0, rot_accel_rad_s2=2.0)
    robot.feed(arcos.command(arcos.ENABLE, 1) + arcos.command(arcos.VEL, 500) + arcos.command(arcos.RVEL, 30))
    robot.advance(0.2)
    assert robot.v_m_s == pytest.approx(0.2) and robot.omega_rad_s == pytest.approx(0.4)
    robot.advance(1.0)
    assert robot.v_m_s == pytest.approx(0.5) and robot.omega_rad_s == pytest.approx(math.radians(30))
    assert robot.x_m > 0 and robot.y_m > 0 and robot.theta_rad > 0  # counter-clockwise, REP-103
    last = sips(robot)[-1]
    assert last.left_vel < last.right_vel  # turning left: right wheel faster


def test_straight_line_distance_matches_trapezoid():
    robot = opened(trans_accel_m_s2=0.5)
    robot.feed(arcos.command(arcos.ENABLE, 1) + arcos.command(arcos.VEL, 500))
    for _ in range(150):
        robot.advance(0.01)
        robot.feed(arcos.command(arcos.PULSE))
    # 1 s ramping to 0.5 m/s (0.25 m), then 0.5 s at 0.5 m/s (0.25 m)
    assert robot.x_m == pytest.approx(0.5, abs=1e-6) and robot.y_m == pytest.approx(0.0)


def test_motors_disabled_or_estop_pressed_means_no_motion():
    robot = opened()
    robot.feed(arcos.command(arcos.VEL, 500))
    robot.advance(1.0)
    assert robot.x_m == 0.0  # never enabled
    assert not any(s.motors_enabled for s in sips(robot))
    robot.feed(arcos.command(arcos.ENABLE, 1))
    robot.estop_pressed = True
    robot.advance(0.5)
    assert robot.x_m == 0.0
    pressed = sips(robot)
    assert len(pressed) == 5 and all(s.estop and s.motors_enabled and not s.moving for s in pressed)


def test_stop_decelerates_e_stop_halts():
    robot = opened(trans_accel_m_s2=1.0)
    robot.feed(arcos.command(arcos.ENABLE, 1) + arcos.command(arcos.VEL, 800))
    robot.advance(1.0)
    robot.feed(arcos.command(arcos.STOP))
    robot.advance(0.3)
    assert robot.v_m_s == pytest.approx(0.5) and robot.motors_enabled
    robot.feed(arcos.command(arcos.E_STOP))
    assert robot.v_m_s == 0.0


def test_vel2_sets_wheel_speeds():
    robot = opened(trans_accel_m_s2=10.0, rot_accel_rad_s2=100.0)
    robot.feed(arcos.command(arcos.ENABLE, 1) + arcos.vel2_command(10, 20))  # 200 and 400 mm/s
    robot.advance(0.5)
    assert robot.left_m_s == pytest.approx(0.2) and robot.right_m_s == pytest.approx(0.4)


def test_firmware_watchdog_stops_and_resumes():
    robot = opened(watchdog_s=2.0, trans_accel_m_s2=5.0)
    robot.feed(arcos.command(arcos.ENABLE, 1) + arcos.command(arcos.VEL, 300))
    robot.advance(1.9)
    assert robot.v_m_s == pytest.approx(0.3) and not robot.watchdog_tripped
    robot.advance(0.3)
    assert robot.watchdog_tripped and robot.target_v_m_s == 0.0
    robot.advance(0.5)
    assert robot.v_m_s == 0.0
    robot.feed(arcos.command(arcos.VEL, 200))
    robot.advance(0.5)
    assert not robot.watchdog_tripped and robot.v_m_s == pytest.approx(0.2)


def test_sip_encodes_pose_flags_and_sensors():
    robot = opened(subclass="p3at")
    robot.set_pose(1.5, -0.75, math.radians(135))
    robot.battery_v = 11.9
    robot.stall_right = True
    robot.front_bumpers = 0b00100
    robot.feed(arcos.command(arcos.SONAR, 1))
    robot.sonar_ranges_mm = [1000 + 100 * i for i in range(16)]
    robot.advance(0.1)
    [sip] = sips(robot)
    state = odometry.sip_state(sip, odometry.Odometer(arcos.params_for("p3at")))
    assert state.x_m == pytest.approx(1.5, abs=0.001) and state.y_m == pytest.approx(-0.75, abs=0.001)
    assert state.theta_rad == pytest.approx(math.radians(135), abs=0.002)
    assert state.battery_v == pytest.approx(11.9)
    assert state.stall_right and not state.stall_left and state.front_bumpers == 0b00100
    assert sip.sonars == [(0, 1000), (8, 1800), (1, 1100), (9, 1900)]  # fired at 0.04 and 0.08 s
    assert not state.motors_enabled


def test_noise_into_the_robot_is_counted_not_obeyed():
    robot = opened()
    bad = bytearray(arcos.command(arcos.ENABLE, 1))
    bad[-1] ^= 1
    robot.feed(b"\x00\xFA\xFB\x05" + bytes(bad) + b"garbage")
    assert not robot.motors_enabled and robot.rejected_packets >= 1


# ---------------------------------------------------------------------------- PTU


def ptu_reply(ptu: PtuEmulator, text: str) -> str:
    ptu.feed(text.encode() + b" ")
    return ptu.poll_output().decode()


def test_ptu_echo_verbose_then_terse():
    ptu = PtuEmulator(pan_resolution_arcsec=92.5714)
    assert ptu_reply(ptu, "PR") == "PR * 92.5714 seconds arc per position\r\n"
    ptu_reply(ptu, "ED")
    ptu_reply(ptu, "FT")
    assert ptu_reply(ptu, "PR") == "* 92.5714\r\n"
    assert ptu_reply(ptu, "TR") == "* 185.1428\r\n"
    assert ptu_reply(ptu, "pn") == "* -3090\r\n"  # case does not matter
    assert ptu_reply(ptu, "TX") == "* 604\r\n"


def test_ptu_limits_errors_and_rate_limited_motion():
    ptu = PtuEmulator(speed_counts_s=1000)
    ptu_reply(ptu, "ED"), ptu_reply(ptu, "FT")
    assert ptu_reply(ptu, "PP4000") == "! Maximum\r\n"
    assert ptu_reply(ptu, "TP-1000") == "! Minimum\r\n"
    assert ptu_reply(ptu, "QQ") == "! Illegal command\r\n"
    assert ptu_reply(ptu, "PS-5") == "! Value\r\n"
    assert ptu_reply(ptu, "PP2000") == "*\r\n"
    ptu.advance(0.5)
    assert ptu_reply(ptu, "PP") == "* 500\r\n"
    ptu.advance(2.0)
    assert ptu.pan_rad == pytest.approx(2000 * 185.1428 / 3600 * math.pi / 180)
    ptu_reply(ptu, "LD")
    assert ptu_reply(ptu, "PP4000") == "*\r\n"  # limits off: the unit obeys


def test_ptu_slaved_mode_waits_for_await():
    ptu = PtuEmulator(speed_counts_s=2000)
    ptu_reply(ptu, "ED"), ptu_reply(ptu, "FT"), ptu_reply(ptu, "S")
    ptu_reply(ptu, "PP1000"), ptu_reply(ptu, "TP-500")
    ptu.advance(1.0)
    assert ptu.pan_rad == 0.0
    assert ptu_reply(ptu, "A") == ""  # '*' only once the move is done
    ptu.advance(0.6)
    assert ptu.poll_output() == b"*\r\n"
    assert ptu.tilt.position == -500


def test_ptu_velocity_mode_and_halt():
    ptu = PtuEmulator()
    ptu_reply(ptu, "ED"), ptu_reply(ptu, "FT"), ptu_reply(ptu, "CV")
    ptu_reply(ptu, "PS-400")
    ptu.advance(0.5)
    assert ptu.pan.position == pytest.approx(-200)
    ptu_reply(ptu, "H")
    ptu.advance(0.5)
    assert ptu.pan.position == pytest.approx(-200)


def test_ptu_garbage_gets_an_error_line_not_a_crash():
    ptu = PtuEmulator()
    ptu.feed(bytes(range(256)) + b" ")
    out = ptu.poll_output()
    assert out.count(b"! Illegal command") >= 1


def test_sonar_is_silent_until_enabled_then_hears_people_and_walls():
    from services.hardware.sonar_world import SonarWorld

    robot = opened()
    robot.sonar_world = SonarWorld(circles=[(1.245 + 0.25, 0.0, 0.25)], segments=[(-2.0, -5.0, -2.0, 5.0)])
    robot.advance(0.5)
    assert all(not sip.sonars for sip in sips(robot))  # SONAR 1 not sent yet
    robot.feed(arcos.command(arcos.SONAR, 1))
    robot.advance(0.64)  # two full cycles of the ring
    latest = {}
    for sip in sips(robot):
        latest.update(dict(sip.sonars))
    assert sorted(latest) == list(range(16))
    # a person 1.0 m ahead of the front transducers 3 and 4 (x = 0.245 m on the base)
    assert latest[3] == pytest.approx(1000, abs=15) and latest[4] == pytest.approx(1000, abs=15)
    assert latest[0] == latest[7] == 4335  # the side-facing ones hear nothing
    # the wall 2 m behind the base centre: the rear transducers 11 and 12 (x = -0.241 m, +-170 deg)
    assert latest[11] == pytest.approx(1000 * (2.0 - 0.241), abs=15)  # its beam's ray at 180 deg meets it square
    robot.feed(arcos.command(arcos.SONAR, 0))
    robot.advance(0.3)
    assert all(not sip.sonars for sip in sips(robot))
