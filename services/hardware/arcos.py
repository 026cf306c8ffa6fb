"""ARCOS client-server protocol of the Pioneer P3-AT: what the robot sends (SIPs, CONFIG), its
parameters, and the protocol's one namespace.

Pure code (no I/O, no asyncio): the async driver (``pioneer.py``) and the emulator
(``emulators/pioneer.py``) both build on it. The framing (``arcos_framing.py``) and the
client's commands (``arcos_commands.py``) live beside it; their names are re-exported here
so that callers speak of ``arcos.command``, ``arcos.PacketReader``, ``arcos.SIP_MOVING``.

Hand-written: no maintained Python package implements the ARCOS protocol
(AriaCoda is C++ and GPL, the ROS p2os driver is C++ and its checksum check has
an operator-precedence bug that makes it accept every packet). The facts below
come from the public AriaCoda sources (ArRobotPacket, ArCommands, ArRobotParams,
params/p3at.p) and are summarised in shared/docs/protocols.md.

Integers inside packets are little-endian.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Optional

from services.hardware.arcos_commands import (  # noqa: F401  re-exported: the protocol's one namespace
    ARG_INT_NEG, ARG_INT_POS, ARG_STR, CLOSE, COMMAND_NAMES, CONFIG, E_STOP, ENABLE, HOSTBAUD, HOSTBAUD_CODES,
    NO_ARGUMENT, OPEN, PULSE, RVEL, SONAR, STOP, SYNC0, SYNC1, SYNC2, VEL, VEL2, command, command_body_fault,
    decode_command, int_arg, split_vel2, str_arg, vel2_command,
)
from services.hardware.arcos_framing import (  # noqa: F401  re-exported
    HEADER, MAX_LEN, MIN_LEN, PacketError, PacketReader, checksum, frame,
)

# --- server packet types ---------------------------------------------------------
SIP_STOPPED = 0x32
SIP_MOVING = 0x33
SIP_TYPES = (SIP_STOPPED, SIP_MOVING)
CONFIG_PACKET = 0x20
ENCODER_PACKET = 0x90
IO_PACKET = 0xF0


# =============================================================================
# Robot parameters and the SIP
# =============================================================================


@dataclass(frozen=True)
class RobotParams:
    """Conversion factors of one Pioneer subclass (AriaCoda params/<subclass>.p).

    AngleConv is 2 pi / 4096 rad per unit (the .p files round it to 0.00153).
    ``DiffConv`` relates wheel speeds to yaw rate: omega [rad/s] = (right - left) [mm/s] / 2 * DiffConv.
    """

    subclass: str
    dist_conv: float  # robot position units -> mm
    angle_conv: float = 2.0 * math.pi / 4096.0  # robot angle units -> rad
    vel_conv: float = 1.0  # robot velocity units -> mm/s
    range_conv: float = 1.0  # sonar units -> mm
    diff_conv: float = 0.0034
    vel2_divisor: float = 20.0  # mm/s per VEL2 unit


#: Known subclasses. ``p3at-sh`` (the newer SH controller) reports positions in mm.
PARAMS = {
    "p3at": RobotParams("p3at", dist_conv=0.465),
    "p3at-sh": RobotParams("p3at-sh", dist_conv=1.0),
}


def params_for(subclass: str) -> RobotParams:
    """Conversion factors for the subclass named in the SYNC2 reply (case-insensitive)."""
    key = subclass.strip().lower()
    if key not in PARAMS:
        raise KeyError(f"unknown Pioneer subclass {subclass!r} (known: {', '.join(sorted(PARAMS))})")
    return PARAMS[key]


def parse_sync2(body: bytes) -> tuple[str, str, str]:
    """The SYNC2 reply's three NUL-terminated strings: (name, class, subclass)."""
    if not body or body[0] != SYNC2:
        raise PacketError("not a SYNC2 reply")
    parts = bytes(body[1:]).split(b"\x00")
    if len(parts) < 4:  # three strings, each terminated, leaves a trailing empty part
        raise PacketError(f"SYNC2 reply carries {len(parts) - 1} strings, expected 3")
    try:
        name, klass, subclass = (p.decode("ascii") for p in parts[:3])
    except UnicodeDecodeError as error:
        raise PacketError(f"SYNC2 reply is not ASCII: {error}") from None
    return name, klass, subclass


def sync2_reply(name: str, klass: str, subclass: str) -> bytes:
    """The complete SYNC2 reply packet (emulator side)."""
    return frame(bytes([SYNC2]) + b"".join(s.encode("ascii") + b"\x00" for s in (name, klass, subclass)))


# Offsets of the standard SIP inside the *body* (ID at 0); protocols.md gives them from the
# packet start, where the ID sits at offset 3.
_SIP_FIXED = struct.Struct("<HHhhhBHhHB B")  # xpos ypos th lvel rvel batt stallbump control flags compass sonar_n
_SIP_FIXED_END = 1 + _SIP_FIXED.size  # 20 in the body (23 from the packet start): first sonar reading
_SIP_OPTIONAL = struct.Struct("<BBBBBHBhH")  # grip anport analog digin digout batt_x10 charge rotvel faults


