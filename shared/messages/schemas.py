"""Message schemas of the bus: one msgspec Struct per message (shared/messages/codec.py encodes them).

Conventions (ROS REP-103):
- SI units: metres, radians, seconds, m/s, rad/s.
- Camera optical frame: z forward, x right, y down. A pose measurement's
  ``tx, ty, tz`` are the template plane's origin in that frame; ``yaw`` is the
  rotation about the camera's y axis (thesis eq. 3.3.12, phi = atan(r13/r33)).
- Robot base frame: x forward, y left, z up; ``theta`` counter-clockwise.
- PTU: ``pan`` positive to the left (counter-clockwise seen from above),
  ``tilt`` positive up, both radians, zero looking straight ahead.

Every message carries a :class:`~shared.messages.codec.Header`. Field types say what a
payload must hold (msgspec checks them: :data:`Finite` floats, ``Meta`` ranges and
lengths, ``Literal`` choices); ``validate()`` adds the checks across fields.
"""
from __future__ import annotations

import time
import typing
from typing import Annotated, ClassVar, Literal, Optional

from msgspec import Meta, field

from shared.messages.codec import MAX_PAYLOAD_BYTES, Finite, Header, Message, MessageError, message_type

FRAME_ENCODINGS = {"bgr8": 3, "mono8": 1}

#: TrackerState.status (see there).
Status = Literal["tracking", "predicting", "lost", "blind"]
#: FollowerState.state (see there).
FollowerStateName = Literal["following", "searching", "given_up"]
#: SimControl.command (see there).
SimCommand = Literal["start", "serial-noise", "unplug:pioneer"]
Count = Annotated[int, Meta(ge=0)]
Fraction = Annotated[float, Meta(ge=0.0, le=1.0)]


def frame_shape(width: int, height: int, encoding: str) -> tuple[int, ...]:
    """The array shape of a frame's pixels: (height, width, 3) for bgr8, (height, width) for mono8."""
    channels = FRAME_ENCODINGS[encoding]
    return (height, width, channels) if channels > 1 else (height, width)


def now() -> float:
    return time.time()


class Frame(Message, dict=True):
    """A camera image, raw pixels, row-major. ``pan``/``tilt`` are the PTU angles at capture."""

    TYPE: ClassVar[str] = "frame"
    MAX_BYTES: ClassVar[int] = MAX_PAYLOAD_BYTES

    width: int = 0
    height: int = 0
    encoding: str = "bgr8"
    data: bytes = b""
    pan_rad: Finite = 0.0
    tilt_rad: Finite = 0.0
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
    ``yaw_measured`` False: the frame placed the target (tx, ty, tz) but its points did not
    measure the yaw (part of the print hidden: ``yaw`` is the last frame's perspective, or
    follows tracks an occluder drags); fuse the position only. ``yaw_sigma_rad``: the yaw's
    standard deviation from the points' layout (first order, 1 px per point; at most pi; 0 =
    not given).
    """

    TYPE: ClassVar[str] = "pose"

    detected: bool = False
    tx: Finite = 0.0
    ty: Finite = 0.0
    tz: Finite = 0.0
    roll: Finite = 0.0
    pitch: Finite = 0.0
    yaw: Finite = 0.0
    certainty: Finite = 0.0
    weight: Fraction = 1.0
    inliers: Count = 0
    matches: Count = 0
    roi: Annotated[list[int], Meta(min_length=4, max_length=4)] = field(default_factory=lambda: [0, 0, 0, 0])
    centroid: Annotated[list[Finite], Meta(min_length=2, max_length=2)] = field(default_factory=lambda: [0.0, 0.0])
    pan_error_rad: Finite = 0.0
    tilt_error_rad: Finite = 0.0
    frame_pan_rad: Finite = 0.0
    frame_tilt_rad: Finite = 0.0
    frame_seq: int = 0
    matcher: str = ""
    processing_ms: Finite = 0.0
    corners: Annotated[list[Finite], Meta(max_length=8)] = field(default_factory=list)
    yaw_measured: bool = True
    yaw_sigma_rad: Finite = 0.0

    def validate(self) -> None:
        if len(self.corners) not in (0, 8):
            raise MessageError("pose: corners must be [u1, v1, ..., u4, v4] or empty")
        if self.detected and not self.tz > 0.0:
            raise MessageError(f"pose: detected target must be in front of the camera (tz={self.tz})")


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
    (positive left: the pan that centres it). A ``lost`` state carries the coasted prediction
    (tx, tz, phi, bearing) for the tracker's ``reacquire_within_s`` after the last
    measurement, where the controller searches; after that it is zero. ``vx``/``vz`` are the target's velocity over
    the ground expressed in the same frame (right, forward) and ``omega_rad_s`` its turn
    rate (counter-clockwise), when the model has them (``ctrv``), else 0.
    ``pan_error_rad``/``tilt_error_rad`` are the latest fused measurement's centroid angles.
    ``bearing_residual_rad``: the latest detection's bearing (fused, gated or refused) less the
    estimate's at its capture, positive when the person was seen left of the track.
    """

    TYPE: ClassVar[str] = "state"

    status: Status = "lost"
    tx: Finite = 0.0
    tz: Finite = 0.0
    phi: Finite = 0.0
    covariance: Annotated[list[Finite], Meta(min_length=9, max_length=9)] = field(default_factory=lambda: [0.0] * 9)
    bearing_rad: Finite = 0.0
    vx: Finite = 0.0
    vz: Finite = 0.0
    omega_rad_s: Finite = 0.0
    since_measurement_s: Finite = 0.0
    pan_error_rad: Finite = 0.0
    tilt_error_rad: Finite = 0.0
    model: str = ""
    gated: int = 0
    bearing_residual_rad: Finite = 0.0

    STATUSES: ClassVar[tuple[str, ...]] = typing.get_args(Status)


