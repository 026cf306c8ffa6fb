"""The controller service: the fixed-rate loop tracker/state -> controller/cmd_vel + controller/ptu.

Config section ``[controller]`` (:class:`ControllerConfig`, services/controller/loop.py):
``law`` (hold, the default; p2p, direction, hybrid, hybrid-printed, hybrid-prose, fov), ``desired_range_m``,
``rate_hz`` (20), ``stale_after_s`` (0.3), ``[controller.gains]``,
``[controller.limits]``, ``[controller.ptu]``.

Every tick (``rate_hz``) the loop takes the newest tracker state from a latest-value slot
(it never waits for the bus), runs :meth:`ControlLoop.step` and publishes a
VelocityCommand whose ``capture_stamp`` is that of the state used (latency accounting),
``reason`` track / predict / stale / blind / ramp / lost / invalid, ``law`` the law's name.
A ``blind`` state (the chain upstream is broken) also wakes the loop at once, like a fresh
measurement, so that its zero goes out without waiting for the tick.
The PTU set-point follows each new detection's centroid (perception/pose, eqs. 3.6.1,
3.6.2) less the robot's turn since the frame's capture (``hardware/odom``, ptu.py), or the tracker's predicted bearing while it is predicting, or the search's look and
sweep after a loss (search.py, ``[controller.search]``: it also turns the platform in place
toward a bearing beyond the PTU's reach, and gives up after ``give_up_after_s``); it is
published when it changes and at least every ``PTU_KEEPALIVE_S``, with the slew speed
``[controller.ptu] speed_rad_s`` for the search's looks and the paced speed (ptu.py) for the
centroid's and the prediction's, from where the unit reports it is (``hardware/ptu_state``). The follower's state
(following, searching, given_up) goes out as a FollowerState on ``controller/state`` when it
changes and every ``FOLLOWER_KEEPALIVE_S``. The latest ``hardware/sonar`` reading (when the
hardware publishes one) limits the forward speed before obstacles (safety.py,
``[controller.safety]``). On the way out a zero command is sent.
Counters: ``ticks``, ``cmd_<reason>``, ``person_limited``/``obstacle_limited``/``sonar_stale`` (safety.py's
limits applied), ``behind`` (a person behind the base turned toward in place: loop.py), ``ptu_out``, ``measurement_steps``, ``blind_steps``,
``searches``, ``given_up``, ``found_again``, ``odom_refused``.
"""
from __future__ import annotations

import asyncio
import math
import time

from services.controller.loop import Command, ControllerConfig, ControlLoop, SonarInput, StateInput
from services.controller.ptu import PtuAim, PtuPacing
from services.controller.search import BearingTrend, Search, bearing_rate, bearing_sigma
from services.controller.trail import Trail
from shared.geometry import base_point_to_odom
from shared.messages import (FollowerState, Header, Odometry, PoseMeasurement, PtuCommand, PtuState, Sonar, TrackerState,
                             VelocityCommand, header)
from shared.odometry_history import OdometryHistory

PTU_KEEPALIVE_S = 0.5
#: a reported PTU position older than this is not where the unit is now
PTU_STATE_FRESH_S = 0.5
FOLLOWER_KEEPALIVE_S = 1.0

__all__ = ["ControllerConfig", "main"]


def velocity_message(seq: int, cmd: Command) -> VelocityCommand:
    stamp = time.time()
    return VelocityCommand(Header(seq, stamp, cmd.capture_stamp or stamp), cmd.v_m_s, cmd.omega_rad_s, cmd.reason, cmd.law)


