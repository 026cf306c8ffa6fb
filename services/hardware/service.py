"""The hardware service: bus in (velocity, PTU set-points), drivers, bus out (odometry, status, PTU state).

Subscribes ``controller/cmd_vel`` (VelocityCommand) and ``controller/ptu`` (PtuCommand);
publishes ``hardware/odom`` (Odometry), ``hardware/status`` (PlatformStatus) and, with
``sonar`` (default true), ``hardware/sonar`` (Sonar: the ring's latest ranges) on
every SIP (and once a second while the robot is unreachable), ``hardware/ptu_state``
(PtuState) at ``ptu_rate_hz``.

Config section ``[hardware]`` (:class:`HardwareConfig`): ``pioneer_port`` and
``ptu_port`` (a device path, a pyserial URL, or ``"none"``/empty to run without that
device), ``baud``, ``switch_baud`` (HOSTBAUD after OPEN; 0 = stay), ``ptu_baud``, ``watchdog_s`` (host watchdog, default 0.4 s: a command is stale well before the 0.5 s stop target, so a silent controller's stop lands inside it),
``limits`` (``v_max_m_s``, ``v_reverse_max_m_s``, ``omega_max_rad_s``: shared.platform.SpeedLimits), ``ptu_rate_hz``,
``pan_sign``/``tilt_sign``, ``stop_guard`` (default true: a guardian process stops the robot
when this service dies, even by SIGKILL; services/hardware/guard.py) and
``stop_guard_silence_s`` (0.4 s: it also stops the robot when this service stops running,
e.g. SIGSTOP; 0 turns that off).

A velocity command whose stamp is older than ``watchdog_s`` (or more than 1 s in the
future) is stale: counted, and the driver commands zero. No fresh command within
``watchdog_s`` -> the driver's own watchdog commands zero (``watchdog_stopped``). The
controller's liveliness token vanishing (its process died) -> zero at once
(``controller_gone_stops``).
"""
from __future__ import annotations

import asyncio
import contextlib
import time

import msgspec

from services.hardware import arcos
from services.hardware.odometry import SipState
from services.hardware.pioneer import PioneerConfig, PioneerDriver
from services.hardware.ptu_d46 import PtuD46, PtuError, PtuLinkError
from shared.backoff import Backoff
from services.hardware.sonar import SonarRing
from shared.messages import Odometry, PlatformStatus, PtuCommand, PtuState, Sonar, VelocityCommand, header, now
from shared.platform import SpeedLimits

FUTURE_TOLERANCE_S = 1.0
#: the SipState fields an Odometry message carries, under the same names
ODOMETRY_FIELDS = ("x_m", "y_m", "theta_rad", "v_m_s", "omega_rad_s", "left_m_s", "right_m_s")
#: the SipState fields a PlatformStatus carries once a SIP came, under the same names
STATUS_FIELDS = ("battery_v", "motors_enabled", "estop", "stall_left", "stall_right", "bumpers")
#: the PTU's reconnection schedule (shared/backoff.py)
PTU_RECONNECT_FIRST_S = 0.1
PTU_RECONNECT_MAX_S = 2.0


class HardwareConfig(msgspec.Struct, forbid_unknown_fields=True):
    """``[hardware]``: the serial ports and their drivers' settings (the module docstring says what each key does)."""

    pioneer_port: str = "none"
    ptu_port: str = "none"
    baud: int = 9600
    switch_baud: int = 0  # 0: stay at baud; 38400 is what the P3-AT parameters ask for
    ptu_baud: int = 9600
    watchdog_s: float = 0.4  # inside the 0.5 s stop target, with room for scheduling delays
    ptu_rate_hz: float = 10.0
    pan_sign: int = 1
    tilt_sign: int = 1
    #: a stop guardian process per connection (guard.py): STOP when this service dies
    stop_guard: bool = True
    #: ... and when the driver's heartbeat pauses this long (SIGSTOP, a hang; 0: off)
    stop_guard_silence_s: float = 0.4
    #: enable the sonar ring (SONAR 1) and publish its ranges on hardware/sonar
    sonar: bool = True
    limits: SpeedLimits = msgspec.field(default_factory=SpeedLimits)

    def validate(self) -> None:
        if not 0.05 <= self.watchdog_s <= 10.0:
            raise ValueError(f"watchdog_s {self.watchdog_s} outside 0.05..10 s")
        if not 0.5 <= self.ptu_rate_hz <= 50.0:
            raise ValueError(f"ptu_rate_hz {self.ptu_rate_hz} outside 0.5..50")
        if self.switch_baud and self.switch_baud not in arcos.HOSTBAUD_CODES:
            raise ValueError(f"switch_baud {self.switch_baud}: choose 0 or one of {sorted(arcos.HOSTBAUD_CODES)}")
        if self.stop_guard_silence_s != 0 and not 0.15 <= self.stop_guard_silence_s <= 5.0:
            raise ValueError(f"stop_guard_silence_s {self.stop_guard_silence_s}: 0 (off) or 0.15..5 s")
        if self.pan_sign not in (-1, 1) or self.tilt_sign not in (-1, 1):
            raise ValueError("pan_sign and tilt_sign must be 1 or -1")

    @staticmethod
    def present(port: str) -> bool:
        return bool(port) and port.strip().lower() != "none"


