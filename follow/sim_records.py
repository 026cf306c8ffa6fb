"""The samples ``follow sim`` records from the bus: one small dataclass per message kind,
and the whole run's ``Recording`` that the summary (follow/sim_metrics.py) and the plot read.

Plain data, no bus: the summary is computed from these, so it can be tested on hand-made
recordings. Times are the messages' header stamps (wall-clock seconds).
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class TruthSample:
    """``sim/truth``: the world's ground truth (world frame, SI units)."""

    stamp: float
    t_s: float
    person_x: float
    person_y: float
    person_heading: float
    robot_x: float
    robot_y: float
    robot_theta: float
    pan: float
    tilt: float
    #: the set-point the emulated platform executes (zero after its watchdog fired)
    cmd_v: float
    cmd_omega: float
    #: the other pedestrians, ((x, y, yaw), ...) in the world frame; () in a world without them
    people: tuple = ()
    #: the target's print inside the camera's field of view, ignoring occluders (None: unknown)
    target_in_view: bool | None = None
    #: the fraction of the print's pixels actually visible, occluders included (None: unknown)
    target_visible: float | None = None


@dataclass(frozen=True, slots=True)
class PoseSample:
    """``perception/pose``: one processed frame, detected or not."""

    capture_stamp: float
    stamp: float
    detected: bool
    tx: float
    tz: float
    yaw: float
    inliers: int
    yaw_measured: bool = True  # PoseMeasurement.yaw_measured (False: the position only)


@dataclass(frozen=True, slots=True)
class StateSample:
    """``tracker/state``: the tracker's estimate in the base-aligned frame."""

    stamp: float
    capture_stamp: float
    status: str
    tx: float
    tz: float
    phi: float
    bearing: float


@dataclass(frozen=True, slots=True)
class CommandSample:
    """``controller/cmd_vel``: a velocity command and the capture stamp of the frame behind it."""

    stamp: float
    capture_stamp: float
    v: float
    omega: float
    reason: str


@dataclass(frozen=True, slots=True)
class FollowerSample:
    """``controller/state``: the follower's state (following, searching, given_up)."""

    stamp: float
    state: str
    since: float


@dataclass(frozen=True, slots=True)
class PlatformSample:
    """``hardware/status``: whether the driver has the link."""

    stamp: float
    connected: bool


@dataclass
class Recording:
    """Everything one run recorded, in arrival order."""

    truth: list[TruthSample] = field(default_factory=list)
    poses: list[PoseSample] = field(default_factory=list)
    states: list[StateSample] = field(default_factory=list)
    commands: list[CommandSample] = field(default_factory=list)
    follower: list[FollowerSample] = field(default_factory=list)
    platform: list[PlatformSample] = field(default_factory=list)
    #: the capture stamp of each camera frame received
    frame_stamps: list[float] = field(default_factory=list)
    #: malformed bus payloads dropped, per service and by the supervisor
    rejected_by_service: dict[str, int] = field(default_factory=dict)
    #: the last heartbeat's counters of each service
    counters: dict[str, dict] = field(default_factory=dict)
