"""asyncio hosts for the emulator cores: a pseudo-terminal (``PtyEndpoint``) or TCP (``TcpEndpoint``).

An endpoint owns one emulator core (``PioneerEmulator`` or ``PtuEmulator``, or
anything with ``feed``, ``advance`` and ``poll_output``), pumps bytes between it and
the host side of the link, and advances it in time: either on its own at
``advance_hz`` (wall-clock dt) or, with ``advance_hz=None``, only when the owner calls
``step(dt_s)`` (the simulator does this to keep emulated time in step with its world).

Fault injection, toward the host (driver) by default:
- ``inject_noise(nbytes)``: random bytes now;
- ``drop_next(nbytes)``: the next ``nbytes`` the device sends are lost;
- ``unplug(seconds)``: the link disappears (pty closed and the symlink removed, or the
  TCP client dropped and the port closed) and comes back after ``seconds`` as a new pty
  behind the same symlink. The emulator keeps running meanwhile, so its firmware
  watchdog stops the robot, and it stays "open" as a real robot would.

The pty's slave side is kept open by the endpoint too, so that the master never sees
EIO between clients and the line discipline stays raw; bytes the device sends while no
client is attached queue in the slave (up to the kernel's buffer) like on a real
serial line, so drivers flush their input after opening.
"""
from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import random
import termios
import tty
from typing import Protocol

log = logging.getLogger("follow.hardware.emulators")


class EmulatorCore(Protocol):
    def feed(self, data: bytes) -> None: ...
    def advance(self, dt_s: float) -> None: ...
    def poll_output(self) -> bytes: ...