@dataclass
class RawSip:
    """A standard SIP exactly as the robot sent it, in robot units (little-endian fields)."""

    moving: bool
    xpos: int  # 15-bit, wraps at 0x8000
    ypos: int
    thpos: int  # robot angle units (4096 per turn)
    left_vel: int  # VelConv units
    right_vel: int
    battery_decivolts: int
    stall_bumpers: int
    control: int
    flags: int
    compass: int
    sonars: list[tuple[int, int]]  # (number, range in RangeConv units)
    battery_x10: int | None = None  # optional trailing field: battery in 0.1 V as u16
    rotvel_deci_deg_s: int | None = None  # optional: rotational velocity in 0.1 deg/s
    fault_flags: int | None = None

    @property
    def left_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0001)

    @property
    def right_stall(self) -> bool:
        return bool(self.stall_bumpers & 0x0100)

    @property
    def rear_bumpers(self) -> int:
        return (self.stall_bumpers >> 1) & 0x7F

    @property
    def front_bumpers(self) -> int:
        return (self.stall_bumpers >> 9) & 0x7F

    @property
    def motors_enabled(self) -> bool:
        return bool(self.flags & 0x0001)

    @property
    def estop(self) -> bool:
        return bool(self.flags & 0x0020)


def _sip_fault(body: bytes) -> Optional[str]:
    """Why ``body`` is not a standard SIP (None: it is one)."""
    if not body or body[0] not in SIP_TYPES:
        return "not a standard SIP"
    if len(body) < _SIP_FIXED_END:
        return f"SIP of {len(body)} bytes, at least {_SIP_FIXED_END} needed"
    n_sonar = body[_SIP_FIXED_END - 1]
    if len(body) < _SIP_FIXED_END + 3 * n_sonar:
        return f"SIP claims {n_sonar} sonar readings but has room for {(len(body) - _SIP_FIXED_END) // 3}"
    return None


def server_body_fault(body: bytes) -> Optional[str]:
    """Why no robot sends this body to a client that sends only the driver's commands, or
    None when one may: the handshake's echoes (SYNC0 and SYNC1 alone, SYNC2 with its three
    strings), a standard SIP (0x32/0x33) with room for its fixed fields and its sonar
    readings, the CONFIG, ENCODER and IO packets. Any other type, or a SIP too short for
    what it claims, is refused by the reader (arcos_framing.PacketReader) like a bad
    checksum: a one-byte ``0xFA`` "packet" made of noise must not swallow the next header."""
    if not body:
        return "empty packet"
    kind = body[0]
    if kind in (SYNC0, SYNC1):
        return None if len(body) == 1 else f"SYNC{kind} echo of {len(body)} bytes"
    if kind == SYNC2:
        try:
            parse_sync2(body)
        except PacketError as error:
            return str(error)
        return None
    if kind in SIP_TYPES:
        return _sip_fault(body)
    if kind in (CONFIG_PACKET, ENCODER_PACKET, IO_PACKET):
        return None
    return f"unknown packet type 0x{kind:02X}"


def parse_sip(body: bytes) -> RawSip:
    """Decode a standard SIP body (type 0x32/0x33). Raises PacketError on a malformed one."""
    fault = _sip_fault(body)
    if fault is not None:
        raise PacketError(fault)
    (xpos, ypos, th, lvel, rvel, batt, stall, control, flags, compass, n_sonar) = _SIP_FIXED.unpack_from(body, 1)
    offset = _SIP_FIXED_END
    sonars = []
    for _ in range(n_sonar):
        number, rng = struct.unpack_from("<BH", body, offset)
        sonars.append((number, rng))
        offset += 3
    sip = RawSip(
        moving=body[0] == SIP_MOVING,
        xpos=xpos & 0x7FFF,
        ypos=ypos & 0x7FFF,
        thpos=th,
        left_vel=lvel,
        right_vel=rvel,
        battery_decivolts=batt,
        stall_bumpers=stall,
        control=control,
        flags=flags,
        compass=compass,
        sonars=sonars,
    )
    if len(body) >= offset + _SIP_OPTIONAL.size:
        (_grip, _anport, _analog, _digin, _digout, batt_x10, _charge, rotvel, faults) = _SIP_OPTIONAL.unpack_from(body, offset)
        sip.battery_x10, sip.rotvel_deci_deg_s, sip.fault_flags = batt_x10, rotvel, faults
    return sip


