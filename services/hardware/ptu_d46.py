"""Async driver of a FLIR (Directed Perception) PTU-D46 on its ASCII protocol (pyserial-asyncio).

Hand-written: no maintained Python package drives the PTU-D46 (the ROS flir_ptu driver
is C++ and tied to ROS). Protocol facts: shared/docs/protocols.md.

On :meth:`PtuD46.open` the driver turns echo off (``ED``), asks for terse feedback
(``FT``), position control (``CI``), immediate mode (``I``), device limit enforcement
(``LE``), then *queries* rather than assumes, per axis: the resolution (``PR``/``TR``,
arc-seconds per count), the position limits (``PN``/``PX``/``TN``/``TX``) and the upper
speed limits (``PU``/``TU``). The API is in radians (pan positive left, tilt positive
up, shared/messages.py); conversion to counts happens here:

    counts = round(sign * angle_rad / (resolution_arcsec * pi / (180 * 3600)))

Positions outside the queried limits are refused with :class:`PtuLimitError` (or clamped
with ``clamp=True``); a ``!`` reply from the unit raises :class:`PtuError` carrying the
unit's text. Reply lines without ``*`` or ``!`` (noise) are counted in ``rejected_lines``
and logged, never obeyed.
"""
from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import re
from dataclasses import dataclass

import serial
import serial_asyncio

from services.hardware.link import close_link, open_error_text

log = logging.getLogger("follow.hardware.ptu")

ARCSEC_RAD = math.pi / (180.0 * 3600.0)
_WELL_FORMED = re.compile(r"^(PP|TP|PS|TS|PR|TR|PN|PX|TN|TX|PU|TU|ED|FT|CI|I|LE|H)-?\d*$")


class PtuError(Exception):
    """The unit answered ``!``: ``text`` is what it said (e.g. ``Maximum``)."""

    def __init__(self, command: str, text: str) -> None:
        super().__init__(f"PTU refused {command!r}: {text}")
        self.command, self.text = command, text


class PtuLimitError(PtuError):
    """A position outside the limits the unit reported; nothing was sent."""

    def __init__(self, command: str, text: str) -> None:
        Exception.__init__(self, f"{command}: {text} (limits reported by the unit)")
        self.command, self.text = command, text


class PtuLinkError(Exception):
    """The port could not be opened, vanished, or the unit did not answer in time."""


@dataclass(frozen=True)
class Axis:
    """What the unit reported about one axis at start."""

    resolution_arcsec: float
    min_counts: int
    max_counts: int
    max_speed_counts_s: int

    @property
    def rad_per_count(self) -> float:
        return self.resolution_arcsec * ARCSEC_RAD

    @property
    def min_rad(self) -> float:
        return self.min_counts * self.rad_per_count

    @property
    def max_rad(self) -> float:
        return self.max_counts * self.rad_per_count


