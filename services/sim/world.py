"""The simulated world's core: the walking person, the emulated P3-AT and PTU, the truth.

Pure (no bus, no asyncio, no I/O). The world owns simulated time; ``step(dt)`` moves the
person along the scenario and advances the emulators (through ``devices``, callables
``step(dt_s)``: the emulator cores' ``advance`` by default, or the pty endpoints'
``step`` in the service so that their output is flushed to the drivers at once).

World frame = the robot's odometry frame at start: x east, y north, z up; the robot
starts at the origin facing +x and the person starts ahead of it, placed so that the
camera is ``start_distance_m`` behind the torso plane (the enrolled template's distance),
with the PTU tilted to centre the torso. The person stands there until :meth:`World.start`
(``follow sim`` starts the walk once the pipeline has locked on; ``autostart`` walks at
once); scenario time counts from that start. Geometry of the camera and torso:
shared/geometry.py (its docstring documents the frames).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Iterable, Optional

import msgspec
import numpy as np

from services.hardware.sonar_world import PERSON_RADIUS_M, SonarWorld
from services.sim.odometry import OdometryErrors
from services.sim.people import default_pedestrians, pedestrian_poses, target_visibility
from services.sim.scenarios import DEFAULT_SPEED_M_S, SCENARIOS, PersonState, Scenario
from shared.camera import CameraModel, sim_camera
from shared.geometry import TORSO_CENTRE_HEIGHT_M, CameraMount, camera_pose, plane_in_camera, torso_pose, wrap_angle
from shared.messages import Header, SimTruth
from shared.world import WorldConfig, world_preset

if TYPE_CHECKING:  # the emulators package also holds the asyncio pty hosts; the core needs only the cores
    from services.hardware.emulators.pioneer import PioneerEmulator
    from services.hardware.emulators.ptu import PtuEmulator

DEFAULT_START_DISTANCE_M = 1.5


class SimConfig(msgspec.Struct, forbid_unknown_fields=True):
    """Config section ``[sim]``; the world's command-line options override it."""

    scenario: str = "straight"
    speed_m_s: float = DEFAULT_SPEED_M_S
    seed: int = 0
    start_distance_m: float = DEFAULT_START_DISTANCE_M
    autostart: bool = False  # walk at once instead of waiting for a SimControl "start"
    duration_s: float = 0.0  # 0: until stopped (counted from the process start)
    truth_hz: float = 50.0
    step_hz: float = 100.0  # emulator stepping (and pty flushing) rate
    pioneer_link: str = ""  # symlink path of the P3-AT's pty ("" : no robot emulator)
    ptu_link: str = ""
    camera_height_m: float = 1.20
    pioneer_watchdog_s: float = 2.0
    faults: list[str] = msgspec.field(default_factory=list)  # see parse_fault
    #: walls the sonar hears: [x1, y1, x2, y2] segments in the world frame (the robot starts at the origin facing +x)
    walls: list[list[float]] = msgspec.field(default_factory=list)

    def validate(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {self.scenario!r}; choose one of {', '.join(SCENARIOS)}")
        if not 0.0 < self.speed_m_s <= 2.5:
            raise ValueError(f"speed_m_s must be in (0, 2.5], not {self.speed_m_s}")
        if not 0.3 <= self.start_distance_m <= 6.0:
            raise ValueError(f"start_distance_m must be in [0.3, 6], not {self.start_distance_m}")
        if self.duration_s < 0:
            raise ValueError(f"duration_s must be >= 0, not {self.duration_s}")
        if not (1.0 <= self.truth_hz <= 1000.0 and 1.0 <= self.step_hz <= 1000.0):
            raise ValueError("truth_hz and step_hz must be in [1, 1000]")
        if not 0.2 <= self.camera_height_m <= 2.5:
            raise ValueError(f"camera_height_m must be in [0.2, 2.5], not {self.camera_height_m}")
        for fault in self.faults:
            parse_fault(fault)
        for wall in self.walls:
            if len(wall) != 4 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in wall):
                raise ValueError(f"wall {wall!r}: expected [x1, y1, x2, y2], finite metres")


