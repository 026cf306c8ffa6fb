"""The Pioneer driver's SIP intake: a framed SIP body into the latest :class:`SipState` and sonar ranges.

Pure code (no I/O, no asyncio): the driver (pioneer.py) hands every SIP its reader frames
to :meth:`SipIntake.take`, which decodes it (``arcos.parse_sip``), continues the odometry
(odometry.py: one :class:`~services.hardware.odometry.Odometer` for the life of the
process, a fresh one only for a different robot) and files the sonar readings. A SIP that
does not decode is refused, counted and logged; it never raises.
"""
from __future__ import annotations

import logging

from services.hardware import arcos, odometry
from services.hardware.odometry import SipState
from services.hardware.sonar import SonarRing, readings_m as sonar_readings_m

log = logging.getLogger("follow.hardware.pioneer")


class SipIntake:
    """SIPs from one robot (``params``, set at every handshake by :meth:`robot`) into ``state``.

    Counters: ``sips`` taken, ``rejected`` (framed well but did not decode).
    """

    def __init__(self, port: str, sonar: SonarRing) -> None:
        self.port = port
        self.sonar = sonar
        self.params: arcos.RobotParams | None = None
        self.state: SipState | None = None
        self.sips = 0
        self.rejected = 0
        self._odometer: odometry.Odometer | None = None

    def robot(self, params: arcos.RobotParams) -> None:
        """The robot the handshake found: the same one continues its odometry, another starts afresh."""
        if self.params is not None and params != self.params:
            self._odometer = None
        self.params = params
        if self._odometer is None:
            self._odometer = odometry.Odometer(params)

    def new_session(self) -> None:
        """A new connection: the pose continues, whatever OPEN does to the robot's position."""
        self._odometer.new_session()

    def take(self, body: bytes, now: float, rejected_before: int) -> SipState | None:
        """The SIP ``body`` received at ``now`` (monotonic clock) as the new ``state``; None
        when it does not decode (counted; the log line adds it to the driver's
        ``rejected_before`` refusals of every kind)."""
        try:
            raw = arcos.parse_sip(body)
            state = odometry.sip_state(raw, self._odometer)
        except arcos.PacketError as error:
            self.rejected += 1
            log.warning("pioneer %s: rejected SIP (%d rejected so far): %s", self.port, rejected_before + 1, error)
            return None
        self.state = state
        self.sips += 1
        if raw.sonars and self.sonar.update(sonar_readings_m(raw.sonars, self.params.range_conv), now):
            log.warning("pioneer %s: sonar readings for transducers the P3-AT does not have: %s", self.port, raw.sonars)
        return state
