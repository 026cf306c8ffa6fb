"""An emulated FLIR (Directed Perception) PTU-D46 on its ASCII protocol. No I/O.

``feed(bytes)`` takes what the host typed, ``advance(dt_s)`` moves the axes,
``poll_output()`` returns the unit's replies. The host layer (emulators/host.py)
pumps them over a pseudo-terminal.

Protocol model (shared/docs/protocols.md):
- A command is letters plus an optional signed integer, terminated by a space, CR or
  LF; case does not matter. Replies end in CR LF: ``*`` (success, terse queries
  ``* 1234``) or ``!`` (error: ``! Maximum``, ``! Minimum``, ``! Value``,
  ``! Illegal command``). Echo is on and feedback verbose at power-up like the real
  unit; ``ED``/``EE`` switch echo, ``FT``/``FV`` terse/verbose.
- PP/TP absolute position (counts), PO/TO relative, PS/TS speed (counts/s; signed
  velocity in ``CV`` mode), PA/TA accel, PB/TB base, PU/PL/TU/TL speed limits,
  PR/TR resolution (arc-seconds per count), PN/PX/TN/TX position limits, L/LE/LD limit
  enforcement, I immediate / S slaved with A (execute, reply when the move is done),
  H/HP/HT halt, CI/CV control mode, R reset (``!T!T!P!P*``), DS/DR/DF, V version.
- Kinematics: each axis moves toward its target at its speed (rate-limited, no
  acceleration phase). Angles are ``counts * resolution``; ``pan_rad`` positive to the
  left, ``tilt_rad`` positive up (shared/messages.py).
"""
from __future__ import annotations

import math
import re

from services.hardware.emulators.output import drain, is_time_step

_TOKEN = re.compile(r"^([A-Za-z]{1,3})([+-]?\d{1,9})?$")
_MAX_TOKEN = 32
ARCSEC = math.pi / (180.0 * 3600.0)


class _Axis:
    def __init__(self, name: str, resolution_arcsec: float, min_counts: int, max_counts: int, speed: int, max_speed: int):
        self.name = name
        self.resolution_arcsec = float(resolution_arcsec)
        self.min_counts, self.max_counts = int(min_counts), int(max_counts)
        self.position = 0.0
        self.target = 0
        self.pending: int | None = None  # slaved-mode target waiting for A
        self.speed = int(speed)  # counts/s (magnitude in CI, signed velocity in CV)
        self.upper_speed = int(max_speed)
        self.lower_speed = 0
        self.base_speed = 0
        self.accel = 2000

    @property
    def rad_per_count(self) -> float:
        return self.resolution_arcsec * ARCSEC

    def step(self, dt: float, velocity_mode: bool) -> None:
        if velocity_mode:
            self.position = min(max(self.position + self.speed * dt, self.min_counts), self.max_counts)
            self.target = round(self.position)
            return
        error = self.target - self.position
        stride = abs(self.speed) * dt
        self.position = float(self.target) if abs(error) <= stride else self.position + math.copysign(stride, error)

    @property
    def settled(self) -> bool:
        return abs(self.position - self.target) < 1e-9


