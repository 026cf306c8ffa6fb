"""The recorder of ``follow sim``: subscribes the keys the summary needs and appends their
samples (follow/sim_records.py) as they arrive, on Zenoh's threads."""
from __future__ import annotations

from follow.sim_records import (
    CommandSample,
    FollowerSample,
    PlatformSample,
    PoseSample,
    Recording,
    StateSample,
    TruthSample,
)
from shared.bus import Bus
from shared.messages import (
    FollowerState,
    Frame,
    PlatformStatus,
    PoseMeasurement,
    ServiceStatus,
    SimTruth,
    TrackerState,
    VelocityCommand,
)


def truth_sample(m: SimTruth) -> TruthSample:
    """The sample of one ``SimTruth`` (the other people as ((x, y, yaw), ...))."""
    return TruthSample(m.header.stamp, m.t_s, m.person_x_m, m.person_y_m, m.person_heading_rad, m.robot_x_m,
                       m.robot_y_m, m.robot_theta_rad, m.pan_rad, m.tilt_rad, m.cmd_v_m_s, m.cmd_omega_rad_s,
                       tuple(tuple(p) for p in m.people), m.target_in_view, m.target_visible)


class Recorder:
    """Everything the summary needs, gathered from the bus while the run goes on."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.recording = Recording()
        self.status: dict[str, ServiceStatus] = {}
        self._rejected_by_process: dict[tuple[str, int], int] = {}
        rec = self.recording
        k = bus.keys
        bus.subscribe(k.truth, SimTruth, lambda m: rec.truth.append(truth_sample(m)))
        bus.subscribe(k.pose, PoseMeasurement, lambda m: rec.poses.append(
            PoseSample(m.header.capture_stamp, m.header.stamp, m.detected, m.tx, m.tz, m.yaw, m.inliers, m.yaw_measured)))
        bus.subscribe(k.state, TrackerState, lambda m: rec.states.append(
            StateSample(m.header.stamp, m.header.capture_stamp, m.status, m.tx, m.tz, m.phi, m.bearing_rad)))
        bus.subscribe(k.cmd_vel, VelocityCommand, lambda m: rec.commands.append(
            CommandSample(m.header.stamp, m.header.capture_stamp, m.v_m_s, m.omega_rad_s, m.reason)))
        bus.subscribe(k.follower, FollowerState, lambda m: rec.follower.append(FollowerSample(m.header.stamp, m.state, m.since)))
        bus.subscribe(k.status, PlatformStatus, lambda m: rec.platform.append(PlatformSample(m.header.stamp, m.connected)))
        bus.subscribe(k.diag("*"), ServiceStatus, self._on_status)
        # Frames are only counted, but decoded (on Zenoh's thread: about a copy of the pixels) so
        # that malformed payloads on the frame key are refused and not counted as frames.
        bus.subscribe(k.frame, Frame, lambda m: rec.frame_stamps.append(m.header.capture_stamp))

    def _on_status(self, m: ServiceStatus) -> None:
        self.status[m.service] = m
        self._rejected_by_process[(m.service, m.pid)] = m.rejected  # cumulative per process: restarts do not lose counts

    def rejected_by_service(self) -> dict[str, int]:
        """Malformed bus payloads dropped, per service (every process it ran as) and by this
        supervisor (``supervisor``)."""
        out: dict[str, int] = {"supervisor": int(self.bus.rejected)}
        for (service, _pid), count in self._rejected_by_process.items():
            out[service] = out.get(service, 0) + int(count)
        return out

    def finish(self) -> Recording:
        """The recording with the final rejection counts and each service's last counters."""
        self.recording.rejected_by_service = self.rejected_by_service()
        self.recording.counters = {name: dict(status.counters) for name, status in sorted(self.status.items())}
        return self.recording