def is_stale(stamp: float, at: float, watchdog_s: float) -> bool:
    """A command stamped ``stamp`` is stale at wall time ``at`` when older than the watchdog
    (or implausibly far in the future: a broken clock must not keep the robot moving)."""
    age = at - stamp
    return age > watchdog_s or age < -FUTURE_TOLERANCE_S


async def main(ctx) -> None:
    cfg: HardwareConfig = ctx.section(HardwareConfig, "hardware")
    tasks = []
    closers = []
    if HardwareConfig.present(cfg.pioneer_port):
        driver, publish_status = _pioneer(ctx, cfg)
        tasks.append(asyncio.create_task(driver.run()))
        tasks.append(asyncio.create_task(_status_while_down(ctx, driver, publish_status)))
        closers.append(driver.close)
    else:
        ctx.log.info("no pioneer_port: running without the robot base")
    if HardwareConfig.present(cfg.ptu_port):
        ptu = PtuD46(cfg.ptu_port, cfg.ptu_baud, pan_sign=cfg.pan_sign, tilt_sign=cfg.tilt_sign)
        tasks.append(asyncio.create_task(_ptu_loop(ctx, cfg, ptu)))
        closers.append(ptu.close)
    else:
        ctx.log.info("no ptu_port: running without the pan-tilt unit")
    try:
        await ctx.stop.wait()
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        for close in closers:
            with contextlib.suppress(Exception):
                await close()


def _pioneer(ctx, cfg: HardwareConfig):
    """The driver, wired to the bus, and the function that publishes its PlatformStatus."""
    odom_pub = ctx.bus.publisher(ctx.keys.odom)
    status_pub = ctx.bus.publisher(ctx.keys.status)
    sonar_pub = ctx.bus.publisher(ctx.keys.sonar)
    driver: PioneerDriver

    def publish_status(state: SipState | None) -> None:
        status = PlatformStatus(header(0), connected=driver.connected, watchdog_stopped=driver.watchdog_stopped, rejected_packets=driver.rejected_packets)
        if state is not None:
            for name in STATUS_FIELDS:
                setattr(status, name, getattr(state, name))
        status_pub.put(status)

    def on_sip(state: SipState) -> None:
        odom_pub.put(odometry_message(state))
        publish_status(state)
        if cfg.sonar and driver.sonar.started:
            sonar_pub.put(sonar_message(driver.sonar, time.monotonic()))
            ctx.counters.update(sonar_readings=driver.sonar.readings, sonar_refused=driver.sonar.refused)
        ctx.counters.update(
            sips=driver.sips,
            rejected_packets=driver.rejected_packets,
            serial_noise_bytes=driver.skipped_bytes,
            watchdog_stops=driver.watchdog_stops,
            reconnects=driver.reconnects,
            clamped_commands=driver.clamped_commands,
            guard_spawns=driver.guard_spawns,
            guard_failures=driver.guard_failures,
            guard_beat_gap_max_ms=round(driver.beat_gap_max_s * 1000.0),
        )
        if driver.robot_config is not None:
            ctx.counters["firmware_watchdog_ms"] = driver.robot_config.watchdog_ms

    driver = PioneerDriver(cfg.pioneer_port, PioneerConfig(baud=cfg.baud, switch_baud=cfg.switch_baud, watchdog_s=cfg.watchdog_s, limits=cfg.limits,
                                                        stop_guard=cfg.stop_guard, guard_silence_s=cfg.stop_guard_silence_s,
                                                        sonar=cfg.sonar), on_sip=on_sip)

    def on_cmd_vel(msg: VelocityCommand) -> None:
        ctx.count("cmd_vel_in")
        if is_stale(msg.header.stamp, now(), cfg.watchdog_s):
            ctx.count("cmd_vel_stale")
            driver.command_zero()
            return
        driver.set_velocity(msg.v_m_s, msg.omega_rad_s)

    def on_alive(service: str, alive: bool) -> None:
        # The controller's liveliness token vanishes the moment its process dies (its links
        # close, even on SIGKILL): stop now rather than after the watchdog_s of silence.
        if service == "controller" and not alive:
            ctx.count("controller_gone_stops")
            ctx.log.warning("controller gone: zero velocity until a fresh command")
            driver.command_zero()

    ctx.bus.subscribe(ctx.keys.cmd_vel, VelocityCommand, on_cmd_vel)
    ctx.bus.watch_alive(ctx.keys.alive("controller"), on_alive)
    return driver, publish_status