def build_sip(sip: RawSip) -> bytes:
    """Encode a standard SIP (emulator side), with the optional trailing fields when set."""
    body = bytes([SIP_MOVING if sip.moving else SIP_STOPPED]) + _SIP_FIXED.pack(
        sip.xpos & 0x7FFF,
        sip.ypos & 0x7FFF,
        _s16(sip.thpos),
        _s16(sip.left_vel),
        _s16(sip.right_vel),
        max(0, min(255, sip.battery_decivolts)),
        sip.stall_bumpers & 0xFFFF,
        _s16(sip.control),
        sip.flags & 0xFFFF,
        sip.compass & 0xFF,
        len(sip.sonars),
    )
    body += b"".join(struct.pack("<BH", n, r & 0xFFFF) for n, r in sip.sonars)
    if sip.battery_x10 is not None:
        body += _SIP_OPTIONAL.pack(
            0, 0, 0, 0, 0, sip.battery_x10 & 0xFFFF, 0, _s16(sip.rotvel_deci_deg_s or 0), (sip.fault_flags or 0) & 0xFFFF
        )
    return frame(body)


@dataclass(frozen=True)
class RobotConfig:
    """The start of the CONFIG packet (type 0x20), the reply to the CONFIG command: what
    the firmware's FLASH says, as far as the ``WatchDog`` field (AriaCoda
    ArConfigPacketReader reads the same fields in this order; the rest, PID gains and
    more, is not needed here). Integers are little-endian u16, strings NUL-terminated."""

    robot_type: str
    subtype: str
    serial_number: str
    rot_vel_top_deg_s: int
    trans_vel_top_mm_s: int
    rot_accel_top: int
    trans_accel_top: int
    pwm_max: int
    name: str
    sip_cycle_ms: int
    host_baud_code: int
    aux_baud_code: int
    has_gripper: int
    front_sonar: int
    rear_sonar: int
    low_battery_decivolts: int
    rev_count: int
    watchdog_ms: int  # the firmware watchdog: no command for this long stops the robot

    @property
    def watchdog_s(self) -> float:
        return self.watchdog_ms / 1000.0


#: The layout of :class:`RobotConfig` in the packet body after the type byte: ``s`` a string,
#: ``B`` a byte, ``H`` a u16 (field order of ArConfigPacketReader::packetHandler).
_CONFIG_LAYOUT = "sssBHHHHHsBBBHHBHHH"
_CONFIG_FIELDS = ("robot_type", "subtype", "serial_number", None, "rot_vel_top_deg_s", "trans_vel_top_mm_s",
                  "rot_accel_top", "trans_accel_top", "pwm_max", "name", "sip_cycle_ms", "host_baud_code",
                  "aux_baud_code", "has_gripper", "front_sonar", "rear_sonar", "low_battery_decivolts",
                  "rev_count", "watchdog_ms")


def parse_config(body: bytes) -> RobotConfig:
    """Decode a CONFIG packet body (type 0x20) as far as the watchdog. PacketError when it
    is not one, is truncated before the watchdog, or a string is not ASCII."""
    if not body or body[0] != CONFIG_PACKET:
        raise PacketError("not a CONFIG packet")
    values: dict = {}
    offset = 1
    for kind, name in zip(_CONFIG_LAYOUT, _CONFIG_FIELDS):
        if kind == "s":
            end = body.find(b"\x00", offset)
            if end < 0:
                raise PacketError(f"CONFIG packet truncated in the string {name}")
            try:
                value = bytes(body[offset:end]).decode("ascii")
            except UnicodeDecodeError:
                raise PacketError(f"CONFIG packet: {name} is not ASCII") from None
            offset = end + 1
        else:
            size = 1 if kind == "B" else 2
            if len(body) < offset + size:
                raise PacketError(f"CONFIG packet of {len(body)} bytes ends before {name or 'a byte'}")
            (value,) = struct.unpack_from("<" + kind, body, offset)
            offset += size
        if name is not None:
            values[name] = value
    return RobotConfig(**values)


def build_config(config: RobotConfig) -> bytes:
    """The complete CONFIG packet (emulator side): the fields of :class:`RobotConfig`, then
    zeros for the fields after the watchdog that AriaCoda also reads (its reader stops at
    the packet's end either way)."""
    body = bytearray([CONFIG_PACKET])
    for kind, name in zip(_CONFIG_LAYOUT, _CONFIG_FIELDS):
        value = getattr(config, name) if name is not None else 0
        if kind == "s":
            body += value.encode("ascii") + b"\x00"
        else:
            body += struct.pack("<" + kind, max(0, min(0xFF if kind == "B" else 0xFFFF, int(value))))
    body += bytes(30)  # NormalMPacs .. TransKI, bumpers, charger ...: not modelled
    return frame(bytes(body))


def _s16(value: int) -> int:
    return max(-32768, min(32767, int(value)))


# =============================================================================
# Velocity unit conversion at the edge (the limits: shared/platform.py)
# =============================================================================


def velocity_commands(v_m_s: float, omega_rad_s: float) -> bytes:
    """VEL (mm/s) then RVEL (deg/s), both rounded to integers: the bytes to send."""
    return command(VEL, round(v_m_s * 1000.0)) + command(RVEL, round(math.degrees(omega_rad_s)))