@dataclass(frozen=True)
class Fault:
    """A link fault the world applies to an emulator's pty ``at_s`` seconds after the walk
    started, for ``duration_s``: ``serial-noise`` (the line corrupts bytes both ways, see
    :class:`NoisyLine`, and junk bytes reach the driver every 50 ms) or ``unplug`` (the link
    vanishes); ``device``: ``pioneer`` or ``ptu``.
    """

    kind: str
    device: str
    at_s: float
    duration_s: float
    text: str


def parse_fault(text: str) -> Fault:
    """``serial-noise[:DEVICE]@T[:SECONDS]`` (DEVICE pioneer by default) or
    ``unplug:DEVICE@T[:SECONDS]``; SECONDS is 2 by default (the contract's fault length)."""
    try:
        what, when = text.split("@", 1)
        kind, _, device = what.partition(":")
        at, _, amount = when.partition(":")
        device = device or "pioneer"
        at_s = float(at)
        value = float(amount) if amount else 2.0
        if kind not in ("serial-noise", "unplug"):
            raise ValueError
        if device not in ("pioneer", "ptu") or not (math.isfinite(at_s) and at_s >= 0) or not (math.isfinite(value) and value > 0):
            raise ValueError
    except ValueError:
        raise ValueError(f"fault {text!r}: expected serial-noise[:pioneer|ptu]@T[:SECONDS] or unplug:pioneer|ptu@T[:SECONDS]") from None
    return Fault(kind, device, at_s, value, text)


class NoisyLine:
    """An emulator core seen through a serial line that can turn noisy: while noise is on,
    every byte in either direction is corrupted (one random bit flipped) with probability
    ``byte_error_rate``, so packets fail their checksums as on a real noisy RS-232 line.
    Wraps any core with ``feed``/``advance``/``poll_output`` and is one itself, for the pty
    endpoint. Time is the core's: ``advance`` moves it. Deterministic given ``seed``.
    """

    def __init__(self, core, byte_error_rate: float = 0.02, seed: int = 0):
        self.core = core
        self.byte_error_rate = byte_error_rate
        self.rng = np.random.default_rng(seed)
        self.t_s = 0.0
        self.noisy_until_s = -1.0
        self.corrupted_bytes = 0
        self._output_noisy = False  # the output waiting to be polled was made while noisy

    def add_noise(self, duration_s: float) -> None:
        self.noisy_until_s = max(self.noisy_until_s, self.t_s + duration_s)

    @property
    def noisy(self) -> bool:
        return self.t_s < self.noisy_until_s

    def _corrupt(self, data: bytes, noisy: bool) -> bytes:
        if not data or not noisy:
            return data
        hit = self.rng.random(len(data)) < self.byte_error_rate
        if not hit.any():
            return data
        out = np.frombuffer(data, np.uint8).copy()
        out[hit] ^= (1 << self.rng.integers(0, 8, int(hit.sum()))).astype(np.uint8)
        self.corrupted_bytes += int(hit.sum())
        return out.tobytes()

    def feed(self, data: bytes) -> None:
        self.core.feed(self._corrupt(data, self.noisy))
        self._output_noisy |= self.noisy  # replies to it

    def advance(self, dt_s: float) -> None:
        self._output_noisy |= self.noisy
        if dt_s > 0 and math.isfinite(dt_s):
            self.t_s += dt_s
        self.core.advance(dt_s)

    def poll_output(self) -> bytes:
        out = self._corrupt(self.core.poll_output(), self._output_noisy or self.noisy)
        self._output_noisy = False
        return out


