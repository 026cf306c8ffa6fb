"""Message schemas of the bus: typed dataclasses with strict msgpack encode/decode.

Conventions (ROS REP-103):
- SI units: metres, radians, seconds, m/s, rad/s.
- Camera optical frame: z forward, x right, y down. A pose measurement's
  ``tx, ty, tz`` are the template plane's origin in that frame; ``yaw`` is the
  rotation about the camera's y axis (thesis eq. 3.3.12, phi = atan(r13/r33)).
- Robot base frame: x forward, y left, z up; ``theta`` counter-clockwise.
- PTU: ``pan`` positive to the left (counter-clockwise seen from above),
  ``tilt`` positive up, both radians, zero looking straight ahead.

Every message carries a header: ``seq`` (per publisher), ``stamp`` (wall-clock
seconds, ``time.time()``, when the message was made) and ``capture_stamp``
(the capture time of the camera frame it descends from, for latency accounting
end to end; equal to ``stamp`` for messages that descend from no frame).

Decoding is strict: anything that is not exactly a message of the expected type
and schema version, with every field present, of the right type and finite,
raises :class:`MessageError`. Services catch it, count it and drop the payload.

One message is not msgpack: :class:`FrameRef`, the bus's local frame descriptor, is a fixed
``struct`` (same version, header and strictness) because it is on every frame's latency path.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import struct
import time
import typing
from dataclasses import dataclass, field
from typing import Any, ClassVar, Optional

import msgpack

from shared import frame_ring

SCHEMA_VERSION = 1

#: Largest payload accepted for any message (a 1280x960 BGR frame fits).
MAX_PAYLOAD_BYTES = 4 * 1024 * 1024
#: Largest payload accepted for messages that are not frames.
MAX_SMALL_PAYLOAD_BYTES = 64 * 1024

FRAME_ENCODINGS = {"bgr8": 3, "mono8": 1}


class MessageError(ValueError):
    """A payload that is not a valid message of the expected type."""


def frame_shape(width: int, height: int, encoding: str) -> tuple[int, ...]:
    """The array shape of a frame's pixels: (height, width, 3) for bgr8, (height, width) for mono8."""
    channels = FRAME_ENCODINGS[encoding]
    return (height, width, channels) if channels > 1 else (height, width)


@dataclass
class Header:
    seq: int = 0
    stamp: float = 0.0
    capture_stamp: float = 0.0


def now() -> float:
    return time.time()


@dataclass
class Message:
    """Base of all messages. Subclasses set ``TYPE`` and add fields after ``header``."""

    TYPE: ClassVar[str] = "message"
    MAX_BYTES: ClassVar[int] = MAX_SMALL_PAYLOAD_BYTES

    header: Header = field(default_factory=Header)

    def validate(self) -> None:
        """Extra semantic checks beyond field types; raise MessageError."""

    # -- encoding ---------------------------------------------------------
    def to_dict(self) -> dict:
        out: dict[str, Any] = {"v": SCHEMA_VERSION, "t": self.TYPE}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "header":
                value = [value.seq, value.stamp, value.capture_stamp]
            out[f.name] = value
        return out

    def encode(self) -> bytes:
        raw = self.to_dict()
        hints = _hints(type(self))
        for name, value in raw.items():  # the sender obeys the same rules as the receiver
            if name not in ("v", "t"):
                _check(self.TYPE, name, hints[name], value)
        self.validate()
        try:
            return msgpack.packb(raw, use_bin_type=True)
        except (OverflowError, TypeError, ValueError) as error:
            raise MessageError(f"{self.TYPE}: cannot encode: {error}") from None

    # -- decoding ---------------------------------------------------------
    @classmethod
    def decode(cls, payload: bytes | bytearray | memoryview):
        """Strictly decode ``payload`` as a ``cls`` message, or raise MessageError."""
        if not isinstance(payload, (bytes, bytearray, memoryview)):
            raise MessageError(f"payload is {type(payload).__name__}, not bytes")
        if len(payload) > cls.MAX_BYTES:
            raise MessageError(f"{cls.TYPE}: payload of {len(payload)} bytes exceeds {cls.MAX_BYTES}")
        try:
            raw = msgpack.unpackb(
                bytes(payload),
                raw=False,
                strict_map_key=True,
                max_bin_len=cls.MAX_BYTES,
                max_str_len=4096,
                max_array_len=4096,
                max_map_len=256,
                max_ext_len=0,
            )
        except Exception as error:  # msgpack raises several unrelated types
            raise MessageError(f"{cls.TYPE}: not msgpack: {type(error).__name__}: {error}") from None
        return cls.from_dict(raw)

    @classmethod
    def from_dict(cls, raw: Any):
        _check_envelope(cls.TYPE, raw)
        hints = _hints(cls)
        names = {f.name for f in dataclasses.fields(cls)}
        extra = set(raw) - names - {"v", "t"}
        if extra:
            raise MessageError(f"{cls.TYPE}: unknown fields {sorted(map(str, extra))}")
        values = {}
        for name in names:
            if name not in raw:
                raise MessageError(f"{cls.TYPE}: missing field {name!r}")
            values[name] = _check(cls.TYPE, name, hints[name], raw[name])
        msg = cls(**values)
        msg.validate()
        return msg