class FollowerState(Message):
    """What the follower is doing (controller -> monitor, sim, view), on every change and
    about once a second: ``state`` ``following`` (a target is followed, or none was lost
    yet), ``searching`` (the target was lost: the PTU looks at its predicted bearing, then
    sweeps, the platform turns in place when that bearing is beyond the PTU's range),
    ``given_up`` (searched for ``give_up_after_s`` without a consistent re-detection: the
    robot stands). ``since`` is the stamp at which this state began; ``bearing_rad`` the
    predicted bearing being searched (robot base frame, positive left; 0 when following);
    ``pan_target_rad`` where the search points the PTU."""

    TYPE: ClassVar[str] = "follower_state"

    state: FollowerStateName = "following"
    since: Finite = 0.0
    bearing_rad: Finite = 0.0
    pan_target_rad: Finite = 0.0

    STATES: ClassVar[tuple[str, ...]] = typing.get_args(FollowerStateName)


class VelocityCommand(Message):
    """Platform velocity command (unicycle): forward ``v_m_s``, yaw rate ``omega_rad_s``."""

    TYPE: ClassVar[str] = "cmd_vel"

    v_m_s: Finite = 0.0
    omega_rad_s: Finite = 0.0
    reason: str = ""
    law: str = ""


class PtuCommand(Message):
    """Absolute PTU set-point in radians (pan positive left, tilt positive up)."""

    TYPE: ClassVar[str] = "ptu_cmd"

    pan_rad: Finite = 0.0
    tilt_rad: Finite = 0.0
    pan_speed_rad_s: Finite = 0.0  # 0: leave the unit's speed as it is
    #: 0: the tilt axis takes ``pan_speed_rad_s`` too (as before this field existed)
    tilt_speed_rad_s: Finite = 0.0


class Odometry(Message):
    """Platform odometry from the Pioneer's SIPs, base frame (REP-103)."""

    TYPE: ClassVar[str] = "odom"

    x_m: Finite = 0.0
    y_m: Finite = 0.0
    theta_rad: Finite = 0.0
    v_m_s: Finite = 0.0
    omega_rad_s: Finite = 0.0
    left_m_s: Finite = 0.0
    right_m_s: Finite = 0.0


class PlatformStatus(Message):
    """Platform health from the Pioneer's SIPs and the driver."""

    TYPE: ClassVar[str] = "status"

    connected: bool = False
    battery_v: Finite = 0.0
    motors_enabled: bool = False
    estop: bool = False
    stall_left: bool = False
    stall_right: bool = False
    bumpers: int = 0
    watchdog_stopped: bool = False
    rejected_packets: int = 0


class PtuState(Message):
    """Measured PTU position in radians."""

    TYPE: ClassVar[str] = "ptu_state"

    connected: bool = False
    pan_rad: Finite = 0.0
    tilt_rad: Finite = 0.0


#: A sonar range in metres: never negative, never beyond any sonar's reach.
SonarRange = Annotated[float, Meta(ge=0.0, le=20.0)]
#: Seconds since a reading (capped by the publisher; finite).
Age = Annotated[float, Meta(ge=0.0, le=1.0e6)]


