"""What the Pioneer driver writes at each tick: the host watchdog, then VEL + RVEL or PULSE. Pure.

The driver (pioneer.py) owns the port and the clock; this class owns the decisions:

- :meth:`CommandSchedule.want` is a fresh velocity command (clamped to ``limits``);
  :meth:`zero` forgets it without counting as fresh (stale input).
- **Host watchdog**: at a tick more than ``watchdog_s`` after the last fresh command the
  wanted velocity becomes zero (``watchdog_stopped``, counted once in ``watchdog_stops``),
  independently of the firmware's own watchdog (about 2 s).
- Each tick sends VEL (mm/s) + RVEL (deg/s) when the velocity to send changed or
  ``resend_s`` passed since it was last sent, else PULSE when nothing at all was sent for
  ``pulse_s`` (AriaCoda's keep-alive; the driver shortens ``pulse_s`` below a third of a
  short firmware watchdog).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from services.hardware import arcos
from shared.platform import SpeedLimits


@dataclass
class CommandSchedule:
    """The writer's state (times in seconds of the driver's monotonic clock)."""

    limits: SpeedLimits
    watchdog_s: float
    resend_s: float
    pulse_s: float
    watchdog_stopped: bool = True  # nothing commanded yet
    watchdog_stops: int = 0
    clamped_commands: int = 0
    wanted: tuple[float, float] = (0.0, 0.0)
    wanted_stamp: Optional[float] = None  # when the last fresh command came
    sent_velocity: Optional[tuple[float, float]] = None  # None: unknown to the robot (a new link)
    last_velocity_t: float = 0.0
    last_send_t: float = field(default=0.0)
    base_pulse_s: float = field(init=False)

    def __post_init__(self) -> None:
        self.base_pulse_s = self.pulse_s

    def want(self, v_m_s: float, omega_rad_s: float, now: float) -> tuple[float, float]:
        """A fresh command; returns it after clamping (counted in ``clamped_commands``)."""
        v, w, clamped = self.limits.clamp(float(v_m_s), float(omega_rad_s))
        if clamped:
            self.clamped_commands += 1
        self.wanted, self.wanted_stamp = (v, w), now
        return v, w

    def zero(self) -> None:
        """Zero velocity now, without counting as a fresh command."""
        self.wanted, self.wanted_stamp = (0.0, 0.0), None

    def stopped(self) -> None:
        """STOP or E_STOP went out: the robot was told zero on purpose (no watchdog warning follows)."""
        self.zero()
        self.watchdog_stopped = True
        self.sent_velocity = (0.0, 0.0)

    def new_link(self) -> None:
        """A new connection: the robot's set-point is unknown, the next tick sends one."""
        self.sent_velocity = None

    def keep_alive_within(self, firmware_watchdog_s: float) -> None:
        """Every command resets the firmware watchdog: PULSE well inside it (a third), never
        less often than the configured ``pulse_s`` (0: the watchdog is off)."""
        if firmware_watchdog_s > 0:
            self.pulse_s = min(self.base_pulse_s, firmware_watchdog_s / 3.0)

    def sent(self, now: float) -> None:
        """Some packet went out at ``now`` (it resets the firmware watchdog like a PULSE)."""
        self.last_send_t = now

    def wait_s(self, now: float, period_s: float) -> float:
        """Time to the next tick: ``period_s``, or sooner when the host watchdog expires first
        (a silent controller is stopped ``watchdog_s`` after its last command, not a tick later)."""
        if self.wanted_stamp is not None and not self.watchdog_stopped:
            return min(period_s, max(0.001, self.wanted_stamp + self.watchdog_s + 0.001 - now))
        return period_s

    def tick(self, now: float) -> tuple[bytes, bool]:
        """(bytes to send now, possibly empty; whether the host watchdog fired at this tick)."""
        fired = False
        if self.wanted_stamp is not None and now - self.wanted_stamp <= self.watchdog_s:
            velocity = self.wanted
            self.watchdog_stopped = False
        else:
            velocity = (0.0, 0.0)
            if not self.watchdog_stopped:
                self.watchdog_stopped = fired = True
                self.watchdog_stops += 1
        if velocity != self.sent_velocity or now - self.last_velocity_t > self.resend_s:
            self.sent_velocity, self.last_velocity_t = velocity, now
            return arcos.velocity_commands(*velocity), fired
        if now - self.last_send_t > self.pulse_s:
            return arcos.command(arcos.PULSE), fired
        return b"", fired


def firmware_watchdog_note(watchdog_ms: int, stop_target_s: float, pulse_s: float) -> tuple[bool, str]:
    """What to say about the firmware watchdog the CONFIG packet reports: (a warning?, the text)."""
    watchdog_s = watchdog_ms / 1000.0
    if watchdog_ms <= 0:
        return True, ("the firmware watchdog is off (WatchDog 0): an unplugged cable leaves the robot driving at its "
                      "last set-point until it hits something; set WatchDog (ms) with ARCOScf")
    if watchdog_s > stop_target_s:
        return True, (f"firmware watchdog {watchdog_ms} ms, longer than the {stop_target_s:.1f} s stop target: an "
                      f"unplugged serial cable leaves the robot driving at its last set-point for {watchdog_s:.1f} s. "
                      "Lower the FLASH parameter WatchDog with ARCOScf (e.g. 400 ms: the driver then sends a command "
                      "at least every third of it)")
    return False, f"firmware watchdog {watchdog_ms} ms (keep-alive every {pulse_s:.2f} s)"