class PtuD46:
    """One PTU-D46 on one port (device path or pyserial URL)."""

    def __init__(self, port: str, baud: int = 9600, *, timeout_s: float = 1.0, pan_sign: int = 1, tilt_sign: int = 1) -> None:
        self.port, self.baud, self.timeout_s = port, baud, timeout_s
        self.pan_sign, self.tilt_sign = (1 if pan_sign >= 0 else -1), (1 if tilt_sign >= 0 else -1)
        self.pan: Axis | None = None
        self.tilt: Axis | None = None
        self.rejected_lines = 0
        self.errors = 0
        self.sent: list[str] = []
        self._stream: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None
        self._lines: asyncio.Queue[str] = asyncio.Queue()
        self._pump_task: asyncio.Task | None = None
        self._lock = asyncio.Lock()
        self._link_error: BaseException | None = None

    @property
    def connected(self) -> bool:
        return self._stream is not None and self._link_error is None

    # ----------------------------------------------------------------- life cycle
    async def open(self) -> None:
        """Open the port, configure the unit, query resolution and limits (PtuLinkError/PtuError)."""
        await self.close()
        try:
            reader, writer = await serial_asyncio.open_serial_connection(url=self.port, baudrate=self.baud)
        except (serial.SerialException, OSError, ValueError) as error:
            raise PtuLinkError(f"cannot open {self.port}: {open_error_text(error)}") from None
        with contextlib.suppress(Exception):
            writer.transport.serial.reset_input_buffer()
        self._stream = (reader, writer)
        self._link_error = None
        self._lines = asyncio.Queue()
        self._pump_task = asyncio.get_running_loop().create_task(self._pump(reader))
        try:
            for setup in ("ED", "FT", "CI", "I", "LE"):
                await self.command(setup)
            self.pan = Axis(await self.query_float("PR"), await self.query_int("PN"), await self.query_int("PX"), await self.query_int("PU"))
            self.tilt = Axis(await self.query_float("TR"), await self.query_int("TN"), await self.query_int("TX"), await self.query_int("TU"))
        except BaseException:
            await self.close()
            raise
        for name, axis in (("pan", self.pan), ("tilt", self.tilt)):
            if not (axis.resolution_arcsec > 0 and axis.min_counts < axis.max_counts):
                await self.close()
                raise PtuLinkError(f"unit reported an unusable {name} axis: {axis}")
        log.info("ptu %s: pan %s, tilt %s", self.port, self.pan, self.tilt)

    async def close(self) -> None:
        await close_link(self._pump_task, self._stream)
        self._pump_task = None
        self._stream = None

    # -------------------------------------------------------------------- protocol
    async def command(self, text: str) -> str:
        """Send one command; return the reply text after ``*`` (stripped). Raises PtuError on ``!``.

        Every command this driver sends is well formed and idempotent (absolute positions,
        queries, modes), so ``! Illegal command`` can only mean that line noise corrupted it
        (the unit glued garbage to the front of the token): it is retried once.
        """
        try:
            return await self._exchange(text)
        except PtuError as error:
            if error.text != "Illegal command" or not _WELL_FORMED.match(text):
                raise
            self.rejected_lines += 1
            log.warning("ptu %s: %r came back illegal (line noise?): retrying once", self.port, text)
            return await self._exchange(text)

    async def _exchange(self, text: str) -> str:
        async with self._lock:
            if not self.connected:
                raise PtuLinkError(f"ptu {self.port} not connected: {self._link_error}")
            while not self._lines.empty():  # replies nobody asked for (noise answered by the unit)
                stale = self._lines.get_nowait()
                self.rejected_lines += 1
                log.warning("ptu %s: unsolicited reply %r", self.port, stale)
            self._stream[1].write(text.encode("ascii") + b" ")
            self.sent.append(text)
            del self.sent[:-200]
            try:
                while True:
                    line = await asyncio.wait_for(self._lines.get(), self.timeout_s)
                    star, bang = line.find("*"), line.find("!")
                    if star < 0 and bang < 0:
                        self.rejected_lines += 1
                        log.warning("ptu %s: rejected reply line %r", self.port, line)
                        continue
                    break
            except asyncio.TimeoutError:
                raise PtuLinkError(f"ptu {self.port}: no reply to {text!r} within {self.timeout_s} s") from None
        if bang >= 0 and (star < 0 or bang < star):
            self.errors += 1
            raise PtuError(text, line[bang + 1 :].strip())
        return line[star + 1 :].strip()

    async def query_int(self, text: str) -> int:
        reply = await self.command(text)
        try:
            return int(reply.split()[0])
        except (ValueError, IndexError):
            self.rejected_lines += 1
            raise PtuError(text, f"unparseable reply {reply!r}") from None

    async def query_float(self, text: str) -> float:
        reply = await self.command(text)
        try:
            value = float(reply.split()[0])
        except (ValueError, IndexError):
            value = math.nan
        if not math.isfinite(value):
            self.rejected_lines += 1
            raise PtuError(text, f"unparseable reply {reply!r}")
        return value

    async def _pump(self, reader: asyncio.StreamReader) -> None:
        buffer = bytearray()
        try:
            while True:
                chunk = await reader.read(256)
                if not chunk:
                    raise EOFError("port closed")
                buffer += chunk
                while b"\n" in buffer:
                    raw, _, rest = bytes(buffer).partition(b"\n")
                    buffer[:] = rest
                    line = raw.decode("ascii", errors="replace").strip("\r ")
                    if line:
                        self._lines.put_nowait(line)
                if len(buffer) > 1024:  # no line end in sight: garbage
                    self.rejected_lines += 1
                    buffer.clear()
        except asyncio.CancelledError:
            raise
        except Exception as error:
            self._link_error = error
            log.warning("ptu %s: link lost: %s", self.port, error)

    # ------------------------------------------------------------------- radians
    def _counts(self, axis: Axis, sign: int, angle_rad: float, clamp: bool, name: str) -> int:
        if not math.isfinite(angle_rad):
            raise PtuLimitError(name, f"angle {angle_rad} is not finite")
        counts = round(sign * angle_rad / axis.rad_per_count)
        if axis.min_counts <= counts <= axis.max_counts:
            return counts
        if clamp:
            return min(max(counts, axis.min_counts), axis.max_counts)
        raise PtuLimitError(
            name,
            f"{math.degrees(angle_rad):.2f} deg is outside {math.degrees(axis.min_rad):.2f}..{math.degrees(axis.max_rad):.2f} deg",
        )

    def _require_open(self) -> tuple[Axis, Axis]:
        if self.pan is None or self.tilt is None:
            raise PtuLinkError("PTU not opened")
        return self.pan, self.tilt

    async def set_position(self, pan_rad: float, tilt_rad: float, *, clamp: bool = False) -> tuple[float, float]:
        """Move to absolute angles; returns the angles actually commanded (after clamping)."""
        pan, tilt = self._require_open()
        pan_counts = self._counts(pan, self.pan_sign, pan_rad, clamp, "pan")
        tilt_counts = self._counts(tilt, self.tilt_sign, tilt_rad, clamp, "tilt")
        await self.command(f"PP{pan_counts}")
        await self.command(f"TP{tilt_counts}")
        return self.pan_sign * pan_counts * pan.rad_per_count, self.tilt_sign * tilt_counts * tilt.rad_per_count

    async def set_speed(self, pan_rad_s: float | None, tilt_rad_s: float | None = None) -> None:
        """Axis speeds in rad/s (magnitudes; None leaves an axis as it is), clamped to the unit's upper speed limits."""
        pan, tilt = self._require_open()
        for letter, axis, value in (("P", pan, pan_rad_s), ("T", tilt, tilt_rad_s)):
            if value is None:
                continue
            if not (math.isfinite(value) and value > 0):
                raise PtuLimitError(f"{letter}S", f"speed {value} must be positive and finite")
            counts = max(1, min(round(value / axis.rad_per_count), axis.max_speed_counts_s))
            await self.command(f"{letter}S{counts}")

    async def get_position(self) -> tuple[float, float]:
        """The measured (pan_rad, tilt_rad)."""
        pan, tilt = self._require_open()
        pan_counts = await self.query_int("PP")
        tilt_counts = await self.query_int("TP")
        return self.pan_sign * pan_counts * pan.rad_per_count, self.tilt_sign * tilt_counts * tilt.rad_per_count

    async def halt(self) -> None:
        await self.command("H")

    async def move_and_wait(self, pan_rad: float, tilt_rad: float, *, timeout_s: float = 10.0, clamp: bool = False) -> tuple[float, float]:
        """Move, then poll the position until it reaches the commanded counts; returns it."""
        target = await self.set_position(pan_rad, tilt_rad, clamp=clamp)
        pan, tilt = self._require_open()
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while True:
            reached = await self.get_position()
            if abs(reached[0] - target[0]) < 0.5 * pan.rad_per_count and abs(reached[1] - target[1]) < 0.5 * tilt.rad_per_count:
                return reached
            if loop.time() > deadline:
                raise PtuLinkError(f"PTU did not reach {target} within {timeout_s} s (at {reached})")
            await asyncio.sleep(0.05)
