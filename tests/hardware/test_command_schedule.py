"""services/hardware/command_schedule.py: the host watchdog, VEL + RVEL or PULSE, the keep-alive."""
import pytest

from services.hardware import arcos
from services.hardware.command_schedule import CommandSchedule, firmware_watchdog_note
from shared.platform import SpeedLimits


def schedule(**kw) -> CommandSchedule:
    return CommandSchedule(**{"limits": SpeedLimits(), "watchdog_s": 0.4, "resend_s": 1.0, "pulse_s": 0.5, **kw})


def test_a_fresh_command_is_sent_once_then_kept_alive_and_resent():
    s = schedule()
    assert s.want(0.3, 0.0, now=10.0) == (0.3, 0.0)
    data, fired = s.tick(10.0)
    assert data == arcos.velocity_commands(0.3, 0.0) and not fired and not s.watchdog_stopped
    s.sent(10.0)
    s.want(0.3, 0.0, now=10.3)
    assert s.tick(10.3) == (b"", False)  # unchanged, nothing due
    s.want(0.3, 0.0, now=10.6)
    assert s.tick(10.6) == (arcos.command(arcos.PULSE), False)  # 0.6 s of silence > pulse_s
    s.sent(10.6)
    s.want(0.3, 0.0, now=11.05)
    assert s.tick(11.05)[0] == arcos.velocity_commands(0.3, 0.0)  # resend_s passed


def test_the_host_watchdog_zeroes_a_stale_command_once():
    s = schedule()
    s.want(0.5, 0.2, now=0.0)
    s.tick(0.0)
    assert s.wait_s(0.1, 0.05) == 0.05 and s.wait_s(0.39, 0.05) == pytest.approx(0.011)  # wakes when it expires
    data, fired = s.tick(0.41)
    assert data == arcos.velocity_commands(0.0, 0.0) and fired and s.watchdog_stopped and s.watchdog_stops == 1
    assert s.tick(0.45) == (b"", False) and s.watchdog_stops == 1  # said once
    s.want(0.1, 0.0, now=0.5)
    assert s.tick(0.5)[0] == arcos.velocity_commands(0.1, 0.0) and not s.watchdog_stopped


def test_clamping_stop_zero_and_a_new_link():
    s = schedule(limits=SpeedLimits(v_max_m_s=0.5))
    assert s.want(2.0, 0.0, now=0.0) == (0.5, 0.0) and s.clamped_commands == 1
    s.stopped()
    assert s.watchdog_stopped and s.sent_velocity == (0.0, 0.0) and s.wanted_stamp is None
    assert s.tick(0.1) == (b"", False)  # STOP said it: no watchdog warning, no VEL 0 again
    s.new_link()
    assert s.tick(0.2)[0] == arcos.velocity_commands(0.0, 0.0)  # a new robot hears the set-point
    s.want(0.2, 0.0, now=0.3)
    s.zero()
    assert s.wanted == (0.0, 0.0) and s.wanted_stamp is None


def test_keep_alive_within_a_short_firmware_watchdog():
    s = schedule()
    s.keep_alive_within(0.6)
    assert s.pulse_s == pytest.approx(0.2)
    s.keep_alive_within(2.0)
    assert s.pulse_s == 0.5  # never rarer than configured
    s.keep_alive_within(0.0)
    assert s.pulse_s == 0.5
    assert firmware_watchdog_note(0, 0.5, 0.5)[0] and "off" in firmware_watchdog_note(0, 0.5, 0.5)[1]
    assert firmware_watchdog_note(2000, 0.5, 0.5) == (True, firmware_watchdog_note(2000, 0.5, 0.5)[1])
    assert "2000 ms, longer than the 0.5 s stop target" in firmware_watchdog_note(2000, 0.5, 0.5)[1]
    assert firmware_watchdog_note(400, 0.5, 0.13) == (False, "firmware watchdog 400 ms (keep-alive every 0.13 s)")