@dataclass(frozen=True)
class TargetTruth:
    """The torso plane as the camera truly sees it (what perception and the tracker estimate).

    ``tx_m, ty_m, tz_m``: plane centre in the camera optical frame; ``yaw_rad`` = atan2(r13, r33)
    (thesis eq. 3.3.12, the ``PoseMeasurement.yaw`` convention: positive when the person has
    turned to the camera's right); ``range_m`` = horizontal distance camera to plane centre;
    ``bearing_rad``: direction of the plane centre in the robot base frame (positive left),
    the quantity ``TrackerState.bearing_rad`` estimates.
    """

    tx_m: float
    ty_m: float
    tz_m: float
    yaw_rad: float
    range_m: float
    bearing_rad: float


def target_truth(truth: SimTruth, mount: CameraMount = CameraMount()) -> TargetTruth:
    """The camera-frame truth of the torso for a ``SimTruth`` sample."""
    T_cam = camera_pose(truth.robot_x_m, truth.robot_y_m, truth.robot_theta_rad, truth.pan_rad, truth.tilt_rad, mount)
    R, t = plane_in_camera(T_cam, torso_pose(truth.person_x_m, truth.person_y_m, truth.person_heading_rad))
    dx, dy = truth.person_x_m - T_cam[0, 3], truth.person_y_m - T_cam[1, 3]
    bearing = math.atan2(dy, dx) - truth.robot_theta_rad
    return TargetTruth(float(t[0]), float(t[1]), float(t[2]), math.atan2(R[0, 2], R[2, 2]), math.hypot(dx, dy),
                       wrap_angle(bearing))


