"""What the live view and the Foxglove export show, computed from bus messages (no I/O).

:class:`ViewScene` is fed decoded messages in arrival order and keeps: the latest camera
frame (its consumer encodes it), the latest detection (quad, centroid), the tracker and
follower states, the robot's path in the odometry frame, the person's estimated path in
the same frame, the sim's truth (robot, person, other people) in the world frame, and
time series of range, bearing, v and omega, and the sonar's echoes (the safety view).

Frames (REP-103): ``odom`` is the robot's odometry frame (x forward at start, y left);
``base_link`` the robot; the tracker's state is in the base-aligned camera frame
(``tz`` forward = base +x, ``tx`` right = base -y, shared.messages.TrackerState), so the
estimated person in ``odom`` is the robot pose composed with (tz + pan_forward, -tx),
where ``pan_forward`` is the pan axis' offset ahead of the base centre (the tracker's
frame sits on that axis). In the sim the odometry starts at the world's origin with the
world's heading, so ``odom`` and the sim's ``world`` coincide (the emulated P3-AT's
odometry integrates the same motion the world applies).
"""
from __future__ import annotations

import math
from collections import deque
from typing import Optional

#: How much history the plots and paths keep: samples at most every ``SAMPLE_PERIOD_S``.
HISTORY = 600
SAMPLE_PERIOD_S = 0.1


class Series:
    """One time series: [t_s, value] pairs (t relative to ``t0``, rounded when added, so that
    a snapshot only copies them), at most one per ``SAMPLE_PERIOD_S``, oldest dropped past
    ``maxlen``."""

    def __init__(self, maxlen: int = HISTORY) -> None:
        self.points: deque = deque(maxlen=maxlen)
        self._last_t = -math.inf

    def add(self, t: float, value: float, t0: float) -> None:
        """Keep (t, value) unless the last kept sample is under ``SAMPLE_PERIOD_S`` old."""
        if math.isfinite(value) and t - self._last_t >= SAMPLE_PERIOD_S - 1e-6:  # stamps jitter
            self._last_t = t
            self.points.append([round(t - t0, 3), round(value, 4)])

    @property
    def values(self) -> list[float]:
        return [v for _, v in self.points]


#: A path gets a new point once it is this far from the last one.
PATH_STEP_M = 0.02


def extend_path(path: deque, point: tuple[float, float]) -> None:
    """Append ``point`` when it is at least ``PATH_STEP_M`` from the path's last point."""
    if not (math.isfinite(point[0]) and math.isfinite(point[1])):
        return
    if not path or math.hypot(point[0] - path[-1][0], point[1] - path[-1][1]) >= PATH_STEP_M:
        path.append([round(float(point[0]), 3), round(float(point[1]), 3)])


def person_in_odom(robot_x: float, robot_y: float, robot_theta: float, tx: float, tz: float,
                   pan_forward_m: float = 0.0) -> tuple[float, float]:
    """The tracker's target (tx right, tz forward, on the pan axis) in the odometry frame:
    p = r + R(theta) [tz + pan_forward, -tx]."""
    fx, fy = tz + pan_forward_m, -tx
    c, s = math.cos(robot_theta), math.sin(robot_theta)
    return robot_x + c * fx - s * fy, robot_y + s * fx + c * fy