class PtuEmulator:
    """A PTU-D46. Defaults are a D46-17: 185.1428 arc-seconds per count on both axes,
    pan -3090..3090 counts (about +-159 deg), tilt -907..604 (about -47..+31 deg)."""

    def __init__(
        self,
        pan_resolution_arcsec: float = 185.1428,
        tilt_resolution_arcsec: float = 185.1428,
        pan_limits_counts: tuple[int, int] = (-3090, 3090),
        tilt_limits_counts: tuple[int, int] = (-907, 604),
        speed_counts_s: int = 1000,
        max_speed_counts_s: int = 2900,
    ) -> None:
        self.pan = _Axis("pan", pan_resolution_arcsec, *pan_limits_counts, speed_counts_s, max_speed_counts_s)
        self.tilt = _Axis("tilt", tilt_resolution_arcsec, *tilt_limits_counts, speed_counts_s, max_speed_counts_s)
        self.t_s = 0.0
        self.echo = True
        self.terse = False
        self.immediate = True
        self.velocity_mode = False
        self.limits_enforced = True
        self.commands_received: list[str] = []
        self.errors_sent = 0
        self._await_pending = False
        self._in = bytearray()
        self._out = bytearray()

    # -- angles (the simulator reads and may set these) -----------------------------
    @property
    def pan_rad(self) -> float:
        return self.pan.position * self.pan.rad_per_count

    @property
    def tilt_rad(self) -> float:
        return self.tilt.position * self.tilt.rad_per_count

    def set_angles(self, pan_rad: float, tilt_rad: float) -> None:
        """Teleport both axes (and their targets) to these angles."""
        for axis, angle in ((self.pan, pan_rad), (self.tilt, tilt_rad)):
            counts = min(max(round(angle / axis.rad_per_count), axis.min_counts), axis.max_counts)
            axis.position, axis.target, axis.pending = float(counts), counts, None

    # -- I/O-free interface -------------------------------------------------------
    def feed(self, data: bytes) -> None:
        for byte in bytes(data):
            if byte in (0x20, 0x0D, 0x0A):
                if self._in:
                    token = bytes(self._in)
                    self._in.clear()
                    self._execute(token)
            else:
                self._in.append(byte)
                if len(self._in) > 4 * _MAX_TOKEN:  # runaway garbage without a terminator
                    self._in.clear()
                    self._reply(token_text="", ok=False, text="Illegal command")

    def poll_output(self) -> bytes:
        """Everything the unit has sent since the last call."""
        return drain(self._out)

    def advance(self, dt_s: float) -> None:
        if not is_time_step(dt_s):
            return
        self.t_s += dt_s
        self.pan.step(dt_s, self.velocity_mode)
        self.tilt.step(dt_s, self.velocity_mode)
        if self._await_pending and self.pan.settled and self.tilt.settled:
            self._await_pending = False
            self._out += b"*\r\n"

    # -- commands -------------------------------------------------------------------
    def _reply(self, token_text: str, ok: bool, text: str = "", verbose: str = "") -> None:
        body = ("* " if ok else "! ") + (verbose if (verbose and not self.terse) else text)
        body = body.rstrip()
        prefix = (token_text + " ") if (self.echo and token_text) else ""
        if not ok:
            self.errors_sent += 1
        self._out += (prefix + body + "\r\n").encode("ascii")

    def _execute(self, raw: bytes) -> None:
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            text = ""
        match = _TOKEN.match(text) if len(raw) <= _MAX_TOKEN else None
        if not match:
            self._reply(token_text=text if text.isprintable() else "", ok=False, text="Illegal command")
            return
        self.commands_received.append(text)
        letters, number = match.group(1).upper(), match.group(2)
        value = int(number) if number is not None else None
        handler = _DISPATCH.get(letters)
        if handler is None:
            self._reply(text, ok=False, text="Illegal command")
            return
        handler(self, text, letters, value)

    def _axis(self, letters: str) -> _Axis:
        return self.pan if letters[0] == "P" else self.tilt

    def _position(self, token: str, letters: str, value: int | None) -> None:
        axis = self._axis(letters)
        if value is None:
            self._reply(token, True, str(round(axis.position)), f"Current {axis.name} position is {round(axis.position)}")
            return
        target = value if letters[1] == "P" else axis.target + value  # PP absolute, PO offset
        if self.limits_enforced and target > axis.max_counts:
            self._reply(token, False, "Maximum", f"Maximum allowable {axis.name} position is {axis.max_counts}")
            return
        if self.limits_enforced and target < axis.min_counts:
            self._reply(token, False, "Minimum", f"Minimum allowable {axis.name} position is {axis.min_counts}")
            return
        if self.velocity_mode:
            self._reply(token, False, "Illegal command", "Position commands need position control mode (CI)")
            return
        if self.immediate:
            axis.target = target
        else:
            axis.pending = target
        self._reply(token, True)

    def _speed(self, token: str, letters: str, value: int | None) -> None:
        axis = self._axis(letters)
        if value is None:
            self._reply(token, True, str(axis.speed), f"Target {axis.name} speed is {axis.speed} positions/sec")
            return
        magnitude = abs(value)
        if magnitude > axis.upper_speed:
            self._reply(token, False, "Maximum", f"Maximum allowable {axis.name} speed is {axis.upper_speed}")
            return
        if value < 0 and not self.velocity_mode:
            self._reply(token, False, "Value", "Negative speeds need velocity control mode (CV)")
            return
        if magnitude < axis.lower_speed and magnitude != 0:
            self._reply(token, False, "Minimum", f"Minimum allowable {axis.name} speed is {axis.lower_speed}")
            return
        axis.speed = value
        self._reply(token, True)

    def _resolution(self, token: str, letters: str, value: int | None) -> None:
        axis = self._axis(letters)
        if value is not None:
            self._reply(token, False, "Illegal command")
            return
        res = f"{axis.resolution_arcsec:.4f}"
        self._reply(token, True, res, f"{res} seconds arc per position")

    def _limit(self, token: str, letters: str, value: int | None) -> None:
        axis = self._axis(letters)
        attribute = "min_counts" if letters[1] == "N" else "max_counts"
        if value is None:
            v = getattr(axis, attribute)
            kind = "Minimum" if letters[1] == "N" else "Maximum"
            self._reply(token, True, str(v), f"{kind} {axis.name} position is {v}")
            return
        setattr(axis, attribute, value)  # user-defined limits
        self._reply(token, True)

    def _simple(self, token: str, letters: str, value: int | None) -> None:
        if value is not None:
            self._reply(token, False, "Illegal command")
            return
        if letters == "ED":
            self.echo = False
        elif letters == "EE":
            self.echo = True
        elif letters == "FT":
            self.terse = True
        elif letters == "FV":
            self.terse = False
        elif letters == "I":
            self.immediate = True
        elif letters == "S":
            self.immediate = False
        elif letters == "CI":
            self.velocity_mode = False
            for axis in (self.pan, self.tilt):
                axis.speed = abs(axis.speed) or 1000
                axis.target = round(axis.position)
        elif letters == "CV":
            self.velocity_mode = True
            for axis in (self.pan, self.tilt):
                axis.speed = 0
        elif letters == "LE":
            self.limits_enforced = True
        elif letters == "LD":
            self.limits_enforced = False
        elif letters == "L":
            self._reply(token, True, "E" if self.limits_enforced else "D", "Limit bounds are " + ("ENABLED" if self.limits_enforced else "DISABLED"))
            return
        elif letters in ("H", "HP", "HT"):
            for axis in ((self.pan, self.tilt) if letters == "H" else (self._axis(letters[1]),)):
                axis.target = round(axis.position)
                axis.pending = None
                if self.velocity_mode:
                    axis.speed = 0
        elif letters == "A":
            for axis in (self.pan, self.tilt):
                if axis.pending is not None:
                    axis.target, axis.pending = axis.pending, None
            if self.echo:
                self._out += b"A "
            self._await_pending = True  # '*' follows when both axes have arrived
            return
        elif letters == "R":
            for axis in (self.pan, self.tilt):
                axis.position, axis.target, axis.pending = 0.0, 0, None
            self._out += b"!T!T!P!P*\r\n"
            return
        elif letters == "V":
            self._reply(token, True, "PTU-D46 emulator (follow) v1.0", "Pan-Tilt Controller emulator (follow project) v1.0")
            return
        # DS, DR, DF: nothing to store in an emulator
        self._reply(token, True)