class _Endpoint:
    """What both hosts share: pumping, stepping, fault injection. Subclasses move bytes."""

    def __init__(self, emulator: EmulatorCore, *, advance_hz: float | None = 100.0, seed: int | None = None) -> None:
        self.emulator = emulator
        self.advance_hz = advance_hz
        self.bytes_to_host = 0
        self.bytes_from_host = 0
        self.bytes_dropped = 0
        self.noise_bytes = 0
        self.plug_count = 0
        self._rng = random.Random(seed)
        self._drop_to_host = 0
        self._drop_to_device = 0
        self._ticker: asyncio.Task | None = None
        self._replug: asyncio.TimerHandle | None = None
        self._closed = False

    # -- lifecycle ----------------------------------------------------------------
    async def start(self):
        self._plug()
        if self.advance_hz:
            self._ticker = asyncio.get_running_loop().create_task(self._tick_loop())
        return self

    async def close(self) -> None:
        self._closed = True
        if self._replug:
            self._replug.cancel()
        if self._ticker:
            self._ticker.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._ticker
        self._unplug_now()

    async def __aenter__(self):
        return await self.start()

    async def __aexit__(self, *exc) -> None:
        await self.close()

    # -- time ---------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance the emulator by ``dt_s`` and send whatever it produced."""
        self.emulator.advance(dt_s)
        self._flush()

    async def _tick_loop(self) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / float(self.advance_hz)
        last = loop.time()
        while True:
            await asyncio.sleep(period)
            now = loop.time()
            self.step(now - last)
            last = now

    # -- pumping --------------------------------------------------------------------
    def _from_host(self, data: bytes) -> None:
        self.bytes_from_host += len(data)
        if self._drop_to_device:
            n = min(self._drop_to_device, len(data))
            self._drop_to_device -= n
            self.bytes_dropped += n
            data = data[n:]
        if data:
            self.emulator.feed(data)
        self._flush()

    def _flush(self) -> None:
        out = self.emulator.poll_output()
        if not out:
            return
        if self._drop_to_host:
            n = min(self._drop_to_host, len(out))
            self._drop_to_host -= n
            self.bytes_dropped += n
            out = out[n:]
        if out and self.plugged:
            self.bytes_to_host += len(out)
            self._write(out)

    # -- fault injection ----------------------------------------------------------
    def inject_noise(self, nbytes: int, direction: str = "to_host") -> bytes:
        """Send ``nbytes`` random bytes now; returns them. ``direction``: to_host or to_device."""
        noise = bytes(self._rng.randrange(256) for _ in range(int(nbytes)))
        self.noise_bytes += len(noise)
        self.inject(noise, direction)
        return noise

    def inject(self, data: bytes, direction: str = "to_host") -> None:
        """Put exactly these bytes on the link now (crafted bad packets, for instance)."""
        if direction == "to_device":
            self.emulator.feed(bytes(data))
            self._flush()
        elif direction == "to_host":
            if self.plugged:
                self._write(bytes(data))
        else:
            raise ValueError(f"direction {direction!r}: use to_host or to_device")

    def drop_next(self, nbytes: int, direction: str = "to_host") -> None:
        """Lose the next ``nbytes`` bytes going ``direction`` (to_host or to_device)."""
        if direction == "to_host":
            self._drop_to_host += int(nbytes)
        elif direction == "to_device":
            self._drop_to_device += int(nbytes)
        else:
            raise ValueError(f"direction {direction!r}: use to_host or to_device")

    def unplug(self, seconds: float | None) -> None:
        """Make the link disappear now and come back after ``seconds`` (None: until replug())."""
        if self._replug:
            self._replug.cancel()
            self._replug = None
        self._unplug_now()
        log.info("%s unplugged for %s s", self.describe(), seconds)
        if seconds is not None:
            self._replug = asyncio.get_running_loop().call_later(max(0.0, seconds), self.replug)

    def replug(self) -> None:
        self._replug = None
        if not self._closed and not self.plugged:
            self._plug()
            log.info("%s plugged in again", self.describe())

    # -- subclass interface -------------------------------------------------------
    @property
    def plugged(self) -> bool:  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    def _plug(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _unplug_now(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _write(self, data: bytes) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


_SPEEDS = {getattr(termios, f"B{rate}"): rate for rate in (9600, 19200, 38400, 57600, 115200)}


class PtyEndpoint(_Endpoint):
    """The emulator behind a pseudo-terminal whose slave is reachable at ``link_path`` (a symlink).

    ``link_path`` must be a path the owner controls (it is replaced atomically on every
    plug-in); a driver opens it like a serial device, e.g. ``serial_for_url(link_path)``.

    With ``enforce_baud=True`` and a core that has a ``baud`` attribute (the Pioneer), the
    line speed the host set on the pty (visible on the master side) must equal the
    core's ``baud``; otherwise every byte in both directions arrives as a random byte,
    as framing errors would make it on a real line (counted in ``bytes_garbled``).
    """

    def __init__(self, emulator: EmulatorCore, link_path: str | os.PathLike, *, advance_hz: float | None = 100.0,
                 seed: int | None = None, enforce_baud: bool = False) -> None:
        super().__init__(emulator, advance_hz=advance_hz, seed=seed)
        self.enforce_baud = enforce_baud
        self.bytes_garbled = 0
        self.link_path = os.fspath(link_path)
        self.slave_path: str | None = None
        self._master: int | None = None
        self._slave: int | None = None

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def describe(self) -> str:
        return f"pty {self.link_path} -> {self.slave_path}"

    def _plug(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.slave_path = os.ttyname(slave)
        tmp = f"{self.link_path}.{os.getpid()}.tmp"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(self.slave_path, tmp)
        os.replace(tmp, self.link_path)
        asyncio.get_running_loop().add_reader(master, self._readable)
        self.plug_count += 1

    def _unplug_now(self) -> None:
        if self._master is None:
            return
        with contextlib.suppress(Exception):
            asyncio.get_running_loop().remove_reader(self._master)
        with contextlib.suppress(FileNotFoundError):
            if os.path.islink(self.link_path) and os.readlink(self.link_path) == self.slave_path:
                os.unlink(self.link_path)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
        self._master = self._slave = None

    def _readable(self) -> None:
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # EIO: nothing on the other side; not expected while we hold the slave
            return
        if data:
            self._from_host(self._through_line(data))

    def _through_line(self, data: bytes) -> bytes:
        """``data`` as the other side receives it: garbled when the two baud rates differ."""
        core_baud = getattr(self.emulator, "baud", None)
        if not self.enforce_baud or core_baud is None or self._master is None:
            return data
        try:
            host_baud = _SPEEDS.get(termios.tcgetattr(self._master)[4])
        except termios.error:
            return data
        if host_baud == core_baud:
            return data
        self.bytes_garbled += len(data)
        return bytes(self._rng.randrange(256) for _ in data)

    def _write(self, data: bytes) -> None:
        data = self._through_line(data)
        try:
            written = os.write(self._master, data)
        except (BlockingIOError, InterruptedError):
            written = 0
        except OSError:
            written = 0
        if written < len(data):
            # nobody is draining the line and the kernel buffer is full: bytes fall on the floor
            self.bytes_dropped += len(data) - written


class TcpEndpoint(_Endpoint):
    """The emulator on a TCP port (like the MobileSim simulator on 8101), one client at a time.

    A newer client replaces an older one; ``unplug`` drops the client and closes the
    port for the given time. Reach it with the pyserial URL ``socket://HOST:PORT``.
    """

    def __init__(self, emulator: EmulatorCore, host: str = "127.0.0.1", port: int = 8101, *, advance_hz: float | None = 100.0, seed: int | None = None) -> None:
        super().__init__(emulator, advance_hz=advance_hz, seed=seed)
        self.host, self.port = host, int(port)
        self._server: asyncio.AbstractServer | None = None
        self._client: asyncio.StreamWriter | None = None
        self._client_task: asyncio.Task | None = None

    @property
    def plugged(self) -> bool:
        return self._server is not None

    def describe(self) -> str:
        return f"tcp {self.host}:{self.port}"

    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    async def start(self):
        self._server = await asyncio.start_server(self._on_client, self.host, self.port)
        self.port = self._server.sockets[0].getsockname()[1]  # port 0 -> the one chosen
        self.plug_count += 1
        if self.advance_hz:
            self._ticker = asyncio.get_running_loop().create_task(self._tick_loop())
        return self

    def _plug(self) -> None:
        async def reopen() -> None:
            self._server = await asyncio.start_server(self._on_client, self.host, self.port)
            self.plug_count += 1

        asyncio.get_running_loop().create_task(reopen())

    def _unplug_now(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._server is not None:
            self._server.close()
            self._server = None

    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self._client is not None:
            self._client.close()
        self._client = writer
        try:
            while True:
                data = await reader.read(4096)
                if not data:
                    break
                self._from_host(data)
        except (ConnectionError, OSError):
            pass
        finally:
            if self._client is writer:
                self._client = None
            writer.close()

    def _write(self, data: bytes) -> None:
        if self._client is not None and not self._client.is_closing():
            self._client.write(data)
        else:
            self.bytes_dropped += len(data)