def _check_envelope(mtype: str, raw: Any) -> None:
    """A decoded payload must be a map of this schema version and message type."""
    if not isinstance(raw, dict):
        raise MessageError(f"{mtype}: payload is a {type(raw).__name__}, not a map")
    if raw.get("v") != SCHEMA_VERSION:
        raise MessageError(f"{mtype}: schema version {raw.get('v')!r}, expected {SCHEMA_VERSION}")
    if raw.get("t") != mtype:
        raise MessageError(f"expected a {mtype} message, got {raw.get('t')!r}")


_HINT_CACHE: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINT_CACHE:
        _HINT_CACHE[cls] = typing.get_type_hints(cls)
    return _HINT_CACHE[cls]


def _int(mtype: str, name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise MessageError(f"{mtype}.{name}: expected int, got {type(value).__name__}")
    return value


def _float(mtype: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MessageError(f"{mtype}.{name}: expected float, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise MessageError(f"{mtype}.{name}: not finite ({value})")
    return value


def _str(mtype: str, name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise MessageError(f"{mtype}.{name}: expected str, got {type(value).__name__}")
    return value


def _check(mtype: str, name: str, hint: Any, value: Any) -> Any:
    """Check ``value`` against the annotation ``hint``; return it converted (header, floats)."""
    where = f"{mtype}.{name}"
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Header:
        if not (isinstance(value, (list, tuple)) and len(value) == 3):
            raise MessageError(f"{where}: header must be [seq, stamp, capture_stamp]")
        seq = _check(mtype, "header.seq", int, value[0])
        stamp = _check(mtype, "header.stamp", float, value[1])
        capture = _check(mtype, "header.capture_stamp", float, value[2])
        return Header(seq, stamp, capture)
    if origin is typing.Union:  # Optional[X]
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _check(mtype, name, inner[0], value)
    if hint is bool:
        if not isinstance(value, bool):
            raise MessageError(f"{where}: expected bool, got {type(value).__name__}")
        return value
    if hint is int:
        return _int(mtype, name, value)
    if hint is float:
        return _float(mtype, name, value)
    if hint is str:
        return _str(mtype, name, value)
    if hint is bytes:
        if not isinstance(value, (bytes, bytearray)):
            raise MessageError(f"{where}: expected bytes, got {type(value).__name__}")
        return bytes(value)
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise MessageError(f"{where}: expected a list, got {type(value).__name__}")
        return [_check(mtype, f"{name}[]", args[0], v) for v in value]
    if origin is dict:
        if not isinstance(value, dict):
            raise MessageError(f"{where}: expected a map, got {type(value).__name__}")
        return {
            _check(mtype, f"{name}.key", args[0], k): _check(mtype, f"{name}[{k!r}]", args[1], v)
            for k, v in value.items()
        }
    raise TypeError(f"{where}: unsupported annotation {hint!r}")  # a bug in a schema, not bad input


def _require(condition: bool, text: str) -> None:
    if not condition:
        raise MessageError(text)


# -----------------------------------------------------------------------------
# The messages
# -----------------------------------------------------------------------------


@dataclass
class Frame(Message):
    """A camera image, raw pixels, row-major. ``pan``/``tilt`` are the PTU angles at capture."""

    TYPE: ClassVar[str] = "frame"
    MAX_BYTES: ClassVar[int] = MAX_PAYLOAD_BYTES

    width: int = 0
    height: int = 0
    encoding: str = "bgr8"
    data: bytes = b""
    pan_rad: float = 0.0
    tilt_rad: float = 0.0
    source: str = ""

    def validate(self) -> None:
        # One condition, and the message formatted only on failure: this runs for every frame,
        # on cold caches, where each f-string costs microseconds (docs/bus.md).
        channels = FRAME_ENCODINGS.get(self.encoding)
        if channels is None or not (0 < self.width <= 4096 and 0 < self.height <= 4096) \
                or len(self.data) != self.width * self.height * channels:
            raise MessageError(f"frame: {len(self.data)} bytes for {self.width}x{self.height} {self.encoding!r} "
                               f"(sizes 1-4096, encodings {sorted(FRAME_ENCODINGS)})")

    def image(self):
        """The pixels as a numpy array (H, W, 3) or (H, W); a read-only view of ``data``."""
        import numpy as np

        return np.frombuffer(self.data, dtype=np.uint8).reshape(frame_shape(self.width, self.height, self.encoding))

    def intact(self) -> bool:
        """Whether ``data`` still holds this frame's pixels. Always True for a frame that owns
        its bytes; a frame read in place from a publisher's shared-memory ring
        (``bus.latest(key, Frame, copy=False)``) turns False once the publisher rewrites its
        slot, and whatever was computed from it must then be discarded (it may be torn)."""
        check = getattr(self, "_intact", None)
        return True if check is None else bool(check())

    def to_dict(self) -> dict:
        out = super().to_dict()
        if isinstance(out["data"], memoryview):  # from_image(copy=False): the bytes go on the wire
            out["data"] = out["data"].tobytes()
        return out

    @classmethod
    def from_image(cls, image, header: Header, pan_rad: float = 0.0, tilt_rad: float = 0.0, source: str = "",
                   copy: bool = True) -> "Frame":
        """A frame of ``image`` (H, W, 3) BGR or (H, W) grey. With ``copy=False``, ``data`` is a
        read-only view of ``image`` instead of a copy of its bytes (one 900 KB copy less on the
        way to the bus, whose publisher copies the pixels out in ``put``): the caller must not
        change ``image`` while the frame is in use."""
        import numpy as np

        image = np.ascontiguousarray(image, dtype=np.uint8)
        encoding = "bgr8" if image.ndim == 3 else "mono8"
        data = image.tobytes() if copy else memoryview(image).cast("B").toreadonly()
        return cls(header, int(image.shape[1]), int(image.shape[0]), encoding, data, pan_rad, tilt_rad, source)


#: A frame ref starts with a byte msgpack never uses (0xc1), so it is never mistaken for a message.
FRAME_REF_MAGIC = b"\xc1FRF"
_FRAME_REF = struct.Struct("<4sBBHHBBQddddQQ16s32s")
_ENCODING_NAMES = tuple(FRAME_ENCODINGS)


def _finite_numbers(*values) -> bool:
    try:
        return math.isfinite(sum(values))  # nan or inf in any makes the sum so
    except TypeError:
        return False


@functools.lru_cache(maxsize=16)
def _ring_id(ring: str) -> tuple[int, bytes]:
    """(pid, token) of a ring name (cached: one publisher's ring for many frames); MessageError
    if ``ring`` is not one."""
    parsed = frame_ring.parse_ring_name(ring)
    if parsed is None:
        raise MessageError(f"frame_ref: not a ring name: {str(ring)[:80]!r}")
    return parsed


_ring_name = functools.lru_cache(maxsize=16)(frame_ring.ring_name)


@dataclass
class FrameRef(Message):
    """A :class:`Frame` whose pixels wait in a local shared-memory ring (shared/frame_ring.py).

    Only :mod:`shared.bus` makes and reads these: a frame publisher sends one instead of
    the pixels, a subscriber reads the pixels from ``ring`` slot ``slot`` if it still holds
    write ``generation``, and hands the service a :class:`Frame`.

    Unlike the other messages it is a fixed 116-byte little-endian struct, not msgpack: on
    the frame path at 30 Hz every Python step runs on cold caches, and the msgpack encode
    and strict decode cost about 200 us each there, against about 30 us for one
    ``struct`` call (docs/bus.md). Layout: magic ``c1 'FRF'``, u8 schema version, u8
    encoding (index in FRAME_ENCODINGS), u16 width, u16 height, u8 slot, u8 zero, u64 seq,
    f64 stamp, capture_stamp, pan_rad, tilt_rad, u64 generation, u64 ring pid, 16 bytes ring
    token, 32 bytes source (UTF-8, zero-padded). Decoding is as strict as for the others:
    exact size, magic, version, ranges, finite floats, UTF-8 source; anything else raises
    :class:`MessageError`. The ring name is rebuilt from pid and token, so a ref cannot
    name any other file.
    """

    TYPE: ClassVar[str] = "frame_ref"

    width: int = 0
    height: int = 0
    encoding: str = "bgr8"
    pan_rad: float = 0.0
    tilt_rad: float = 0.0
    source: str = ""
    ring: str = ""
    slot: int = 0
    generation: int = 0

    @property
    def nbytes(self) -> int:
        return self.width * self.height * FRAME_ENCODINGS[self.encoding]

    def validate(self) -> None:
        h = self.header  # one condition, the message formatted only on failure (see Frame.validate)
        if not (self.encoding in FRAME_ENCODINGS and 0 < self.width <= 4096 and 0 < self.height <= 4096
                and 0 <= self.slot < 64 and 0 < self.generation < 2**63 and not self.generation & 1
                and _finite_numbers(h.stamp, h.capture_stamp, self.pan_rad, self.tilt_rad)):
            raise MessageError(f"frame_ref: a field is out of range (sizes 1-4096, slot 0-63, even generation, "
                               f"finite stamps and angles): {self}")

    def encode(self) -> bytes:
        h = self.header
        ints = (self.width, self.height, self.slot, self.generation, h.seq)
        numbers = (h.stamp, h.capture_stamp, self.pan_rad, self.tilt_rad)
        if not (all(isinstance(v, int) and not isinstance(v, bool) for v in ints)
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in numbers)
                and isinstance(self.source, str) and "\0" not in self.source and isinstance(self.ring, str)):
            raise MessageError(f"frame_ref: sizes, slot, generation and seq must be ints, stamps and angles "
                               f"numbers, source and ring str: {self}")
        self.validate()
        pid, token = _ring_id(self.ring)
        source = self.source.encode()
        if len(source) > 32:  # struct would cut it short silently
            raise MessageError(f"frame_ref.source: {len(source)} bytes, at most 32")
        try:
            return _FRAME_REF.pack(FRAME_REF_MAGIC, SCHEMA_VERSION, _ENCODING_NAMES.index(self.encoding), self.width,
                                   self.height, self.slot, 0, h.seq, *map(float, numbers), self.generation, pid, token,
                                   source)
        except (struct.error, OverflowError) as error:  # seq or a stamp out of range
            raise MessageError(f"frame_ref: cannot encode: {error}") from None

    @classmethod
    def decode(cls, payload) -> "FrameRef":
        if not isinstance(payload, (bytes, bytearray, memoryview)) or len(payload) != _FRAME_REF.size:
            raise MessageError(f"frame_ref: expected {_FRAME_REF.size} bytes")
        (magic, version, encoding, width, height, slot, pad, seq, stamp, capture_stamp, pan, tilt, generation, pid,
         token, source) = _FRAME_REF.unpack(payload)
        if magic != FRAME_REF_MAGIC or version != SCHEMA_VERSION or pad:
            raise MessageError(f"frame_ref: bad magic, schema version {version} or padding")
        if encoding >= len(_ENCODING_NAMES) or not 0 < pid < 10**10:
            raise MessageError(f"frame_ref: bad encoding {encoding} or ring pid {pid}")
        source = source.rstrip(b"\0")
        try:
            source = source.decode()
        except UnicodeDecodeError:
            raise MessageError("frame_ref: source is not UTF-8") from None
        if "\0" in source:
            raise MessageError("frame_ref: a NUL inside the source")
        msg = cls(Header(seq, stamp, capture_stamp), width, height, _ENCODING_NAMES[encoding], pan, tilt, source,
                  _ring_name(pid, token), slot, generation)
        msg.validate()
        return msg

    @classmethod
    def from_dict(cls, raw: Any) -> "FrameRef":
        raise MessageError("frame_ref: a binary descriptor, never a map")

    @classmethod
    def of(cls, frame: Frame, ring: str, slot: int, generation: int) -> "FrameRef":
        return cls(frame.header, frame.width, frame.height, frame.encoding, frame.pan_rad, frame.tilt_rad, frame.source,
                   ring, slot, generation)

    def frame(self, data, intact=None) -> Frame:
        """The frame this refers to, with its pixels ``data`` (validated). ``intact``: for
        ``data`` read in place from the ring, a callable telling whether the slot still holds
        them (``Frame.intact``)."""
        frame = Frame(self.header, self.width, self.height, self.encoding, data, self.pan_rad, self.tilt_rad, self.source)
        frame.validate()
        if intact is not None:
            frame._intact = intact
        return frame


@dataclass
class PoseMeasurement(Message):
    """One perception result (thesis 3.2-3.3). Pose fields are meaningful only when ``detected``.

    ``certainty`` = inliers / ideal feature count (thesis 4.2); ``weight`` is the
    inlier-ratio weight w = 1 - n_i / n_t that scales the tracker's R_k (3.5).
    ``roi`` is [x, y, w, h] in pixels of the searched window; ``centroid`` the
    reprojected template centroid [u, v] in pixels; ``corners`` the template's corners
    (top-left, top-right, bottom-right, bottom-left) in the image, [u1, v1, ..., u4, v4]
    pixels, when detected (else empty); ``pan_error_rad`` and
    ``tilt_error_rad`` the angles from the optical axis to that centroid
    (3.6: alpha = atan(s (cx - xc) / f)), pan positive left, tilt positive up.
    """

    TYPE: ClassVar[str] = "pose"

    detected: bool = False
    tx: float = 0.0
    ty: float = 0.0
    tz: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    certainty: float = 0.0
    weight: float = 1.0
    inliers: int = 0
    matches: int = 0
    roi: list[int] = field(default_factory=lambda: [0, 0, 0, 0])
    centroid: list[float] = field(default_factory=lambda: [0.0, 0.0])
    pan_error_rad: float = 0.0
    tilt_error_rad: float = 0.0
    frame_pan_rad: float = 0.0
    frame_tilt_rad: float = 0.0
    frame_seq: int = 0
    matcher: str = ""
    processing_ms: float = 0.0
    corners: list[float] = field(default_factory=list)

    def validate(self) -> None:
        _require(len(self.roi) == 4, "pose: roi must be [x, y, w, h]")
        _require(len(self.corners) in (0, 8), "pose: corners must be [u1, v1, ..., u4, v4] or empty")
        _require(len(self.centroid) == 2, "pose: centroid must be [u, v]")
        _require(0.0 <= self.weight <= 1.0, f"pose: weight {self.weight} outside [0, 1]")
        _require(self.inliers >= 0 and self.matches >= 0, "pose: negative counts")
        if self.detected:
            _require(self.tz > 0.0, f"pose: detected target must be in front of the camera (tz={self.tz})")


@dataclass
class TrackerState(Message):
    """The filtered target state p = [tx, tz, phi] (thesis 3.5) at the time ``header.stamp``,
    in the *base-aligned camera frame*: the camera optical frame with the PTU pan and tilt
    removed (a level camera on the pan axis looking along the robot's forward axis, at the
    robot pose of ``header.stamp``). ``tz`` is forward (base +x), ``tx`` to the right
    (base -y), ``phi`` = robot heading - target heading (the yaw of eq. 3.3.12 such a
    camera would measure). ``covariance`` is that of [tx, tz, phi], row-major 3x3.
    ``header.capture_stamp`` is the capture stamp of the latest fused measurement's frame.

    ``status``: ``tracking`` (fresh measurement fused), ``predicting`` (coasting through
    a short gap), ``lost`` (no measurement for longer than the loss timeout), ``blind`` (no
    pose message at all, detected or not, for the tracker's ``silent_after_s``: the chain
    upstream is broken, the controller stops at once; the estimate is the coasting one).
    ``bearing_rad`` = atan2(-tx, tz), the target's bearing in the robot base frame
    (positive left: the pan that centres it). ``vx``/``vz`` are the target's velocity over
    the ground expressed in the same frame (right, forward) and ``omega_rad_s`` its turn
    rate (counter-clockwise), when the model has them (``ctrv``), else 0.
    ``pan_error_rad``/``tilt_error_rad`` are the latest fused measurement's centroid angles.
    """

    TYPE: ClassVar[str] = "state"

    status: str = "lost"
    tx: float = 0.0
    tz: float = 0.0
    phi: float = 0.0
    covariance: list[float] = field(default_factory=lambda: [0.0] * 9)
    bearing_rad: float = 0.0
    vx: float = 0.0
    vz: float = 0.0
    omega_rad_s: float = 0.0
    since_measurement_s: float = 0.0
    pan_error_rad: float = 0.0
    tilt_error_rad: float = 0.0
    model: str = ""
    gated: int = 0

    STATUSES: ClassVar[tuple[str, ...]] = ("tracking", "predicting", "lost", "blind")

    def validate(self) -> None:
        _require(self.status in self.STATUSES, f"state: unknown status {self.status!r}")
        _require(len(self.covariance) == 9, "state: covariance must have 9 entries")


@dataclass
class VelocityCommand(Message):
    """Platform velocity command (unicycle): forward ``v_m_s``, yaw rate ``omega_rad_s``."""

    TYPE: ClassVar[str] = "cmd_vel"

    v_m_s: float = 0.0
    omega_rad_s: float = 0.0
    reason: str = ""
    law: str = ""


@dataclass
class PtuCommand(Message):
    """Absolute PTU set-point in radians (pan positive left, tilt positive up)."""

    TYPE: ClassVar[str] = "ptu_cmd"

    pan_rad: float = 0.0
    tilt_rad: float = 0.0
    pan_speed_rad_s: float = 0.0  # 0: leave the unit's speed as it is


@dataclass
class Odometry(Message):
    """Platform odometry from the Pioneer's SIPs, base frame (REP-103)."""

    TYPE: ClassVar[str] = "odom"

    x_m: float = 0.0
    y_m: float = 0.0
    theta_rad: float = 0.0
    v_m_s: float = 0.0
    omega_rad_s: float = 0.0
    left_m_s: float = 0.0
    right_m_s: float = 0.0


@dataclass
class PlatformStatus(Message):
    """Platform health from the Pioneer's SIPs and the driver."""

    TYPE: ClassVar[str] = "status"

    connected: bool = False
    battery_v: float = 0.0
    motors_enabled: bool = False
    estop: bool = False
    stall_left: bool = False
    stall_right: bool = False
    bumpers: int = 0
    watchdog_stopped: bool = False
    rejected_packets: int = 0


@dataclass
class PtuState(Message):
    """Measured PTU position in radians."""

    TYPE: ClassVar[str] = "ptu_state"

    connected: bool = False
    pan_rad: float = 0.0
    tilt_rad: float = 0.0


@dataclass
class SimTruth(Message):
    """Ground truth of the simulated world, world frame (x east, y north, z up)."""

    TYPE: ClassVar[str] = "truth"

    t_s: float = 0.0
    person_x_m: float = 0.0
    person_y_m: float = 0.0
    person_heading_rad: float = 0.0
    robot_x_m: float = 0.0
    robot_y_m: float = 0.0
    robot_theta_rad: float = 0.0
    pan_rad: float = 0.0
    tilt_rad: float = 0.0
    #: The velocity set-point the emulated platform is executing (what its firmware was last
    #: commanded over the serial link, zero after its watchdog fired): "stopped at the platform".
    cmd_v_m_s: float = 0.0
    cmd_omega_rad_s: float = 0.0
    robot_v_m_s: float = 0.0
    robot_omega_rad_s: float = 0.0
    person_speed_m_s: float = 0.0


@dataclass
class SimControl(Message):
    """A command from ``follow sim`` to the simulated world: ``start`` (the person starts
    walking the scenario; until then they stand at the start pose so the pipeline can lock
    on), ``serial-noise`` (corrupt bytes on the Pioneer link for ``duration_s``) or
    ``unplug:pioneer`` (the link vanishes for ``duration_s``)."""

    TYPE: ClassVar[str] = "sim_control"
    COMMANDS: ClassVar[tuple[str, ...]] = ("start", "serial-noise", "unplug:pioneer")

    command: str = ""
    duration_s: float = 0.0

    def validate(self) -> None:
        _require(self.command in self.COMMANDS, f"sim_control: unknown command {self.command!r}")
        _require(0.0 <= self.duration_s <= 600.0, f"sim_control: duration {self.duration_s} s out of range")


@dataclass
class ServiceStatus(Message):
    """Heartbeat of a service, published about once a second by the runner.

    ``counters`` are cumulative (e.g. ``frames_in``, ``poses_out``); ``rejected``
    counts malformed bus payloads dropped since start.
    """

    TYPE: ClassVar[str] = "service_status"

    service: str = ""
    pid: int = 0
    uptime_s: float = 0.0
    rejected: int = 0
    counters: dict[str, float] = field(default_factory=dict)


ALL_MESSAGES: tuple[type[Message], ...] = (
    Frame,
    PoseMeasurement,
    TrackerState,
    VelocityCommand,
    PtuCommand,
    Odometry,
    PlatformStatus,
    PtuState,
    SimTruth,
    SimControl,
    ServiceStatus,
)
BY_TYPE: dict[str, type[Message]] = {m.TYPE: m for m in ALL_MESSAGES}


def decode_any(payload: bytes) -> Message:
    """Decode a payload of any known type (for monitoring and recording tools)."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        raw = msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True, max_ext_len=0)
    except Exception as error:
        raise MessageError(f"not msgpack: {type(error).__name__}: {error}") from None
    if not isinstance(raw, dict) or raw.get("t") not in BY_TYPE:
        raise MessageError("not a known message type")
    return BY_TYPE[raw["t"]].from_dict(raw)


def header(seq: int, capture_stamp: Optional[float] = None) -> Header:
    """A header stamped now; ``capture_stamp`` defaults to now (no ancestor frame)."""
    stamp = now()
    return Header(seq, stamp, stamp if capture_stamp is None else capture_stamp)