def _stored(attribute: str):
    """Handler for a plain stored per-axis value (accel, base speed, speed limits)."""

    def handler(self: PtuEmulator, token: str, letters: str, value: int | None) -> None:
        axis = self._axis(letters)
        if value is None:
            self._reply(token, True, str(getattr(axis, attribute)))
            return
        if value < 0:
            self._reply(token, False, "Value")
            return
        setattr(axis, attribute, value)
        self._reply(token, True)

    return handler


_DISPATCH = {
    "PP": PtuEmulator._position,
    "TP": PtuEmulator._position,
    "PO": PtuEmulator._position,
    "TO": PtuEmulator._position,
    "PS": PtuEmulator._speed,
    "TS": PtuEmulator._speed,
    "PA": _stored("accel"),
    "TA": _stored("accel"),
    "PB": _stored("base_speed"),
    "TB": _stored("base_speed"),
    "PU": _stored("upper_speed"),
    "TU": _stored("upper_speed"),
    "PL": _stored("lower_speed"),
    "TL": _stored("lower_speed"),
    "PR": PtuEmulator._resolution,
    "TR": PtuEmulator._resolution,
    "PN": PtuEmulator._limit,
    "PX": PtuEmulator._limit,
    "TN": PtuEmulator._limit,
    "TX": PtuEmulator._limit,
    **{k: PtuEmulator._simple for k in ("ED", "EE", "FT", "FV", "I", "S", "A", "H", "HP", "HT", "CI", "CV", "L", "LE", "LD", "R", "DS", "DR", "DF", "V")},
}
