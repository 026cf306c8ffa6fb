"""services/hardware/sip_intake.py: SIP bodies into the driver's state, refusals counted, odometry per robot."""
import logging

import pytest

from services.hardware import arcos
from services.hardware.sip_intake import SipIntake
from services.hardware.sonar import SonarRing


def _body(xpos=0, sonars=()) -> bytes:
    sip = arcos.RawSip(moving=False, xpos=xpos, ypos=0, thpos=0, left_vel=100, right_vel=100, battery_decivolts=128,
                       stall_bumpers=0, control=0, flags=1, compass=0, sonars=list(sonars))
    return arcos.build_sip(sip)[3:-2]  # the body: without the header, the count byte and the checksum


def _intake(subclass="p3at-sh") -> SipIntake:
    intake = SipIntake("test", SonarRing())
    intake.robot(arcos.params_for(subclass))
    intake.new_session()
    return intake


def test_a_sip_becomes_the_state_with_its_sonar_readings():
    intake = _intake()
    state = intake.take(_body(xpos=500, sonars=[(3, 1200)]), now=7.0, rejected_before=0)
    assert state is intake.state and intake.sips == 1 and intake.rejected == 0
    assert state.x_m == pytest.approx(0.5) and state.v_m_s == pytest.approx(0.1)
    assert intake.sonar.ranges_m[3] == pytest.approx(1.2) and intake.sonar.readings == 1


def test_a_sip_that_does_not_decode_is_refused_counted_and_logged(caplog):
    intake = _intake()
    good = intake.take(_body(xpos=100), now=1.0, rejected_before=0)
    with caplog.at_level(logging.WARNING, logger="follow.hardware.pioneer"):
        assert intake.take(_body(xpos=200)[:10], now=2.0, rejected_before=4) is None
    assert intake.state is good and intake.sips == 1 and intake.rejected == 1
    assert "rejected SIP (5 rejected so far)" in caplog.text


def test_readings_of_transducers_the_ring_lacks_are_refused_and_logged(caplog):
    intake = _intake()
    with caplog.at_level(logging.WARNING, logger="follow.hardware.pioneer"):
        assert intake.take(_body(sonars=[(2, 900), (20, 900)]), now=1.0, rejected_before=0) is not None
    assert intake.sonar.refused == 1 and intake.sonar.readings == 1
    assert "transducers the P3-AT does not have" in caplog.text


def test_the_same_robot_continues_its_odometry_another_starts_afresh():
    intake = _intake("p3at-sh")
    intake.take(_body(xpos=1000), now=1.0, rejected_before=0)
    intake.robot(arcos.params_for("p3at-sh"))  # a reconnection to the same robot, which reset its position
    intake.new_session()
    assert intake.take(_body(xpos=0), now=2.0, rejected_before=0).x_m == pytest.approx(1.0)
    intake.robot(arcos.params_for("p3at"))  # another robot: its own odometry from its own position
    intake.new_session()
    assert intake.take(_body(xpos=1000), now=3.0, rejected_before=0).x_m == pytest.approx(0.465)
