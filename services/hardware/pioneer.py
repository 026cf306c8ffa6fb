"""Async driver of a Pioneer P3-AT over ARCOS (pyserial-asyncio): handshake, commands,
SIPs, host-side watchdog, keep-alive, reconnection.

The port is a device path or any pyserial URL, e.g. ``socket://127.0.0.1:8101`` for a
simulator; it is opened with ``serial_asyncio.open_serial_connection(url=...)``.

Life cycle (docs/hardware.md has the details and the reasons):

1. open the port, flush stale input;
2. handshake (pioneer_handshake.py); the SYNC2 subclass picks the conversion factors
   (DistConv 0.465 for ``p3at``, 1.0 for ``p3at-sh``);
3. OPEN, PULSE, optionally HOSTBAUD (``switch_baud``), ENABLE 1, CONFIG (the reply's
   firmware watchdog: a warning above ``stop_target_s``, the keep-alive within a third of
   it), SONAR 1 (``sonar``: ranges in :attr:`PioneerDriver.sonar`), the first SIP, the stop
   guardian (``stop_guard``, guard.py); every connection re-anchors the odometry (odometry.py);
4. session (keep_alive.py): every ``command_period_s`` the writer's step (command_schedule.py:
   the host watchdog zeroes a velocity not refreshed within ``watchdog_s``; VEL + RVEL or
   PULSE); every SIP into :attr:`PioneerDriver.state` (sip_intake.py);
5. a link failure (port vanished, EOF, no SIP for ``sip_timeout_s``) ends the session;
   :meth:`run` reconnects with backoff (``reconnect_min_s`` doubling to ``reconnect_max_s``,
   shared/backoff.py; a repeating failure is logged at failures 1, 2, 4, 8, ...) until
   :meth:`close`.

The reader resynchronises through noise, truncated and bad-checksum packets and bodies no
robot sends (``arcos.PacketReader`` with ``arcos.server_body_fault``); every rejection is
counted in ``rejected_packets`` and logged. Nothing the device sends can raise out of the driver.
"""
from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from typing import Callable

import serial
import serial_asyncio

from services.hardware import arcos
from services.hardware.odometry import SipState
from services.hardware.sonar import SonarRing
from services.hardware.command_schedule import CommandSchedule, firmware_watchdog_note
from services.hardware.guard import StopGuard
from services.hardware.keep_alive import keep_alive
from services.hardware.pioneer_config import PioneerConfig  # noqa: F401  (re-exported: callers import it from here)
from services.hardware.pioneer_handshake import HandshakeError, handshake
from services.hardware.sip_intake import SipIntake
from shared.backoff import Backoff
from services.hardware.link import LinkLost, close_link, open_error_text, port_fd

log = logging.getLogger("follow.hardware.pioneer")


class PioneerError(Exception):
    """The robot could not be reached or did not complete the handshake."""


