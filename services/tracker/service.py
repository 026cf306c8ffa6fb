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
- **Blind**: perception answers every frame with a PoseMeasurement, detected or not. No
  pose message at all for ``silent_after_s`` (0.3 s) after the first one means the chain
  upstream is broken (perception or capture stalled, hung or dead), which an occlusion
  (poses saying "not detected") never looks like: the published status is ``blind`` until
  a pose arrives again, and the controller commands zero at once on it
  (``pose_silence_stops`` counts the episodes, each logged). A tick that comes late by more
  than ``silent_after_s`` (this process was itself stopped or starved) judges nothing:
  the poses sent meanwhile get one tick (``1 / publish_rate_hz``) to arrive.
- While ``lost`` for up to ``reacquire_within_s``, the state carries the coasted prediction
  (tx, tz, phi, ``bearing_rad``) that the controller searches at; otherwise lost states are
  zero with ``bearing_rad`` 0.
Counters: ``poses_in``, ``poses_undetected``, ``samples_<verdict>`` (init, fused, gated,
reset, elsewhere, refused), ``odom_in``, ``odom_refused``, ``states_out``, ``pose_silence_stops``,
``pose_gap_max_ms`` (the longest gap between pose messages as this process saw them: blind
episodes and its own stalls included), ``heading_bounded`` (fused posteriors whose body heading
``back_facing_max_rad`` brought back, when that is on).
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
        self.last_pose_at: float | None = None  # monotonic arrival of the latest pose message
        self.blind = False

    def heard(self, at: float) -> float | None:
        """A pose message arrived at monotonic time ``at``; returns the blind episode's length
        when this ends one, else None."""
        ended = None
        if self.last_pose_at is not None:
            gap = at - self.last_pose_at
            self.counters["pose_gap_max_ms"] = max(self.counters.get("pose_gap_max_ms", 0), round(gap * 1000.0))
            if self.blind:
                ended = gap
        self.last_pose_at = at
        self.blind = False
        return ended

    def check_blind(self, at: float) -> bool:
        """At monotonic ``at``: True when this call starts a blind episode (no pose message for
        longer than ``silent_after_s`` since the last one; before the first there is nothing
        to miss)."""
        if self.blind or self.last_pose_at is None or at - self.last_pose_at <= self.config.silent_after_s:
            return False
        self.blind = True
        self._count("pose_silence_stops")
        return True

    def blind_deadline(self) -> float | None:
        """Monotonic time at which the silence becomes blindness (None: nothing to watch)."""
        if self.blind or self.last_pose_at is None:
            return None
        return self.last_pose_at + self.config.silent_after_s

    def _count(self, name: str) -> None:
        self.counters[name] = self.counters.get(name, 0) + 1

    def on_pose(self, msg: PoseMeasurement, now: float) -> TrackerState | None:
        """Fuse one measurement; the state to publish, or None when nothing was fused."""
        self._count("poses_in")
        if not msg.detected:
            self._count("poses_undetected")
            return None
        if not msg.tz > 0.0:  # behind the camera (the schema refuses it on the bus; never fused)
            self._count("samples_refused")
            return None
        tx, tz, phi = camera_to_base(msg.tx, msg.ty, msg.tz, msg.yaw, msg.frame_pan_rad, msg.frame_tilt_rad)
        sample = PoseSample(msg.header.capture_stamp, tx, tz, phi, msg.weight, phi_measured=msg.yaw_measured)
        verdict = self.tracker.update(sample, arrived=now)
        self._count(f"samples_{verdict}")
        if self.tracker.counters.bounded:  # ([tracker] back_facing_max_rad; 0 turns it off)
            self.counters["heading_bounded"] = self.tracker.counters.bounded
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
        # blind: the coasting estimate, flagged so that the controller stops on it at once
        return TrackerState(
            Header(self.seq, now, self.capture_stamp if self.capture_stamp else now),
            status="blind" if self.blind else est.status, tx=est.tx, tz=est.tz, phi=est.phi, covariance=cov,
            bearing_rad=math.atan2(-est.tx, est.tz) if est.status != "lost" or est.coasted else 0.0,
            vx=est.vx, vz=est.vz, omega_rad_s=est.omega, since_measurement_s=since,
            pan_error_rad=self.pan_error, tilt_error_rad=self.tilt_error,
            model=self.config.model, gated=self.tracker.counters.gated,
            bearing_residual_rad=self.tracker.bearing_residual,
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

    def on_pose(msg: PoseMeasurement) -> None:
        blind_for = node.heard(time.monotonic())
        if blind_for is not None:
            ctx.log.info("pose messages back after %.2f s: no longer blind", blind_for)
        publish(node.on_pose(msg, time.time()))

    ctx.bus.subscribe(ctx.keys.pose, PoseMeasurement, on_pose)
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
    ctx.log.info("tracker model=%s lost_after_s=%.2f silent_after_s=%.2f rate_hz=%.1f", config.model,
                 config.lost_after_s, config.silent_after_s, config.publish_rate_hz)
    period = 1.0 / config.publish_rate_hz
    last_tick = time.monotonic()
    judge_from = last_tick  # no blindness judged before this (after our own stall: one tick of grace)
    while not ctx.stop.is_set():
        # wake at the next tick, or sooner when the silence would turn into blindness
        deadline = node.blind_deadline()
        if deadline is not None:
            deadline = max(deadline, judge_from)
        timeout = period if deadline is None else min(period, max(0.002, deadline - time.monotonic() + 0.001))
        try:
            await asyncio.wait_for(ctx.stop.wait(), timeout)
        except asyncio.TimeoutError:
            pass
        mono = time.monotonic()
        if mono - last_tick > config.silent_after_s:
            # we were stopped or starved ourselves: the poses sent meanwhile get a tick to arrive
            judge_from = mono + period
        last_tick = mono
        if node.tracker.last_measurement_t is None and node.seq == 0:
            continue  # nothing seen yet: the controller treats silence as stale
        if mono >= judge_from and node.check_blind(mono):
            ctx.log.warning("no pose message for %.2f s (perception or capture silent, not an occlusion): "
                            "blind, the controller stops now", mono - node.last_pose_at)
            publish(node.state(time.time()))
        elif mono - last_published[0] >= period * 0.95:
            publish(node.state(time.time()))