class Sonar(Message):
    """The sonar ring's latest range per transducer, with the transducers' poses, base frame (REP-103).

    Transducer ``i`` sits at (``x_m[i]``, ``y_m[i]``) on the base (x forward, y left) and
    points along ``heading_rad[i]`` (counter-clockwise from forward). ``ranges_m[i]`` is
    its latest range, finite and capped at ``max_range_m`` (``max_range_m`` = no echo within
    reach); ``ages_s[i]`` how long before ``header.stamp`` it was measured (the ring fires
    one transducer per array at a time, so readings differ in age; one not read since the
    sonar was enabled has range ``max_range_m`` and the age since then). A P3-AT has 16:
    0-7 the front array from left (+90 deg) to right (-90 deg), 8-15 the rear array from
    right to left (AriaCoda params/p3at.p; services/hardware/sonar.py).
    """

    TYPE: ClassVar[str] = "sonar"

    max_range_m: Annotated[float, Meta(gt=0.0, le=20.0)] = 5.0
    ranges_m: Annotated[list[SonarRange], Meta(max_length=32)] = field(default_factory=list)
    ages_s: Annotated[list[Age], Meta(max_length=32)] = field(default_factory=list)
    x_m: Annotated[list[Finite], Meta(max_length=32)] = field(default_factory=list)
    y_m: Annotated[list[Finite], Meta(max_length=32)] = field(default_factory=list)
    heading_rad: Annotated[list[Finite], Meta(max_length=32)] = field(default_factory=list)

    def validate(self) -> None:
        n = len(self.ranges_m)
        if not len(self.ages_s) == len(self.x_m) == len(self.y_m) == len(self.heading_rad) == n:
            raise MessageError("sonar: ranges_m, ages_s, x_m, y_m and heading_rad must have one entry per transducer")
        if any(r > self.max_range_m for r in self.ranges_m):
            raise MessageError(f"sonar: a range beyond max_range_m {self.max_range_m}")


class SimTruth(Message):
    """Ground truth of the simulated world, world frame (x east, y north, z up)."""

    TYPE: ClassVar[str] = "truth"

    t_s: Finite = 0.0
    person_x_m: Finite = 0.0
    person_y_m: Finite = 0.0
    person_heading_rad: Finite = 0.0
    robot_x_m: Finite = 0.0
    robot_y_m: Finite = 0.0
    robot_theta_rad: Finite = 0.0
    pan_rad: Finite = 0.0
    tilt_rad: Finite = 0.0
    #: The velocity set-point the emulated platform is executing (what its firmware was last
    #: commanded over the serial link, zero after its watchdog fired): "stopped at the platform".
    cmd_v_m_s: Finite = 0.0
    cmd_omega_rad_s: Finite = 0.0
    robot_v_m_s: Finite = 0.0
    robot_omega_rad_s: Finite = 0.0
    person_speed_m_s: Finite = 0.0
    #: The OTHER pedestrians, [x_m, y_m, yaw_rad] each (world frame; empty in the ideal world).
    people: Annotated[list[Annotated[list[Finite], Meta(min_length=3, max_length=3)]], Meta(max_length=64)] = field(default_factory=list)
    #: The target's print is inside the camera's field of view (occluders ignored).
    target_in_view: bool = True
    #: Fraction 0..1 of the print's in-frame pixels no nearer person hides (0 when not in view).
    target_visible: Fraction = 1.0


class SimControl(Message):
    """A command from ``follow sim`` to the simulated world: ``start`` (the person starts
    walking the scenario; until then they stand at the start pose so the pipeline can lock
    on), ``serial-noise`` (corrupt bytes on the Pioneer link for ``duration_s``) or
    ``unplug:pioneer`` (the link vanishes for ``duration_s``)."""

    TYPE: ClassVar[str] = "sim_control"
    COMMANDS: ClassVar[tuple[str, ...]] = typing.get_args(SimCommand)

    command: SimCommand = ""  # no default command: one must be named
    duration_s: Annotated[float, Meta(ge=0.0, le=600.0)] = 0.0


class ServiceStatus(Message):
    """Heartbeat of a service, published about once a second by the runner.

    ``counters`` are cumulative (e.g. ``frames_in``, ``poses_out``); ``rejected``
    counts malformed bus payloads dropped since start; ``notes``: counter name -> the latest
    reason behind it (``frames_refused``: "size 1280x720, expected 640x480").
    """

    TYPE: ClassVar[str] = "service_status"

    service: str = ""
    pid: int = 0
    uptime_s: Finite = 0.0
    rejected: int = 0
    counters: dict[str, Finite] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)


ALL_MESSAGES: tuple[type[Message], ...] = (
    Frame,
    PoseMeasurement,
    TrackerState,
    FollowerState,
    VelocityCommand,
    PtuCommand,
    Odometry,
    PlatformStatus,
    PtuState,
    Sonar,
    SimTruth,
    SimControl,
    ServiceStatus,
)
BY_TYPE: dict[str, type[Message]] = {m.TYPE: m for m in ALL_MESSAGES}


def decode_any(payload: bytes) -> Message:
    """Decode a payload of any known type (for monitoring and recording tools)."""
    cls = BY_TYPE.get(message_type(payload))
    if cls is None:
        raise MessageError("not a known message type")
    return cls.decode(payload)


def header(seq: int, capture_stamp: Optional[float] = None) -> Header:
    """A header stamped now; ``capture_stamp`` defaults to now (no ancestor frame)."""
    stamp = now()
    return Header(seq, stamp, stamp if capture_stamp is None else capture_stamp)
