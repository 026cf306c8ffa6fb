"""ARCOS client commands: their numbers, typed arguments, encoding, decoding, and which bodies a client sends.

Pure code (no I/O). Numbers and argument kinds from AriaCoda's ArCommands.h. Command
arguments are typed: 0x3B positive int, 0x1B negative int (the magnitude follows as u16
little-endian), 0x2B string (length byte, then characters).

Worked examples (tests check them byte for byte): ENABLE 1 = ``FA FB 06 04 3B 01 00 05 3B``;
VEL 300 = ``FA FB 06 0B 3B 2C 01 37 3C``; SYNC0 = ``FA FB 03 00 00 00``.
"""
from __future__ import annotations

import struct
from typing import Optional

from services.hardware.arcos_framing import PacketError, frame

# --- command numbers (ArCommands.h) ---------------------------------------------
PULSE = 0
OPEN = 1
CLOSE = 2
SYNC0, SYNC1, SYNC2 = 0, 1, 2  # during the handshake the same numbers mean SYNC0..2
ENABLE = 4
VEL = 11
CONFIG = 18
RVEL = 21
SONAR = 28
STOP = 29
VEL2 = 32
HOSTBAUD = 50
E_STOP = 55
SIM_RESET = 225  # MobileSim: reset the simulated robot and its odometry
SIM_STAT = 237  # MobileSim: ask for a SIMSTAT packet

COMMAND_NAMES = {
    PULSE: "PULSE", OPEN: "OPEN", CLOSE: "CLOSE", ENABLE: "ENABLE", VEL: "VEL",
    CONFIG: "CONFIG", RVEL: "RVEL", SONAR: "SONAR", STOP: "STOP", VEL2: "VEL2",
    HOSTBAUD: "HOSTBAUD", E_STOP: "E_STOP",
}

#: Commands a client sends without an argument (ArCommands.h marks them "none"; CONFIG and
#: STOP are sent both ways). Every other command carries a typed argument.
NO_ARGUMENT = frozenset({PULSE, OPEN, CLOSE, CONFIG, STOP, E_STOP, SIM_RESET, SIM_STAT})

#: HOSTBAUD argument for each host baud rate (ArCommands.h: 0 = 9600 ... 4 = 115200).
HOSTBAUD_CODES = {9600: 0, 19200: 1, 38400: 2, 57600: 3, 115200: 4}

ARG_INT_POS = 0x3B
ARG_INT_NEG = 0x1B
ARG_STR = 0x2B


def int_arg(value: int) -> bytes:
    """A typed integer argument: 0x3B/0x1B then the magnitude as u16 little-endian."""
    value = int(value)
    magnitude = abs(value)
    if magnitude > 0xFFFF:
        raise ValueError(f"ARCOS integer argument {value} does not fit 16 bits")
    return bytes([ARG_INT_NEG if value < 0 else ARG_INT_POS]) + struct.pack("<H", magnitude)


def str_arg(text: str | bytes) -> bytes:
    raw = text.encode("ascii") if isinstance(text, str) else bytes(text)
    if len(raw) > 0xFF:
        raise ValueError("ARCOS string argument longer than 255 bytes")
    return bytes([ARG_STR, len(raw)]) + raw


def command(number: int, arg: int | str | None = None) -> bytes:
    """A complete command packet: ``command(VEL, 300)``, ``command(PULSE)``."""
    if not 0 <= number <= 0xFF:
        raise ValueError(f"command number {number}")
    if arg is None:
        args = b""
    elif isinstance(arg, str):
        args = str_arg(arg)
    else:
        args = int_arg(arg)
    return frame(bytes([number]) + args)


def vel2_command(left_units: int, right_units: int) -> bytes:
    """VEL2: left wheel in the high byte, right wheel in the low byte, each a signed byte in
    Vel2Divisor units (AriaCoda com2Bytes sends them as one positive-typed int)."""
    for name, v in (("left", left_units), ("right", right_units)):
        if not -128 <= v <= 127:
            raise ValueError(f"VEL2 {name} {v} outside a signed byte")
    packed = ((left_units & 0xFF) << 8) | (right_units & 0xFF)
    return frame(bytes([VEL2, ARG_INT_POS]) + struct.pack("<H", packed))


def command_body_fault(body: bytes) -> Optional[str]:
    """Why no client sends this command body, or None when one may: a bare number that is
    not a no-argument command, an unknown argument type byte, or an argument whose length
    does not fit its type (an int is exactly two bytes, a string exactly its length byte).
    The reader (arcos_framing.PacketReader) refuses such a body like a bad checksum."""
    if not body:
        return "empty command"
    number = body[0]
    if len(body) == 1:
        return None if number in NO_ARGUMENT else f"command {number} without its argument"
    kind = body[1]
    if kind in (ARG_INT_POS, ARG_INT_NEG):
        return None if len(body) == 4 else f"command {number}: integer argument of {len(body) - 2} bytes, not 2"
    if kind == ARG_STR:
        if len(body) >= 3 and len(body) == 3 + body[2]:
            return None
        return f"command {number}: string argument does not match its length byte"
    return f"command {number}: unknown argument type 0x{kind:02X}"


def decode_command(body: bytes) -> tuple[int, int | bytes | None]:
    """Split a client command body into (number, argument): int, raw string bytes, or None.
    PacketError (with :func:`command_body_fault`'s reason) for a body no client sends.

    VEL2's argument comes back as the packed u16 (see :func:`split_vel2`).
    """
    fault = command_body_fault(body)
    if fault is not None:
        raise PacketError(fault)
    number = body[0]
    if len(body) == 1:
        return number, None
    if body[1] == ARG_STR:
        return number, bytes(body[3:])
    (magnitude,) = struct.unpack_from("<H", body, 2)
    return number, -magnitude if body[1] == ARG_INT_NEG else magnitude


def split_vel2(packed: int) -> tuple[int, int]:
    """The packed VEL2 argument as (left, right) signed bytes."""
    def signed(b: int) -> int:
        return b - 256 if b >= 128 else b

    return signed((packed >> 8) & 0xFF), signed(packed & 0xFF)
