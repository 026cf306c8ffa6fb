"""Key expressions of the bus, one place: ``follow/<robot>/<topic>``.

Topics (publisher -> subscribers):
- ``camera/frame``       capture -> perception                (Frame)
- ``perception/pose``    perception -> tracker, controller    (PoseMeasurement)
- ``tracker/state``      tracker -> controller                (TrackerState)
- ``controller/cmd_vel`` controller -> hardware               (VelocityCommand)
- ``controller/ptu``     controller -> hardware               (PtuCommand)
- ``controller/state``   controller -> monitor, sim, view     (FollowerState)
- ``hardware/odom``      hardware -> tracker, controller      (Odometry)
- ``hardware/status``    hardware -> monitor                  (PlatformStatus)
- ``hardware/ptu_state`` hardware -> capture, controller      (PtuState)
- ``hardware/sonar``     hardware -> controller, monitor      (Sonar)
- ``sim/truth``          sim world -> sim supervisor, capture (SimTruth)
- ``sim/control``        sim supervisor -> sim world          (SimControl)
- ``diag/<service>``     every service's runner               (ServiceStatus)
- ``alive/<service>``    liveliness tokens
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass

DEFAULT_ROBOT = "robot"
_ROBOT_RE = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")

TOPICS = {
    "frame": "camera/frame",
    "pose": "perception/pose",
    "state": "tracker/state",
    "cmd_vel": "controller/cmd_vel",
    "ptu_cmd": "controller/ptu",
    "follower": "controller/state",
    "odom": "hardware/odom",
    "status": "hardware/status",
    "ptu_state": "hardware/ptu_state",
    "sonar": "hardware/sonar",
    "truth": "sim/truth",
    "sim_control": "sim/control",
}


def robot_name(name: str | None = None) -> str:
    name = name or os.environ.get("FOLLOW_ROBOT") or DEFAULT_ROBOT
    if not _ROBOT_RE.match(name):
        raise ValueError(f"robot name {name!r}: use letters, digits, '_' or '-'")
    return name


@dataclass(frozen=True)
class Keys:
    """All key expressions for one robot."""

    robot: str

    @property
    def root(self) -> str:
        return f"follow/{self.robot}"

    def topic(self, name: str) -> str:
        return f"{self.root}/{TOPICS[name]}"

    frame = property(lambda self: self.topic("frame"))
    pose = property(lambda self: self.topic("pose"))
    state = property(lambda self: self.topic("state"))
    cmd_vel = property(lambda self: self.topic("cmd_vel"))
    ptu_cmd = property(lambda self: self.topic("ptu_cmd"))
    follower = property(lambda self: self.topic("follower"))
    odom = property(lambda self: self.topic("odom"))
    status = property(lambda self: self.topic("status"))
    ptu_state = property(lambda self: self.topic("ptu_state"))
    sonar = property(lambda self: self.topic("sonar"))
    truth = property(lambda self: self.topic("truth"))
    sim_control = property(lambda self: self.topic("sim_control"))

    def diag(self, service: str = "*") -> str:
        return f"{self.root}/diag/{service}"

    def alive(self, service: str = "*") -> str:
        return f"{self.root}/alive/{service}"

    @property
    def everything(self) -> str:
        return f"{self.root}/**"


def keys(robot: str | None = None) -> Keys:
    return Keys(robot_name(robot))