class PioneerDriver:
    """One Pioneer on one port. ``await start()`` connects once (raising PioneerError) and
    then keeps the link alive in the background; ``await close()`` stops and closes."""

    def __init__(self, port: str, config: PioneerConfig = PioneerConfig(), on_sip: Callable[[SipState], None] | None = None) -> None:
        self.port = port
        self.config = config
        self._on_sip = on_sip
        self.identity: tuple[str, str, str] | None = None
        self.connected = False
        # counters
        self.config_rejected = 0  # CONFIG packets that framed well but did not decode
        self.ignored_packets = 0
        self.connects = 0
        self.reconnects = 0
        self.connect_failures = 0  # attempts under run() that did not connect
        self.packets_sent = 0
        self.guard_spawns = 0
        self.guard_failures = 0
        self.beat_gap_max_s = 0.0  # the longest pause between two heartbeats (how near the guardian's limit)
        self._last_beat_t: float | None = None
        self.guard: StopGuard | None = None
        self.robot_config: arcos.RobotConfig | None = None  # the CONFIG packet, once it came
        #: the writer's decisions: host watchdog, VEL + RVEL or PULSE (its pulse_s is shortened below a short firmware watchdog)
        self.schedule = CommandSchedule(config.limits, config.watchdog_s, config.resend_s, config.pulse_s)
        self._config_asked_t: float | None = None  # CONFIG requested, no reply yet

        #: the sonar ring's latest ranges (monotonic clock), filled from the SIPs once SONAR 1 is sent
        self.sonar = SonarRing()
        self._intake = SipIntake(port, self.sonar)
        self._reader_bytes = arcos.PacketReader(arcos.server_body_fault)
        self._last_sip_t = 0.0
        self._sync_queue: asyncio.Queue[bytes] | None = None
        self._stream: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None
        self._pump_task: asyncio.Task | None = None
        self._run_task: asyncio.Task | None = None
        self._link_error: BaseException | None = None
        self._link_down = asyncio.Event()
        self._sip_waiters: list[asyncio.Future] = []
        self._closing = False

    # ------------------------------------------------------------------ public API
    @property
    def state(self) -> SipState | None:
        """The latest SIP in SI units (None before the first)."""
        return self._intake.state

    @property
    def sips(self) -> int:
        return self._intake.sips

    @property
    def params(self) -> arcos.RobotParams | None:
        """The conversion factors of the robot the last handshake found."""
        return self._intake.params

    @property
    def parse_rejected(self) -> int:
        """CONFIG packets and SIPs that framed well but did not decode."""
        return self.config_rejected + self._intake.rejected

    @property
    def rejected_packets(self) -> int:
        return self._reader_bytes.rejected + self.parse_rejected

    @property
    def rejected_by_reason(self) -> dict[str, int]:
        """Rejected packets by reason: the reader's (``length``, ``checksum``, ``body``) and
        ``parse`` (a CONFIG packet or SIP that framed well but did not decode)."""
        return {**self._reader_bytes.rejected_by_reason, "parse": self.parse_rejected}

    @property
    def skipped_bytes(self) -> int:
        """Bytes outside any packet (line noise) skipped by the reader."""
        return self._reader_bytes.skipped_bytes

    @property
    def watchdog_stopped(self) -> bool:
        """The host watchdog (or a STOP) holds the robot at zero: no fresh command."""
        return self.schedule.watchdog_stopped

    @property
    def watchdog_stops(self) -> int:
        return self.schedule.watchdog_stops

    @property
    def clamped_commands(self) -> int:
        return self.schedule.clamped_commands

    def set_velocity(self, v_m_s: float, omega_rad_s: float) -> tuple[float, float]:
        """A fresh velocity command (forward m/s, yaw rate rad/s); returns it after clamping."""
        return self.schedule.want(v_m_s, omega_rad_s, time.monotonic())

    def command_zero(self) -> None:
        """Zero velocity now, without counting as a fresh command (stale input)."""
        self.schedule.zero()

    async def start(self) -> None:
        """Connect once (PioneerError on failure), then keep the link up in the background."""
        await self._connect()
        self._run_task = asyncio.get_running_loop().create_task(self._supervise(connected=True))

    async def run(self) -> None:
        """Connect, drive, reconnect with backoff, until :meth:`close`. Never raises on link errors."""
        await self._supervise(connected=False)

    async def wait_sip(self, timeout: float | None = None) -> SipState:
        """The next SIP (asyncio.TimeoutError after ``timeout``)."""
        future = asyncio.get_running_loop().create_future()
        self._sip_waiters.append(future)
        try:
            return await asyncio.wait_for(future, timeout)
        finally:
            if future in self._sip_waiters:
                self._sip_waiters.remove(future)

    async def wait_connected(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not self.connected:
            if time.monotonic() > deadline:
                raise asyncio.TimeoutError("not connected")
            await asyncio.sleep(0.02)

    async def stop(self) -> None:
        """STOP (decelerate to zero, motors stay enabled) and forget the wanted velocity."""
        self.schedule.stopped()  # on purpose: no watchdog warning follows
        self._send(arcos.command(arcos.STOP))

    async def e_stop(self) -> None:
        """E_STOP: halt at once, overriding deceleration."""
        self.schedule.stopped()
        self._send(arcos.command(arcos.E_STOP))

    async def close(self) -> None:
        """Stop the robot, disable the motors, CLOSE the server connection, close the port."""
        self._closing = True
        if self._run_task:
            self._run_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._run_task
            self._run_task = None
        if self._stream and self.connected:
            self._send(arcos.command(arcos.STOP) + arcos.command(arcos.ENABLE, 0) + arcos.command(arcos.CLOSE))
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._stream[1].drain(), 1.0)
            await asyncio.sleep(0.05)  # let the bytes leave before the port closes
        await self._disconnect()

    # ---------------------------------------------------------------- supervision
    async def _supervise(self, connected: bool) -> None:
        backoff = Backoff(self.config.reconnect_min_s, self.config.reconnect_max_s)
        while not self._closing:
            if not connected:
                try:
                    await self._connect()
                except PioneerError as error:
                    self.connect_failures += 1
                    delay = backoff.next_delay()
                    if backoff.should_report():  # once per backoff step, not every 0.5 s
                        log.warning("pioneer: %s; retrying in %.1f s (failure %d; said again at failure %d or within %.0f s)",
                                    error, delay, backoff.failures, 2 * backoff.failures, backoff.report_max_s)
                    await asyncio.sleep(delay)
                    continue
            backoff.reset()
            try:
                await keep_alive(self)
            except LinkLost as error:
                log.warning("pioneer %s: link lost: %s", self.port, error)
                if not self._closing:
                    self.reconnects += 1  # a lost link, not a clean close, is what is counted
            await self._disconnect()
            connected = False

    async def _connect(self) -> None:
        """Connect at ``baud``; failing that, at ``switch_baud`` (a robot left open at the higher rate)."""
        cfg = self.config
        if cfg.switch_baud and cfg.switch_baud not in arcos.HOSTBAUD_CODES:
            raise PioneerError(f"switch_baud {cfg.switch_baud}: choose one of {sorted(arcos.HOSTBAUD_CODES)}")
        rates = [cfg.baud]
        if cfg.switch_baud and cfg.switch_baud != cfg.baud and not self._is_url:
            rates.append(cfg.switch_baud)
        for i, rate in enumerate(rates):
            try:
                await self._connect_at(rate)
                return
            except PioneerError as error:
                if i == len(rates) - 1 or str(error).startswith("cannot open"):
                    raise
                log.info("pioneer %s: no connection at %d baud (%s); trying %d", self.port, rate, error, rates[i + 1])

    @property
    def _is_url(self) -> bool:
        return "://" in self.port

    async def _switch_baud(self) -> None:
        cfg = self.config
        if not cfg.switch_baud or self._is_url:
            return
        serial_port = self._stream[1].transport.serial
        if serial_port.baudrate == cfg.switch_baud:
            return
        self._send(arcos.command(arcos.HOSTBAUD, arcos.HOSTBAUD_CODES[cfg.switch_baud]))
        await self._stream[1].drain()
        await asyncio.to_thread(serial_port.flush)  # the command must leave at the old rate
        await asyncio.sleep(0.05)
        serial_port.baudrate = cfg.switch_baud
        log.info("pioneer %s: switched to %d baud", self.port, cfg.switch_baud)

    async def _connect_at(self, baud: int) -> None:
        await self._disconnect()
        try:
            reader, writer = await serial_asyncio.open_serial_connection(url=self.port, baudrate=baud)
        except (serial.SerialException, OSError, ValueError) as error:
            raise PioneerError(f"cannot open {self.port}: {open_error_text(error)}") from None
        self._stream = (reader, writer)
        with contextlib.suppress(Exception):
            writer.transport.serial.reset_input_buffer()
        self._reader_bytes.clear()
        self._link_error = None
        self._link_down.clear()
        self._sync_queue = asyncio.Queue()
        self._pump_task = asyncio.get_running_loop().create_task(self._pump(reader))
        try:
            await self._handshake()
            self._intake.new_session()  # the pose continues, whatever OPEN does to the robot's position
            sips_before = self.sips
            self._sync_queue = None
            self._send(arcos.command(arcos.OPEN))
            await asyncio.sleep(0.05)
            self._send(arcos.command(arcos.PULSE))
            await self._switch_baud()
            if self.config.enable_motors:
                self._send(arcos.command(arcos.ENABLE, 1))
            if self.config.sonar:
                self._send(arcos.command(arcos.SONAR, 1))
                self.sonar.start(time.monotonic())
            self._send(arcos.command(arcos.CONFIG, 1))  # the reply (CONFIG packet) names the firmware watchdog
            self._config_asked_t = time.monotonic()
            self._last_sip_t = time.monotonic()
            if self.sips == sips_before:  # the first SIP may already be in
                try:
                    await self.wait_sip(self.config.sip_timeout_s)
                except asyncio.TimeoutError:
                    raise PioneerError("no SIP after OPEN") from None
        except PioneerError:
            await self._disconnect()
            raise
        except LinkLost as error:
            await self._disconnect()
            raise PioneerError(f"link lost during connection: {error}") from None
        self.connected = True
        self.connects += 1
        name, klass, subclass = self.identity
        log.info("pioneer %s: connected to %s (%s %s)", self.port, name, klass, subclass)
        if self.config.stop_guard:
            self._start_guard()

    def _start_guard(self) -> None:
        fd = port_fd(self._stream[1].transport.serial)
        try:
            if fd is None:
                raise OSError("the port has no file descriptor")
            self.guard = StopGuard.spawn(fd, self.port, self.config.guard_silence_s)
        except OSError as error:
            self.guard_failures += 1
            log.error("pioneer %s: no stop guardian (%s): a killed service leaves the robot to its firmware watchdog", self.port, error)
            return
        self.guard_spawns += 1
        log.info("pioneer %s: stop guardian pid %d", self.port, self.guard.pid)

    async def _handshake(self) -> None:
        try:
            self.identity = await handshake(self._send, self._next_sync_packet, self._drain_sync_queue,
                                            attempts=self.config.sync_attempts, timeout_s=self.config.sync_timeout_s, port=self.port)
        except HandshakeError as error:
            raise PioneerError(str(error)) from None
        self._intake.robot(arcos.params_for(self.identity[2]))  # a different robot starts its odometry afresh

    def _drain_sync_queue(self) -> None:
        while self._sync_queue is not None and not self._sync_queue.empty():
            self._sync_queue.get_nowait()

    async def _next_sync_packet(self, timeout: float) -> bytes | None:
        get = asyncio.ensure_future(self._sync_queue.get())
        down = asyncio.ensure_future(self._link_down.wait())
        done, pending = await asyncio.wait({get, down}, timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
        for task in pending:
            task.cancel()
        if get in done:
            return get.result()
        if down in done:
            raise LinkLost(str(self._link_error))
        return None

    async def _disconnect(self) -> None:
        was = self.connected
        self.connected = False
        if self.guard is not None:
            self.guard.dismiss()  # letting go on purpose: the guardian must not stop a new session
            self.guard = None
        self._last_beat_t = None
        await close_link(self._pump_task, self._stream)
        self._pump_task = None
        self._stream = None
        self.schedule.new_link()
        if was:
            log.info("pioneer %s: disconnected", self.port)

    # --------------------------------------------------------------------- writer
    def _send(self, data: bytes) -> None:
        if not self._stream:
            return
        writer = self._stream[1]
        if writer.transport.is_closing():
            return
        try:
            writer.write(data)
        except (serial.SerialException, OSError) as error:
            self._lose_link(error)
            return
        self.packets_sent += 1
        self.schedule.sent(time.monotonic())

    # ---------------------------------------------------------------------- reader
    async def _pump(self, reader: asyncio.StreamReader) -> None:
        try:
            while True:
                chunk = await reader.read(512)
                if not chunk:
                    self._lose_link(EOFError("port closed"))
                    return
                for body in self._reader_bytes.feed(chunk):
                    self._on_packet(body)
                for detail in self._reader_bytes.errors:
                    log.warning("pioneer %s: rejected packet (%d so far): %s", self.port, self.rejected_packets, detail)
                self._reader_bytes.errors.clear()
        except asyncio.CancelledError:
            raise
        except Exception as error:  # serial errors surface here when the port vanishes
            self._lose_link(error)

    def _on_config(self, body: bytes) -> None:
        try:
            config = arcos.parse_config(body)
        except arcos.PacketError as error:
            self.config_rejected += 1
            log.warning("pioneer %s: rejected CONFIG packet: %s", self.port, error)
            return
        changed = self.robot_config is None or self.robot_config.watchdog_ms != config.watchdog_ms
        self.robot_config = config
        self.schedule.keep_alive_within(config.watchdog_s)
        if changed:
            warn, text = firmware_watchdog_note(config.watchdog_ms, self.config.stop_target_s, self.schedule.pulse_s)
            log.log(logging.WARNING if warn else logging.INFO, "pioneer %s: %s", self.port, text)

    def _lose_link(self, error: BaseException) -> None:
        if not self._link_down.is_set():
            self._link_error = error
            self._link_down.set()

    def _on_packet(self, body: bytes) -> None:
        if self._sync_queue is not None:
            self._sync_queue.put_nowait(body)
            return
        kind = body[0]
        if kind == arcos.CONFIG_PACKET:
            self._config_asked_t = None
            self._on_config(body)
            return
        if kind not in arcos.SIP_TYPES:
            self.ignored_packets += 1
            log.debug("pioneer %s: ignoring packet type 0x%02X", self.port, kind)
            return
        now = time.monotonic()
        state = self._intake.take(body, now, self.rejected_packets)
        if state is None:
            return
        self._last_sip_t = now
        for future in self._sip_waiters:
            if not future.done():
                future.set_result(state)
        if self._on_sip is not None:
            try:
                self._on_sip(state)
            except Exception:  # a consumer's bug must not kill the reader
                log.exception("pioneer %s: on_sip callback failed", self.port)


