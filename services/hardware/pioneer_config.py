"""The Pioneer driver's settings (seconds, SI units): :class:`PioneerConfig`; pioneer.py re-exports it."""
from __future__ import annotations

from dataclasses import dataclass

from shared.platform import SpeedLimits


@dataclass(frozen=True)
class PioneerConfig:
    """Driver settings (seconds, SI units). Defaults follow AriaCoda where it has one."""

    baud: int = 9600
    switch_baud: int = 0  # 0: stay at ``baud``; else HOSTBAUD to this rate after OPEN (serial ports only)
    watchdog_s: float = 0.4
    command_period_s: float = 0.05
    resend_s: float = 1.0
    pulse_s: float = 0.5
    sync_timeout_s: float = 1.0
    sync_attempts: int = 6
    sip_timeout_s: float = 2.0
    reconnect_min_s: float = 0.1
    #: a cable plugged back in is found within this (2 s cost a `follow sim` unplug about 1 s of
    #: following; an attempt on a missing port is one failed open)
    reconnect_max_s: float = 0.5
    enable_motors: bool = True
    #: send SONAR 1 after OPEN: the SIPs then carry the ring's readings (:attr:`PioneerDriver.sonar`)
    sonar: bool = True
    limits: SpeedLimits = SpeedLimits()
    #: start a stop guardian (guard.py) for every connection: it stops the robot when this
    #: process dies without the chance to (SIGKILL, a crash)
    stop_guard: bool = False
    #: the guardian also sends STOP when the driver's heartbeat (one byte per session tick)
    #: pauses this long: the service is stopped or hung (0: only on its death)
    guard_silence_s: float = 0.4
    #: the stop target: a firmware watchdog longer than this draws a warning at connect
    stop_target_s: float = 0.5
