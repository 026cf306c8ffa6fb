"""The SIP in SI units: odometry that continues across the 15-bit wrap and across sessions, and "still".

Pure code (no I/O). The driver (``pioneer.py``) feeds every SIP through one
:class:`Odometer` for the life of the process and calls :meth:`Odometer.new_session` at
every connection.

Why sessions: ARCOS peers differ in what OPEN does to the position. Some keep the
encoder position across connections; others (an independent ARCOS simulator, and ARIA's
model of a new connection) start at 0 on every OPEN. Taking the shortest 15-bit step from
the old session's last raw position, as within a session, made x snap back to 0 after a
reconnect, or jump by 15.24 m (0x8000 x 0.465 mm) when the old position was far from 0.
So the driver assumes nothing: the pose continues from the last one of the old session,
and increments come from the new session's first SIP. What a robot did while the link
was down (up to the firmware watchdog's stop) is not in the odometry: a drift, never a
jump (docs/hardware.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from services.hardware import arcos
from shared.geometry import wrap_angle

#: |wheel speed| and |v| at or below this count as standing still (VelConv is 1 mm/s; real
#: encoders jitter by a few units at rest)
STILL_SPEED_M_S = 0.005
#: |omega| at or below this counts as not turning (the rotvel field has 0.1 deg/s units;
#: 1 mm/s of wheel difference is 0.0017 rad/s on a P3-AT)
STILL_OMEGA_RAD_S = 0.01


def compose_pose(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """a (+) b: the pose b, given in frame a, expressed in a's parent frame (SE(2))."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]


def invert_pose(a: tuple[float, float, float]) -> tuple[float, float, float]:
    """The pose whose composition with ``a`` is the identity."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return -c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2]


@dataclass
class Odometer:
    """Continuous odometry in metres and radians from the SIP's raw positions.

    Within a session: the first SIP's raw position is read as a signed 15-bit number (so a
    robot a little behind its origin does not appear 15 km away); every later SIP adds the
    shortest modular step from the previous raw value (like p2os' PositionChange), so the
    position keeps counting across the 0x8000 wrap. That gives the session's raw pose
    ``r`` (the robot's own frame for this connection).

    Across sessions: the reported pose is ``anchor (+) r``. The first session's anchor is
    the identity (the pose is what the robot reports); at the first SIP of every later
    session the anchor becomes ``last (+) r0^-1``, so the pose continues from ``last``
    whatever the robot did to its position on OPEN.
    """

    params: arcos.RobotParams
    sessions: int = 0  # sessions that have delivered a SIP
    _raw: tuple[int, int] | None = None  # previous raw (xpos, ypos) in this session
    _x_units: int = 0
    _y_units: int = 0
    _anchor: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _last: tuple[float, float, float] | None = None  # the last pose reported

    @staticmethod
    def _step(previous: int, current: int) -> int:
        delta = (current - previous) & 0x7FFF
        return delta - 0x8000 if delta >= 0x4000 else delta

    @staticmethod
    def _signed15(value: int) -> int:
        return value - 0x8000 if value >= 0x4000 else value

    def new_session(self) -> None:
        """A new connection: its first SIP re-anchors the pose (see the class docstring)."""
        self._raw = None

    def update(self, sip: arcos.RawSip) -> tuple[float, float, float]:
        """(x_m, y_m, theta_rad) after this SIP; theta wrapped to [-pi, pi)."""
        first = self._raw is None
        if first:
            self._x_units, self._y_units = self._signed15(sip.xpos), self._signed15(sip.ypos)
        else:
            self._x_units += self._step(self._raw[0], sip.xpos)
            self._y_units += self._step(self._raw[1], sip.ypos)
        self._raw = (sip.xpos, sip.ypos)
        scale = self.params.dist_conv / 1000.0
        raw = (self._x_units * scale, self._y_units * scale, sip.thpos * self.params.angle_conv)
        if first:
            self.sessions += 1
            if self._last is not None:
                self._anchor = compose_pose(self._last, invert_pose(raw))
        x, y, theta = compose_pose(self._anchor, raw)
        self._last = (x, y, wrap_angle(theta))
        return self._last


@dataclass(frozen=True)
class SipState:
    """A SIP in SI units, with the continuous odometry: what the driver hands upward.

    ``moving`` is the SIP's type byte (0x33); peers differ (one always sends 0x32), so
    nothing decides on it: :func:`is_still` reads the wheel speeds instead.
    """

    x_m: float
    y_m: float
    theta_rad: float
    left_m_s: float
    right_m_s: float
    v_m_s: float
    omega_rad_s: float
    battery_v: float
    stall_left: bool
    stall_right: bool
    front_bumpers: int
    rear_bumpers: int
    motors_enabled: bool
    estop: bool
    moving: bool

    @property
    def stalled(self) -> bool:
        return self.stall_left or self.stall_right

    @property
    def bumpers(self) -> int:
        """Front bumpers in bits 8-14, rear in bits 0-6 (any set bit = a bumper pressed)."""
        return (self.front_bumpers << 8) | self.rear_bumpers


def is_still(state: SipState) -> bool:
    """Standing still by what the wheels report: both wheel speeds, v and omega near zero
    (:data:`STILL_SPEED_M_S`, :data:`STILL_OMEGA_RAD_S`). The type byte is not asked."""
    speeds = (state.left_m_s, state.right_m_s, state.v_m_s)
    return all(abs(s) <= STILL_SPEED_M_S for s in speeds) and abs(state.omega_rad_s) <= STILL_OMEGA_RAD_S


def sip_state(sip: arcos.RawSip, odometer: Odometer) -> SipState:
    """Convert a raw SIP to SI units. Yaw rate from the wheels: (r - l) / 2 * DiffConv,
    or the optional rotational-velocity field (0.1 deg/s) when the SIP carries it."""
    p = odometer.params
    x, y, theta = odometer.update(sip)
    left = sip.left_vel * p.vel_conv / 1000.0
    right = sip.right_vel * p.vel_conv / 1000.0
    if sip.rotvel_deci_deg_s is not None:
        omega = math.radians(sip.rotvel_deci_deg_s / 10.0)
    else:
        omega = (right - left) * 1000.0 / 2.0 * p.diff_conv
    battery = sip.battery_x10 / 10.0 if sip.battery_x10 else sip.battery_decivolts / 10.0
    return SipState(
        x_m=x,
        y_m=y,
        theta_rad=theta,
        left_m_s=left,
        right_m_s=right,
        v_m_s=(left + right) / 2.0,
        omega_rad_s=omega,
        battery_v=battery,
        stall_left=sip.left_stall,
        stall_right=sip.right_stall,
        front_bumpers=sip.front_bumpers,
        rear_bumpers=sip.rear_bumpers,
        motors_enabled=sip.motors_enabled,
        estop=sip.estop,
        moving=sip.moving,
    )
