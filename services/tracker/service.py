"""The tracker service: perception/pose (+ hardware/odom) -> tracker/state.

Config section ``[tracker]`` (:class:`services.tracker.ekf.TrackerConfig`).

- Every detected PoseMeasurement is converted from the camera frame at capture (with the
  frame's PTU pan/tilt) to the base-aligned frame (models.camera_to_base) and fused at its
  capture stamp; a TrackerState is published at once (status ``tracking``) with
  ``header.capture_stamp`` = that frame's capture stamp.
- Between measurements a TrackerState is published at ``publish_rate_hz`` (status
  ``predicting`` while coasting, ``lost`` after ``lost_after_s``), so the controller
  always has a fresh state and tells a lost target (ramp down) from a dead tracker (stale); ``capture_stamp`` stays that of the last fused
  frame.
- Odometry feeds the ``ctrv`` model's ego-motion compensation.
- The liveliness token of perception or capture vanishing (the process died) makes the
  target ``lost`` at once (``<service>_gone_lost``): nothing will be measured for longer
  than a restart takes, so the controller ramps down now rather than after ``lost_after_s``.
Counters: ``poses_in``, ``poses_undetected``, ``samples_<verdict>`` (init, fused, gated,
reset, refused), ``odom_in``, ``odom_refused``, ``states_out``.
"""
from __future__ import annotations

import asyncio
import math
import time

from services.tracker.ekf import Tracker, TrackerConfig
from services.tracker.models import PoseSample, camera_to_base
from shared.messages import Header, Odometry, PoseMeasurement, TrackerState


class TrackerNode:
    """The service's state, bus-free so it can be driven directly: messages in, messages out."""

    def __init__(self, config: TrackerConfig):
        self.config = config
        self.tracker = Tracker(config)
        self.seq = 0
        self.capture_stamp = 0.0
        self.pan_error = 0.0
        self.tilt_error = 0.0
        self.counters: dict[str, float] = {}

    def _count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    def on_pose(self, msg: PoseMeasurement, now: float) -> TrackerState | None:
        """Fuse one measurement; the state to publish, or None when nothing was fused."""
        self._count("poses_in")
        if not msg.detected:
            self._count("poses_undetected")
            return None
        tx, tz, phi = camera_to_base(msg.tx, msg.ty, msg.tz, msg.yaw, msg.frame_pan_rad, msg.frame_tilt_rad)
        verdict = self.tracker.update(PoseSample(msg.header.capture_stamp, tx, tz, phi, msg.weight))
        self._count(f"samples_{verdict}")
        if verdict not in ("init", "fused", "reset"):
            return None
        self.capture_stamp = msg.header.capture_stamp
        self.pan_error, self.tilt_error = msg.pan_error_rad, msg.tilt_error_rad
        return self.state(now)

    def on_odom(self, msg: Odometry) -> None:
        self._count("odom_in")
        if not self.tracker.add_odometry(msg.header.stamp, msg.x_m, msg.y_m, msg.theta_rad, msg.v_m_s, msg.omega_rad_s):
            self._count("odom_refused")

    def state(self, now: float) -> TrackerState:
        est = self.tracker.estimate(now)
        self.seq += 1
        self._count("states_out")
        since = est.since_measurement_s if math.isfinite(est.since_measurement_s) else -1.0
        cov = [float(v) for v in est.covariance.reshape(-1)]
        if not all(math.isfinite(v) for v in (est.tx, est.tz, est.phi, est.vx, est.vz, est.omega, *cov)):
            # cannot happen with finite inputs; never publish a non-finite state
            self._count("nonfinite_estimates")
            self.tracker.reset()
            est = self.tracker.estimate(now)
            cov = [0.0] * 9
        return TrackerState(
            Header(self.seq, now, self.capture_stamp if self.capture_stamp else now),
            status=est.status, tx=est.tx, tz=est.tz, phi=est.phi, covariance=cov,
            bearing_rad=math.atan2(-est.tx, est.tz) if est.status != "lost" else 0.0,
            vx=est.vx, vz=est.vz, omega_rad_s=est.omega, since_measurement_s=since,
            pan_error_rad=self.pan_error, tilt_error_rad=self.tilt_error,
            model=self.config.model, gated=self.tracker.counters.gated,
        )


async def main(ctx) -> None:
    config = ctx.section(TrackerConfig)
    node = TrackerNode(config)
    node.counters = ctx.counters  # the heartbeat publishes them
    publisher = ctx.bus.publisher(ctx.keys.state)
    last_published = [0.0]

    def publish(state: TrackerState | None) -> None:
        if state is not None:
            publisher.put(state)
            last_published[0] = time.monotonic()

    ctx.bus.subscribe(ctx.keys.pose, PoseMeasurement, lambda m: publish(node.on_pose(m, time.time())))
    ctx.bus.subscribe(ctx.keys.odom, Odometry, node.on_odom)

    def on_alive(service: str, alive: bool) -> None:
        # A dead perception or capture process sends no more measurements and restarts slower
        # than lost_after_s: coasting cannot bridge that, so the target is lost now.
        if not alive and service in ("perception", "capture") and node.tracker.last_measurement_t is not None:
            ctx.count(f"{service}_gone_lost")
            ctx.log.warning("%s gone: target lost until measurements return", service)
            node.tracker.reset()
            publish(node.state(time.time()))

    ctx.bus.watch_alive(ctx.keys.alive("*"), on_alive)
    ctx.log.info("tracker model=%s lost_after_s=%.2f rate_hz=%.1f", config.model, config.lost_after_s,
                 config.publish_rate_hz)
    period = 1.0 / config.publish_rate_hz
    while not ctx.stop.is_set():
        try:
            await asyncio.wait_for(ctx.stop.wait(), period)
        except asyncio.TimeoutError:
            pass
        if node.tracker.last_measurement_t is None and node.seq == 0:
            continue  # nothing seen yet: the controller treats silence as stale
        if time.monotonic() - last_published[0] >= period * 0.95:
            publish(node.state(time.time()))