async def main(ctx) -> None:
    config = ctx.section(ControllerConfig)
    loop = ControlLoop(config)
    aim = PtuAim(config.ptu)
    pacing = PtuPacing(config.ptu)
    search = Search(config.search, config.ptu.speed_rad_s)
    odometry = OdometryHistory(horizon_s=2.0)  # the robot's turn since a frame's capture, for the PTU
    trail = Trail(config.trail)  # where the person walked (odometry frame), for the law's turn

    def on_odom(msg: Odometry) -> None:
        if not odometry.add(msg.header.stamp, msg.x_m, msg.y_m, msg.theta_rad, msg.v_m_s, msg.omega_rad_s):
            ctx.count("odom_refused")

    ctx.bus.subscribe(ctx.keys.odom, Odometry, on_odom)
    trend = BearingTrend()  # where the last detections were heading across the view
    follower_pub = ctx.bus.publisher(ctx.keys.follower)
    follower_seq = 0
    last_follower = 0.0  # monotonic time of the last FollowerState
    state_slot = ctx.bus.latest(ctx.keys.state, TrackerState)
    pose_slot = ctx.bus.latest(ctx.keys.pose, PoseMeasurement)
    sonar_slot = ctx.bus.latest(ctx.keys.sonar, Sonar)
    ptu_state_slot = ctx.bus.latest(ctx.keys.ptu_state, PtuState)

    def pan_now(fallback: float) -> float:
        """Where the unit is: its reported pan when fresh, else the last set-point (ptu.py's pacing)."""
        reported = ptu_state_slot.value
        if reported is not None and reported.connected and 0.0 <= time.time() - reported.header.stamp <= PTU_STATE_FRESH_S:
            return reported.pan_rad
        return fallback
    cmd_pub = ctx.bus.publisher(ctx.keys.cmd_vel)
    ptu_pub = ctx.bus.publisher(ctx.keys.ptu_cmd)
    ctx.log.info("controller law=%s rate_hz=%.1f stale_after_s=%.2f desired_range_m=%.2f", config.law,
                 config.rate_hz, config.stale_after_s, config.desired_range_m)
    period = 1.0 / config.rate_hz
    seq = 0
    ptu_seq = 0
    last_ptu = (None, 0.0)  # (pan, tilt) published, monotonic time
    next_tick = time.monotonic()
    woke_early = False
    try:
        while not ctx.stop.is_set():
            state_slot.take()  # mark the newest as used, so that only a newer one wakes us early
            msg = state_slot.value
            state = StateInput.from_message(msg) if msg is not None else None
            wall = time.time()
            fresh = state is not None and wall - state.stamp <= config.stale_after_s
            # the last known bearing: tracked, predicted or coasted (a lost state without a pose has none)
            known = fresh and msg.status in ("tracking", "predicting", "lost") and (msg.tx, msg.tz) != (0.0, 0.0)
            predicted = msg.bearing_rad if known else None
            sigma = bearing_sigma(msg.tx, msg.tz, msg.covariance) if known else None
            pose = pose_slot.take()
            if pose is not None and pose.detected:
                trend.add(pose.header.capture_stamp, pose.frame_pan_rad + pose.pan_error_rad)
            measured = trend.rate(wall)
            drift = measured if measured is not None else (bearing_rate(msg.tx, msg.tz, msg.vx, msg.vz) if known else 0.0)
            looking = search.step(msg.status if fresh else None, predicted, msg.since_measurement_s if fresh else None, wall,
                                  sigma, drift, math.hypot(msg.tx, msg.tz) if known else None,
                                  msg.bearing_residual_rad if fresh else 0.0)
            if looking.changed:
                ctx.count({"searching": "searches", "given_up": "given_up", "following": "found_again"}[looking.state])
                ctx.log.info("follower %s (bearing %.0f deg)", looking.state, math.degrees(looking.bearing_rad))
            if looking.changed or time.monotonic() - last_follower >= FOLLOWER_KEEPALIVE_S:
                follower_seq += 1
                follower_pub.put(FollowerState(header(follower_seq), looking.state, looking.since, looking.bearing_rad,
                                               looking.pan_rad if looking.pan_rad is not None else aim.pan))
                last_follower = time.monotonic()
            sonar = SonarInput.from_message(sonar_slot.value) if sonar_slot.value is not None else None
            trailing = config.trail.lookahead_m > 0
            if trailing and fresh and msg.status == "tracking":  # measured, never predicted: the path walked
                x_r, y_r, th_r = odometry.pose(state.stamp)
                trail.add(state.stamp, *base_point_to_odom(state.tx, state.tz, x_r, y_r, th_r))
            elif fresh and msg.status in ("lost", "blind"):
                trail.clear()
            cmd = loop.step(state, wall, looking.omega_rad_s, sonar, pursue=looking.pursue,
                            aim=trail.aim(*odometry.pose(wall)) if trailing else None)
            seq += 1
            cmd_pub.put(velocity_message(seq, cmd))
            ctx.count("ticks")
            ctx.count(f"cmd_{cmd.reason}")
            for name in ("person_limited", "obstacle_limited", "sonar_stale", "behind"):  # the limits' own counts
                ctx.counters[name] = loop.counters[name]
            # -- PTU
            setpoint = None
            unit = pan_now(aim.pan)
            if looking.pan_rad is not None:  # searching: a detection the tracker refused must not steer it
                setpoint = aim.toward(looking.pan_rad)
            elif pose is not None and pose.detected:
                setpoint = aim.from_centroid(pose.frame_pan_rad, pose.frame_tilt_rad, pose.pan_error_rad, pose.tilt_error_rad,
                                             odometry.turned(pose.header.capture_stamp, wall))
            elif cmd.reason == "predict" and state is not None:
                setpoint = aim.from_bearing(state.tx, state.tz)
            # the search's looks at the top speed (their timing assumes it); the centroid's and the prediction's paced
            paced = setpoint is not None and setpoint.source != "search"
            pan_speed = pacing.speed(aim.pan - unit, wall) if paced else config.ptu.speed_rad_s
            target = (aim.pan, aim.tilt)
            now_m = time.monotonic()
            if setpoint is not None and (target != last_ptu[0] or now_m - last_ptu[1] > PTU_KEEPALIVE_S):
                ptu_seq += 1
                capture = pose.header.capture_stamp if pose is not None else None
                ptu_pub.put(PtuCommand(header(ptu_seq, capture), aim.pan, aim.tilt, pan_speed, config.ptu.speed_rad_s))
                last_ptu = (target, now_m)
                ctx.count("ptu_out")
            if not woke_early:
                next_tick += period
            woke_early = False
            delay = next_tick - time.monotonic()
            if delay < -period:  # fell behind (a stalled process): do not burst to catch up
                next_tick = time.monotonic()
                delay = 0.0
            # Sleep until the next tick; with step_on_measurement a state fused from a fresh
            # measurement wakes the loop early (the tick schedule itself is kept).
            while not ctx.stop.is_set() and (remaining := next_tick - time.monotonic()) > 0:
                if not config.step_on_measurement:
                    try:
                        await asyncio.wait_for(ctx.stop.wait(), remaining)
                    except asyncio.TimeoutError:
                        pass
                    break
                fresh = await state_slot.wait_new(timeout=remaining)
                if fresh is not None and fresh.status in ("tracking", "blind"):
                    ctx.count("measurement_steps" if fresh.status == "tracking" else "blind_steps")
                    woke_early = True
                    break
    finally:
        seq += 1
        cmd_pub.put(VelocityCommand(header(seq), 0.0, 0.0, "stop", config.law))