class ViewScene:
    """The view's state. ``on_message(msg)`` with every decoded message (any type; unknown
    ones are ignored), ``snapshot()`` for the page, ``latest_frame`` for the image."""

    def __init__(self, pan_forward_m: float = 0.0, history: int = HISTORY) -> None:
        self.pan_forward_m = pan_forward_m
        self.t0: Optional[float] = None
        self.latest_frame = None  # the last Frame message
        self.frame_count = 0
        self.pose = None  # the last PoseMeasurement
        self.tracker = None  # the last TrackerState
        self.follower = None  # the last FollowerState (controller/state), when the controller sends one
        self.cmd = None  # the last VelocityCommand
        self.odom = None  # the last Odometry
        self.truth = None  # the last SimTruth
        self.sonar = None  # the last Sonar (hardware/sonar)
        self.robot_path: deque = deque(maxlen=history)
        self.person_path: deque = deque(maxlen=history)
        self.truth_robot_path: deque = deque(maxlen=history)
        self.truth_person_path: deque = deque(maxlen=history)
        self.series = {name: Series(history) for name in ("range_m", "bearing_rad", "v_m_s", "omega_rad_s", "truth_range_m", "truth_bearing_rad")}
        self.messages = 0

    def _t(self, stamp: float) -> float:
        if self.t0 is None:
            self.t0 = stamp
        return stamp

    def on_message(self, msg) -> None:
        kind = getattr(msg, "TYPE", "")
        stamp = msg.header.stamp
        self.messages += 1
        if kind == "frame":
            self.latest_frame = msg
            self.frame_count += 1
        elif kind == "pose":
            self.pose = msg
        elif kind == "state":
            self._on_tracker(msg, self._t(stamp))
        elif kind == "cmd_vel":
            self.cmd = msg
            self.series["v_m_s"].add(self._t(stamp), msg.v_m_s, self.t0)
            self.series["omega_rad_s"].add(stamp, msg.omega_rad_s, self.t0)
        elif kind == "odom":
            self.odom = msg
            self._t(stamp)
            extend_path(self.robot_path, (msg.x_m, msg.y_m))
        elif kind == "truth":
            self._on_truth(msg, self._t(stamp))
        elif kind == "follower_state":
            self.follower = msg
        elif kind == "sonar":
            self.sonar = msg

    def _on_tracker(self, msg, t: float) -> None:
        self.tracker = msg
        if msg.status in ("tracking", "predicting"):
            self.series["range_m"].add(t, math.hypot(msg.tx, msg.tz), self.t0)
            self.series["bearing_rad"].add(t, msg.bearing_rad, self.t0)
            if self.odom is not None:
                extend_path(self.person_path, person_in_odom(self.odom.x_m, self.odom.y_m, self.odom.theta_rad,
                                                             msg.tx, msg.tz, self.pan_forward_m))

    def _on_truth(self, msg, t: float) -> None:
        self.truth = msg
        extend_path(self.truth_robot_path, (msg.robot_x_m, msg.robot_y_m))
        extend_path(self.truth_person_path, (msg.person_x_m, msg.person_y_m))
        dx, dy = msg.person_x_m - msg.robot_x_m, msg.person_y_m - msg.robot_y_m
        self.series["truth_range_m"].add(t, math.hypot(dx, dy), self.t0)
        bearing = math.atan2(dy, dx) - msg.robot_theta_rad
        self.series["truth_bearing_rad"].add(t, math.atan2(math.sin(bearing), math.cos(bearing)), self.t0)

    def estimate(self) -> Optional[tuple[float, float]]:
        """The person's estimated position in ``odom`` now (None before odometry and a track)."""
        if self.tracker is None or self.odom is None or self.tracker.status not in ("tracking", "predicting"):
            return None
        return person_in_odom(self.odom.x_m, self.odom.y_m, self.odom.theta_rad, self.tracker.tx, self.tracker.tz,
                              self.pan_forward_m)

    def sonar_echoes(self) -> list[list[float]]:
        """The sonar's echoes (ranges short of its maximum) as points in ``odom``: the robot
        pose composed with each transducer's pose and range."""
        sonar, od = self.sonar, self.odom
        if sonar is None or od is None:
            return []
        c, s = math.cos(od.theta_rad), math.sin(od.theta_rad)
        out = []
        for r, x, y, h in zip(sonar.ranges_m, sonar.x_m, sonar.y_m, sonar.heading_rad):
            if r < sonar.max_range_m:
                bx, by = x + r * math.cos(h), y + r * math.sin(h)
                out.append([round(od.x_m + c * bx - s * by, 3), round(od.y_m + s * bx + c * by, 3)])
        return out

    def snapshot(self) -> dict:
        """Everything but the image, as plain JSON types (what the page draws). Paths and
        series are finite by construction; the rest is validated messages' fields."""
        out: dict = {"messages": self.messages, "frames": self.frame_count}
        frame = self.latest_frame
        out["frame"] = None if frame is None else {"seq": frame.header.seq, "width": frame.width, "height": frame.height}
        pose = self.pose
        out["detection"] = None if pose is None else {
            "detected": pose.detected, "frame_seq": pose.frame_seq, "corners": list(getattr(pose, "corners", []) or []),
            "centroid": list(pose.centroid) if pose.detected else None, "roi": list(pose.roi), "inliers": pose.inliers,
            "certainty": pose.certainty, "matcher": pose.matcher}
        tr = self.tracker
        out["tracker"] = None if tr is None else {
            "status": tr.status, "tx_m": tr.tx, "tz_m": tr.tz, "phi_rad": tr.phi, "range_m": math.hypot(tr.tx, tr.tz),
            "bearing_rad": tr.bearing_rad, "since_measurement_s": tr.since_measurement_s}
        fs = self.follower
        out["follower"] = None if fs is None else {"state": fs.state, "since": fs.since, "bearing_rad": fs.bearing_rad}
        so = self.sonar
        out["sonar"] = None if so is None else {"nearest_m": min(so.ranges_m, default=so.max_range_m),
                                                "max_range_m": so.max_range_m, "echoes": self.sonar_echoes()}
        out["cmd"] = None if self.cmd is None else {"v_m_s": self.cmd.v_m_s, "omega_rad_s": self.cmd.omega_rad_s,
                                                    "law": self.cmd.law, "reason": self.cmd.reason}
        od = self.odom
        out["robot"] = None if od is None else {"x_m": od.x_m, "y_m": od.y_m, "theta_rad": od.theta_rad}
        est = self.estimate()
        out["person_estimate"] = None if est is None else {"x_m": est[0], "y_m": est[1]}
        truth = self.truth
        out["truth"] = None if truth is None else {
            "robot": {"x_m": truth.robot_x_m, "y_m": truth.robot_y_m, "theta_rad": truth.robot_theta_rad},
            "person": {"x_m": truth.person_x_m, "y_m": truth.person_y_m, "heading_rad": truth.person_heading_rad},
            "people": [list(p) for p in getattr(truth, "people", []) or []]}
        out["paths"] = {"robot": list(self.robot_path), "person": list(self.person_path),
                        "truth_robot": list(self.truth_robot_path), "truth_person": list(self.truth_person_path)}
        out["series"] = {name: list(s.points) for name, s in self.series.items()}
        return out