class World:
    """The person, the robot and the PTU, stepped together in simulated time.

    ``devices``: callables ``step(dt_s)`` advancing the emulators; by default the cores'
    ``advance``. The caller provides both emulator cores (they are the robot's truth).
    ``world``: the realism parts (``[world]``; default the ideal world): other people
    (services/sim/people.py) and odometry errors (services/sim/odometry.py; the emulator's
    SIPs report them, the truth keeps the true pose). ``camera``: the sim camera, for the
    visibility truth (default ``sim_camera()``).
    """

    def __init__(self, config: SimConfig, pioneer: "PioneerEmulator", ptu: "PtuEmulator",
                 devices: Optional[Iterable[Callable[[float], None]]] = None, world: Optional[WorldConfig] = None,
                 camera: Optional[CameraModel] = None):
        config.validate()
        self.config = config
        self.world = world or world_preset("ideal")
        self.world.validate()
        self.camera = camera or sim_camera()
        self.pedestrians = default_pedestrians(self.world.people)
        self.odometry: Optional[OdometryErrors] = None
        if self.world.sensor_errors:
            self.odometry = OdometryErrors(pioneer.x_m, pioneer.y_m, pioneer.theta_rad, seed=config.seed)
            pioneer.odometry = self.odometry.reported
        self.mount = CameraMount(height_m=config.camera_height_m)
        self.pioneer = pioneer
        self.ptu = ptu
        self.devices = list(devices) if devices is not None else [pioneer.advance, ptu.advance]
        ahead = config.start_distance_m + self.mount.pan_forward_m + self.mount.optical_forward_m
        start = (pioneer.x_m + ahead * math.cos(pioneer.theta_rad), pioneer.y_m + ahead * math.sin(pioneer.theta_rad), pioneer.theta_rad)
        self.scenario = Scenario(config.scenario, config.speed_m_s, config.seed, start=start,
                                 horizon_s=max(60.0, config.duration_s + 30.0) if config.duration_s else 3600.0)
        ptu.set_angles(0.0, math.atan2(TORSO_CENTRE_HEIGHT_M - self.mount.height_m, config.start_distance_m))
        self.t_s = 0.0
        self.steps = 0
        self.started_at_s: Optional[float] = 0.0 if config.autostart else None
        self.person: PersonState = self.scenario.state(0.0)
        self.people: list[list[float]] = self._people_now()
        # what the emulated sonar ring hears: the walls, and the people (updated every step)
        pioneer.sonar_world = SonarWorld(segments=[tuple(float(v) for v in wall) for wall in config.walls])
        self._update_sonar_world()

    @property
    def started(self) -> bool:
        return self.started_at_s is not None

    def start(self) -> bool:
        """The person starts walking the scenario now; False when already walking."""
        if self.started:
            return False
        self.started_at_s = self.t_s
        return True

    @property
    def scenario_t_s(self) -> float:
        """Seconds since the walk started (0 before)."""
        return self.t_s - self.started_at_s if self.started_at_s is not None else 0.0

    def step(self, dt_s: float) -> None:
        """Advance everything by ``dt_s`` seconds (ignored unless positive and finite)."""
        if not (dt_s > 0.0 and math.isfinite(dt_s)):
            return
        for device in self.devices:
            device(dt_s)
        self.t_s += dt_s
        self.person = self.scenario.state(self.scenario_t_s)
        self.people = self._people_now(self.people)
        self._update_sonar_world()
        if self.odometry is not None:
            self.odometry.update(self.pioneer.x_m, self.pioneer.y_m, self.pioneer.theta_rad, dt_s)
        self.steps += 1

    def _update_sonar_world(self) -> None:
        """The people the sonar can hear, as circles: the target and the other pedestrians. The
        target's position is its back (the shirt's plane), so its body's centre is a torso radius
        ahead of it along its heading: the sonar hears the back, as the camera sees it."""
        p = self.person
        centre = (p.x_m + PERSON_RADIUS_M * math.cos(p.heading_rad), p.y_m + PERSON_RADIUS_M * math.sin(p.heading_rad))
        self.pioneer.sonar_world.circles = [(*centre, PERSON_RADIUS_M)] + [
            (x, y, PERSON_RADIUS_M) for x, y, *_ in self.people]

    def _path(self, t_s: float) -> tuple[float, float, float]:
        state = self.scenario.state(max(0.0, t_s))
        return state.path_x_m, state.path_y_m, state.path_heading_rad

    def _people_now(self, previous: list[list[float]] | None = None) -> list[list[float]]:
        if not self.pedestrians:
            return []
        camera = self.camera_pose()[:3, 3]
        gap = math.hypot(self.person.x_m - camera[0], self.person.y_m - camera[1])
        return pedestrian_poses(self.pedestrians, self.scenario_t_s, self._path, gap,
                                robot_xy=(self.pioneer.x_m, self.pioneer.y_m), camera_xy=(camera[0], camera[1]),
                                previous=previous, target_xy=(self.person.x_m, self.person.y_m))

    def step_to(self, t_s: float) -> None:
        self.step(t_s - self.t_s)

    def truth(self, header: Header) -> SimTruth:
        """The ground truth now. ``cmd_*`` is the set-point the platform executes (what its
        firmware was last commanded; zero with the motors disabled, the e-stop pressed or after
        its watchdog fired), ``robot_v/omega`` its actual (acceleration-limited) velocity."""
        p, robot = self.person, self.pioneer
        driving = robot.motors_enabled and not robot.estop_pressed
        in_view, visible = target_visibility(self.camera_pose(), self.camera, (p.x_m, p.y_m, p.heading_rad), self.people,
                                             TORSO_CENTRE_HEIGHT_M)
        return SimTruth(header, t_s=self.t_s, person_x_m=p.x_m, person_y_m=p.y_m, person_heading_rad=p.heading_rad,
                        robot_x_m=robot.x_m, robot_y_m=robot.y_m, robot_theta_rad=robot.theta_rad,
                        pan_rad=self.ptu.pan_rad, tilt_rad=self.ptu.tilt_rad,
                        cmd_v_m_s=robot.target_v_m_s if driving else 0.0,
                        cmd_omega_rad_s=robot.target_omega_rad_s if driving else 0.0,
                        robot_v_m_s=robot.v_m_s, robot_omega_rad_s=robot.omega_rad_s, person_speed_m_s=p.speed_m_s,
                        people=[list(q) for q in self.people], target_in_view=in_view, target_visible=round(visible, 4))

    def camera_pose(self) -> np.ndarray:
        return camera_pose(self.pioneer.x_m, self.pioneer.y_m, self.pioneer.theta_rad, self.ptu.pan_rad, self.ptu.tilt_rad, self.mount)
