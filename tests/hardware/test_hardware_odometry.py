"""services/hardware/odometry.py: the 15-bit unwrap, re-anchoring at every session, "still"."""
import math

import pytest

from services.hardware import arcos, odometry


def _sip(xpos=0, ypos=0, thpos=0, left=0, right=0, rotvel=None) -> arcos.RawSip:
    return arcos.RawSip(moving=False, xpos=xpos & 0x7FFF, ypos=ypos & 0x7FFF, thpos=thpos, left_vel=left, right_vel=right,
                        battery_decivolts=128, stall_bumpers=0, control=0, flags=1, compass=0, sonars=[],
                        rotvel_deci_deg_s=rotvel)


def _units(metres: float, params) -> int:
    return round(metres * 1000.0 / params.dist_conv)


def test_odometer_unwraps_across_0x8000():
    odo = odometry.Odometer(arcos.params_for("p3at-sh"))
    xs = []
    for raw in (16000, 20000, 30000, 32700, 200, 5000):  # forward through the wrap
        x, _, _ = odo.update(_sip(xpos=raw))
        xs.append(x)
    assert xs == pytest.approx([16.0, 20.0, 30.0, 32.7, 32.968, 37.768])
    x, _, _ = odo.update(_sip(xpos=32000))  # and backward again
    assert x == pytest.approx(32.0)


def test_first_session_reports_the_robots_own_pose():
    p = arcos.params_for("p3at")
    odo = odometry.Odometer(p)
    x, y, theta = odo.update(_sip(xpos=_units(1.5, p), ypos=-_units(0.5, p), thpos=1024))
    assert (x, y) == pytest.approx((1.5, -0.5), abs=0.001) and theta == pytest.approx(math.pi / 2, abs=0.002)
    assert odo.sessions == 1


@pytest.mark.parametrize("old_x_m", [0.26, 8.25], ids=["snapped-back-to-0", "jumped-15.24-m"])
def test_a_robot_that_resets_on_open_does_not_move_the_pose(old_x_m):
    """The two jumps issue 16 saw: after 0.26 m x snapped back to 0; after 8.25 m it jumped
    forward by 15.24 m (0x8000 x 0.465 mm). Re-anchored, the pose continues."""
    p = arcos.params_for("p3at")
    odo = odometry.Odometer(p)
    for step in range(1, 11):
        last = odo.update(_sip(xpos=_units(old_x_m * step / 10, p)))
    odo.new_session()
    assert odo.update(_sip(xpos=0, thpos=0)) == pytest.approx(last, abs=1e-9)
    x, y, _ = odo.update(_sip(xpos=_units(0.1, p)))
    assert (x, y) == pytest.approx((old_x_m + 0.1, 0.0), abs=0.001)
    assert odo.sessions == 2


def test_a_robot_that_keeps_its_position_continues_too():
    p = arcos.params_for("p3at-sh")
    odo = odometry.Odometer(p)
    odo.update(_sip(xpos=1000, ypos=2000, thpos=512))
    last = odo.update(_sip(xpos=1100, ypos=2100, thpos=512))
    odo.new_session()
    assert odo.update(_sip(xpos=1100, ypos=2100, thpos=512)) == pytest.approx(last, abs=1e-9)
    x, y, theta = odo.update(_sip(xpos=1200, ypos=2200, thpos=512))
    assert (x, y) == pytest.approx((1.2, 2.2), abs=1e-9) and theta == pytest.approx(math.pi / 4, abs=0.002)


def test_increments_of_a_new_session_turn_with_the_old_heading():
    """A reset robot reports heading 0 at OPEN; its forward motion is along the pose's
    heading before the reconnect, and its turns add to it."""
    p = arcos.params_for("p3at-sh")
    odo = odometry.Odometer(p)
    odo.update(_sip(xpos=500, ypos=0, thpos=1024))  # at (0.5, 0), facing +y
    odo.new_session()
    odo.update(_sip())
    x, y, theta = odo.update(_sip(xpos=300))  # 0.3 m forward in the new session's frame
    assert (x, y) == pytest.approx((0.5, 0.3), abs=1e-6) and theta == pytest.approx(math.pi / 2, abs=0.002)
    _, _, theta = odo.update(_sip(xpos=300, thpos=2048))  # half a turn more
    assert theta == pytest.approx(-math.pi / 2, abs=0.002)


def test_pose_composition_round_trips():
    a = (1.0, -2.0, 0.7)
    b = (0.3, 0.4, -1.2)
    c = odometry.compose_pose(odometry.invert_pose(a), odometry.compose_pose(a, b))
    assert c == pytest.approx(b)
    assert odometry.compose_pose(a, odometry.invert_pose(a)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_is_still_reads_the_wheels_not_the_type_byte():
    p = arcos.params_for("p3at")
    odo = odometry.Odometer(p)
    moving_as_0x32 = odometry.sip_state(_sip(left=300, right=300), odo)
    assert not moving_as_0x32.moving and not odometry.is_still(moving_as_0x32)
    assert odometry.is_still(odometry.sip_state(_sip(left=3, right=-2), odo))  # encoder jitter at rest
    assert not odometry.is_still(odometry.sip_state(_sip(left=-100, right=100), odo))  # turning in place: v = 0
    assert not odometry.is_still(odometry.sip_state(_sip(rotvel=50), odo))  # 5 deg/s from the rotvel field
    standing = odometry.sip_state(_sip(), odo)
    assert odometry.is_still(standing)