def odometry_message(state: SipState) -> Odometry:
    """The driver's latest SIP as an Odometry message: pose and wheel speeds, SI units, stamped now."""
    return Odometry(header(0), **{name: getattr(state, name) for name in ODOMETRY_FIELDS})


def sonar_message(ring: SonarRing, t_s: float) -> Sonar:
    """The ring's latest ranges and their ages at ``t_s`` (the driver's monotonic clock) as a Sonar message."""
    return Sonar(header(0), max_range_m=ring.max_range_m, ranges_m=list(ring.ranges_m), ages_s=ring.ages_s(t_s),
                 x_m=[t.x_m for t in ring.transducers], y_m=[t.y_m for t in ring.transducers],
                 heading_rad=[t.heading_rad for t in ring.transducers])


async def _status_while_down(ctx, driver: PioneerDriver, publish_status) -> None:
    """While no SIPs arrive, still say so once a second (connected=False), with the failed
    connection attempts in the heartbeat's counters."""
    while True:
        await asyncio.sleep(1.0)
        if not driver.connected:
            publish_status(driver.state)
            ctx.counters["connect_failures"] = driver.connect_failures


async def _ptu_loop(ctx, cfg: HardwareConfig, ptu: PtuD46) -> None:
    state_pub = ctx.bus.publisher(ctx.keys.ptu_state)
    commands = ctx.bus.latest(ctx.keys.ptu_cmd, PtuCommand)
    period = 1.0 / cfg.ptu_rate_hz
    backoff = Backoff(PTU_RECONNECT_FIRST_S, PTU_RECONNECT_MAX_S)
    last_speed = (None, None)
    while True:
        if not ptu.connected or ptu.pan is None:
            try:
                await ptu.open()
                backoff.reset()
                last_speed = (None, None)
                ctx.count("ptu_connects")
            except (PtuLinkError, PtuError) as error:
                delay = backoff.next_delay()
                ctx.count("ptu_connect_failures")
                if backoff.should_report():  # once per backoff step, not at every attempt
                    ctx.log.warning("ptu: %s; retrying in %.1f s (failure %d; said again at failure %d or within %.0f s)",
                                    error, delay, backoff.failures, 2 * backoff.failures, backoff.report_max_s)
                state_pub.put(PtuState(header(0), connected=False))
                await ptu.close()
                await asyncio.sleep(delay)
                continue
        try:
            command = commands.take()
            if command is not None:
                ctx.count("ptu_cmd_in")
                # each axis's speed only when it changes: every command is an exchange on the line
                speeds = (command.pan_speed_rad_s, command.tilt_speed_rad_s if command.tilt_speed_rad_s > 0 else command.pan_speed_rad_s)
                if speeds[0] > 0 and speeds != last_speed:
                    await ptu.set_speed(*(new if new != old else None for new, old in zip(speeds, last_speed)))
                    last_speed = speeds
                pan, tilt = await ptu.set_position(command.pan_rad, command.tilt_rad, clamp=True)
                if abs(pan - command.pan_rad) > ptu.pan.rad_per_count or abs(tilt - command.tilt_rad) > ptu.tilt.rad_per_count:
                    ctx.count("ptu_clamped")
            pan, tilt = await ptu.get_position()
            state_pub.put(PtuState(header(0), connected=True, pan_rad=pan, tilt_rad=tilt))
        except PtuError as error:  # the unit refused: say so, carry on
            ctx.count("ptu_errors")
            ctx.log.warning("ptu: %s", error)
        except PtuLinkError as error:
            ctx.count("ptu_link_errors")
            ctx.log.warning("ptu link: %s", error)
            state_pub.put(PtuState(header(0), connected=False))
            await ptu.close()
        ctx.counters["ptu_rejected_lines"] = ptu.rejected_lines
        await asyncio.sleep(period)
