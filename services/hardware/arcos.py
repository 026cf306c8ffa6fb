"""ARCOS client-server protocol of the Pioneer P3-AT: framing, commands, SIP parsing.

Pure code (no I/O, no asyncio): the async driver (``pioneer.py``) and the
emulator (``emulators/pioneer.py``) both build on it.

Hand-written: no maintained Python package implements the ARCOS protocol
(AriaCoda is C++ and GPL, the ROS p2os driver is C++ and its checksum check has
an operator-precedence bug that makes it accept every packet). The facts below
come from the public AriaCoda sources (ArRobotPacket, ArCommands, ArRobotParams,
params/p3at.p) and are summarised in shared/docs/protocols.md.

Packet framing::

    FA FB  LEN  ID  args...  CKhi CKlo

``LEN`` counts every byte after itself, checksum included, so
``LEN = 1 + len(args) + 2``. The checksum runs over ``ID .. last arg``:

    ck = sum of big-endian 16-bit words (b[0] << 8 | b[1]) + ..., masked to 0xFFFF;
    an odd final byte is XORed into ck.

Integers inside packets are little-endian. Command arguments are typed:
0x3B positive int, 0x1B negative int (the magnitude follows as u16), 0x2B string
(length byte, then characters).

Worked examples (tests check them byte for byte):
ENABLE 1 = ``FA FB 06 04 3B 01 00 05 3B``; VEL 300 = ``FA FB 06 0B 3B 2C 01 37 3C``;
SYNC0 = ``FA FB 03 00 00 00``.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

HEADER = b"\xFA\xFB"
#: Largest LEN byte accepted. ArRobotPacket holds at most 200 bytes.
MAX_LEN = 200
MIN_LEN = 3  # an ID and the two checksum bytes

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

COMMAND_NAMES = {
    PULSE: "PULSE", OPEN: "OPEN", CLOSE: "CLOSE", ENABLE: "ENABLE", VEL: "VEL",
    CONFIG: "CONFIG", RVEL: "RVEL", SONAR: "SONAR", STOP: "STOP", VEL2: "VEL2",
    HOSTBAUD: "HOSTBAUD", E_STOP: "E_STOP",
}

#: HOSTBAUD argument for each host baud rate (ArCommands.h: 0 = 9600 ... 4 = 115200).
HOSTBAUD_CODES = {9600: 0, 19200: 1, 38400: 2, 57600: 3, 115200: 4}

ARG_INT_POS = 0x3B
ARG_INT_NEG = 0x1B
ARG_STR = 0x2B

# --- server packet types ---------------------------------------------------------
SIP_STOPPED = 0x32
SIP_MOVING = 0x33
SIP_TYPES = (SIP_STOPPED, SIP_MOVING)
CONFIG_PACKET = 0x20
ENCODER_PACKET = 0x90
IO_PACKET = 0xF0


class PacketError(ValueError):
    """A packet body that cannot be what it claims to be (too short, bad field)."""


# =============================================================================
# Framing
# =============================================================================


def checksum(body: bytes) -> int:
    """ARCOS checksum of ``body`` (ID and arguments; header, LEN and checksum excluded).

    ck = (sum over i of (b[2i] << 8 | b[2i+1])) & 0xFFFF, then ck ^= b[-1] when len(body) is odd.
    """
    n = len(body)
    total = 0
    for i in range(0, n - 1, 2):
        total = (total + ((body[i] << 8) | body[i + 1])) & 0xFFFF
    if n % 2:
        total ^= body[-1]
    return total


def frame(body: bytes) -> bytes:
    """Wrap a body (ID + args) into a complete packet: header, LEN, body, checksum (big-endian)."""
    body = bytes(body)
    if not 1 <= len(body) <= MAX_LEN - 2:
        raise ValueError(f"ARCOS body of {len(body)} bytes (1..{MAX_LEN - 2})")
    return HEADER + bytes([len(body) + 2]) + body + struct.pack(">H", checksum(body))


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


def decode_command(body: bytes) -> tuple[int, int | bytes | None]:
    """Split a client command body into (number, argument): int, raw string bytes, or None.

    VEL2's argument comes back as the packed u16 (see :func:`split_vel2`).
    """
    if not body:
        raise PacketError("empty command")
    number = body[0]
    if len(body) == 1:
        return number, None
    kind = body[1]
    if kind in (ARG_INT_POS, ARG_INT_NEG):
        if len(body) < 4:
            raise PacketError(f"command {number}: truncated integer argument")
        (magnitude,) = struct.unpack_from("<H", body, 2)
        return number, -magnitude if kind == ARG_INT_NEG else magnitude
    if kind == ARG_STR:
        if len(body) < 3 or len(body) < 3 + body[2]:
            raise PacketError(f"command {number}: truncated string argument")
        return number, bytes(body[3 : 3 + body[2]])
    raise PacketError(f"command {number}: unknown argument type 0x{kind:02X}")


def split_vel2(packed: int) -> tuple[int, int]:
    """The packed VEL2 argument as (left, right) signed bytes."""
    def signed(b: int) -> int:
        return b - 256 if b >= 128 else b

    return signed((packed >> 8) & 0xFF), signed(packed & 0xFF)


@dataclass
class PacketReader:
    """Resynchronising packet reader: bytes in, checksum-verified bodies (ID + payload) out.

    Survives noise, truncated packets and bad checksums without losing a valid packet
    that follows them: on any failure it discards only the first header byte and
    searches again, so a header-like pair inside noise (or a truncated packet whose LEN
    swallows the start of the next one) delays but never hides the valid packet behind it.

    Every rejection is counted in ``rejected``, broken down in ``rejected_by_reason``,
    and described in ``errors`` (the caller logs and clears them; at most 100 are kept).
    Bytes skipped while hunting for a header are counted in ``skipped_bytes`` (not as
    packets).
    """

    rejected: int = 0
    accepted: int = 0
    skipped_bytes: int = 0
    errors: list[str] = field(default_factory=list)
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    _buffer: bytearray = field(default_factory=bytearray, repr=False)

    def _reject(self, reason: str, detail: str) -> None:
        self.rejected += 1
        self.rejected_by_reason[reason] = self.rejected_by_reason.get(reason, 0) + 1
        if len(self.errors) < 100:
            self.errors.append(detail)
        del self._buffer[:1]  # drop the 0xFA only: a real packet may start right after it

    def feed(self, data: bytes) -> list[bytes]:
        """Add bytes; return every complete valid body now available, in order."""
        self._buffer += data
        out: list[bytes] = []
        buf = self._buffer
        while True:
            start = buf.find(HEADER)
            if start < 0:
                # keep a trailing 0xFA: it may be the first half of a header
                keep = 1 if buf.endswith(HEADER[:1]) else 0
                self.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return out
            if start:
                self.skipped_bytes += start
                del buf[:start]
            if len(buf) < 3:
                return out
            length = buf[2]
            if not MIN_LEN <= length <= MAX_LEN:
                self._reject("length", f"LEN byte {length} outside {MIN_LEN}..{MAX_LEN}")
                continue
            if len(buf) < 3 + length:
                return out  # wait for the rest
            body = bytes(buf[3 : 1 + length])
            (received,) = struct.unpack_from(">H", buf, 1 + length)
            expected = checksum(body)
            if received != expected:
                self._reject(
                    "checksum",
                    f"packet 0x{body[0]:02X} LEN {length}: checksum 0x{received:04X}, expected 0x{expected:04X}",
                )
                continue
            del buf[: 3 + length]
            self.accepted += 1
            out.append(body)

    def clear(self) -> None:
        self._buffer.clear()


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


def parse_sip(body: bytes) -> RawSip:
    """Decode a standard SIP body (type 0x32/0x33). Raises PacketError on a malformed one."""
    if not body or body[0] not in SIP_TYPES:
        raise PacketError("not a standard SIP")
    if len(body) < _SIP_FIXED_END:
        raise PacketError(f"SIP of {len(body)} bytes, at least {_SIP_FIXED_END} needed")
    (xpos, ypos, th, lvel, rvel, batt, stall, control, flags, compass, n_sonar) = _SIP_FIXED.unpack_from(body, 1)
    offset = _SIP_FIXED_END
    if len(body) < offset + 3 * n_sonar:
        raise PacketError(f"SIP claims {n_sonar} sonar readings but has room for {(len(body) - offset) // 3}")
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


def wrap_angle(theta: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (theta + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class Odometer:
    """Unwraps the SIP's 15-bit positions into continuous odometry in metres.

    The first SIP's raw position is read as a signed 15-bit number (so a robot a little
    behind its origin does not appear 15 km away); every later SIP adds the shortest
    modular step from the previous raw value (like p2os' PositionChange), so the
    position keeps counting across the 0x8000 wrap.
    """

    params: RobotParams
    _raw: tuple[int, int] | None = None
    _x_units: int = 0
    _y_units: int = 0

    @staticmethod
    def _step(previous: int, current: int) -> int:
        delta = (current - previous) & 0x7FFF
        return delta - 0x8000 if delta >= 0x4000 else delta

    @staticmethod
    def _signed15(value: int) -> int:
        return value - 0x8000 if value >= 0x4000 else value

    def update(self, sip: RawSip) -> tuple[float, float, float]:
        """(x_m, y_m, theta_rad) after this SIP."""
        if self._raw is None:
            self._x_units, self._y_units = self._signed15(sip.xpos), self._signed15(sip.ypos)
        else:
            self._x_units += self._step(self._raw[0], sip.xpos)
            self._y_units += self._step(self._raw[1], sip.ypos)
        self._raw = (sip.xpos, sip.ypos)
        scale = self.params.dist_conv / 1000.0
        return self._x_units * scale, self._y_units * scale, wrap_angle(sip.thpos * self.params.angle_conv)

    def reset(self) -> None:
        self._raw = None


@dataclass(frozen=True)
class SipState:
    """A SIP in SI units, with the unwrapped odometry: what the driver hands upward."""

    x_m: float
    y_m: float
    theta_rad: float
    left_m_s: float
    right_m_s: float
    v_m_s: float
    omega_rad_s: float
    battery_v: float
    stall_left: bool
    stall_right: bool
    front_bumpers: int
    rear_bumpers: int
    motors_enabled: bool
    estop: bool
    moving: bool

    @property
    def stalled(self) -> bool:
        return self.stall_left or self.stall_right

    @property
    def bumpers(self) -> int:
        """Front bumpers in bits 8-14, rear in bits 0-6 (any set bit = a bumper pressed)."""
        return (self.front_bumpers << 8) | self.rear_bumpers


def sip_state(sip: RawSip, odometer: Odometer) -> SipState:
    """Convert a raw SIP to SI units. Yaw rate from the wheels: (r - l) / 2 * DiffConv,
    or the optional rotational-velocity field (0.1 deg/s) when the SIP carries it."""
    p = odometer.params
    x, y, theta = odometer.update(sip)
    left = sip.left_vel * p.vel_conv / 1000.0
    right = sip.right_vel * p.vel_conv / 1000.0
    if sip.rotvel_deci_deg_s is not None:
        omega = math.radians(sip.rotvel_deci_deg_s / 10.0)
    else:
        omega = (right - left) * 1000.0 / 2.0 * p.diff_conv
    battery = sip.battery_x10 / 10.0 if sip.battery_x10 else sip.battery_decivolts / 10.0
    return SipState(
        x_m=x,
        y_m=y,
        theta_rad=theta,
        left_m_s=left,
        right_m_s=right,
        v_m_s=(left + right) / 2.0,
        omega_rad_s=omega,
        battery_v=battery,
        stall_left=sip.left_stall,
        stall_right=sip.right_stall,
        front_bumpers=sip.front_bumpers,
        rear_bumpers=sip.rear_bumpers,
        motors_enabled=sip.motors_enabled,
        estop=sip.estop,
        moving=sip.moving,
    )


# =============================================================================
# Velocity unit conversion at the edge (the limits: shared/platform.py)
# =============================================================================


def velocity_commands(v_m_s: float, omega_rad_s: float) -> bytes:
    """VEL (mm/s) then RVEL (deg/s), both rounded to integers: the bytes to send."""
    return command(VEL, round(v_m_s * 1000.0)) + command(RVEL, round(math.degrees(omega_rad_s)))
