"""A kinematic closed loop of the pure tracker, search and control loop over the sim's scenarios.

Not `follow sim`: no rendering, no perception, no processes. The person walks a scenario
(services/sim/scenarios.py); the robot is a unicycle with the controller's limits; the PTU
pans toward its set-point at the speed the controller asks of the unit (``[controller.ptu]
speed_rad_s``, or the paced speed of a centroid set-point: services/controller/ptu.py); an idealised detector sees the person every ``FRAME_S`` while they are inside the
camera's field of view (+-``HALF_FOV_RAD`` about the pan), 0.5-4 m away, at most 60 deg of yaw
to the line of sight (Table 4.1) and the person's image moves slower than ``BLUR_RATE_RAD_S``
(the rate of their direction in the camera frame: the camera sweeping past them, or them
running away from a camera that tracks them; faster, the exposure smears them past what
perception matches),
with Gaussian noise, and delivers the measurement ``DELAY_S`` after capture. It checks the controller's
own logic (search, gate, feed-forward, safe distance) on the scenarios when the machine is
too loaded for the real pipeline to run.

Its tracker turns as fast as the default did before session 14 (``sigma_yaw_accel_rad_s2``
2.0, :data:`TRACKER`): this detector sees the torso without its sway, the case an agile turn
rate suits, and the controller's logic is what is tested here. The default, 0.5, is chosen on
the realistic world's swaying people (docs/tracking-control.md, "The turn rate's random walk");
in this loop it follows a sidestep slower: `escape` seed 0's two searches found the person
after 3.35 and 4.25 s (the test asks every sidestep found within 5 s out of view, and one was
not), and a zigzag at 1.5 m/s paced is lost.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from services.controller import laws
from services.controller.loop import ControllerConfig, ControlLoop, StateInput
from services.controller.ptu import PtuAim, PtuConfig, PtuPacing
from services.controller.search import BearingTrend, Search, SearchConfig, bearing_rate, bearing_sigma
from services.controller.trail import Trail, TrailConfig
from services.sim.scenarios import Scenario
from services.tracker.ekf import Tracker, TrackerConfig
from services.tracker.models import PoseSample
from shared.geometry import base_point_to_odom
from shared.geometry import wrap_angle as wrap

DT_S = 0.05  # control ticks (20 Hz)
FRAME_S = 0.1  # detections at 10 Hz
DELAY_S = 0.1  # capture to measurement
HALF_FOV_RAD = math.radians(30.0)  # the sim camera: atan(320 / 525) = 31 deg
#: 0.6 rad/s for the sim's 20 ms exposure at 525 px focal length: a 6 px smear, where
#: perception lost the person 2.7 m away in re-rendered frames of a sim run's sweep
BLUR_RATE_RAD_S = 0.6
NOISE = (0.03, 0.05, math.radians(4.0))  # tx, tz (m), phi


@dataclass
class Result:
    range_error_rms_m: float
    min_distance_m: float
    #: [{lost_at_s, found_after_s or None, out_of_view_for_s}]: when the follower went searching,
    #: how long until it followed again, and how long the person had then been out of view
    searches: list = field(default_factory=list)
    given_up: bool = False


#: the tracker of the loop (the module docstring says why its turn rate is the agile 2.0)
TRACKER = TrackerConfig(sigma_yaw_accel_rad_s2=2.0)


def run(scenario: str, speed: float, seed: int, law: str = "hold", duration_s: float = 30.0,
        desired_range_m: float = 1.5, search_config: SearchConfig = SearchConfig(),
        ptu_config: PtuConfig = PtuConfig(), trail_config: TrailConfig = TrailConfig()) -> Result:
    sc = Scenario(scenario, speed, seed)
    rng = np.random.default_rng(seed)
    config = ControllerConfig(law=law, desired_range_m=desired_range_m, limits=laws.DESIGN_LIMITS, search=search_config,
                              ptu=ptu_config, trail=trail_config)
    loop, search, aim = ControlLoop(config), Search(config.search, config.ptu.speed_rad_s), PtuAim(config.ptu)
    pacing, pan_speed = PtuPacing(config.ptu), config.ptu.speed_rad_s
    trend = BearingTrend()
    trail = Trail(trail_config)
    tracker = Tracker(TRACKER)
    xr, yr, th, pan = -desired_range_m, 0.0, 0.0, 0.0
    pending: deque = deque()
    errors, distances, searches = [], [], []
    capture = 0.0
    last_seen = 0.0
    image_rate, in_camera = 0.0, None  # the person's direction in the camera frame, and its rate
    for k in range(int(duration_s / DT_S)):
        t = k * DT_S
        p = sc.state(t)
        dx, dy = p.x_m - xr, p.y_m - yr
        tz, tx = dx * math.cos(th) + dy * math.sin(th), dx * math.sin(th) - dy * math.cos(th)
        phi = wrap(th - p.heading_rad)
        rho, bearing = math.hypot(tx, tz), math.atan2(-tx, tz)
        errors.append(rho - desired_range_m)
        distances.append(rho)
        seen = (abs(wrap(bearing - pan)) < HALF_FOV_RAD and abs(wrap(phi + bearing)) < math.radians(60.0)
                and 0.5 < rho < 4.0 and abs(image_rate) <= BLUR_RATE_RAD_S)
        if seen:
            last_seen = t
        if seen and k % round(FRAME_S / DT_S) == 0:
            noisy = np.array([tx, tz, phi]) + rng.normal(0.0, NOISE)
            pending.append((t + DELAY_S, t, noisy, pan, wrap(bearing - pan)))
        tracker.add_odometry(t, xr, yr, th, loop.v, loop.omega)
        centroid = None
        while pending and pending[0][0] <= t + 1e-9:
            _, t_capture, z, frame_pan, pan_error = pending.popleft()
            if tracker.update(PoseSample(t_capture, *z, 0.3), arrived=t) in ("init", "fused", "reset"):
                centroid, capture = (frame_pan, pan_error, tracker.odometry.turned(t_capture, t)), t_capture
            trend.add(t_capture, frame_pan + pan_error)
        est = tracker.estimate(t)
        known = est.status in ("tracking", "predicting") or (est.status == "lost" and est.coasted)
        predicted = math.atan2(-est.tx, est.tz) if known else None  # the last known bearing
        sigma = bearing_sigma(est.tx, est.tz, est.covariance.reshape(-1)) if known else None
        measured = trend.rate(t)
        drift = measured if measured is not None else (bearing_rate(est.tx, est.tz, est.vx, est.vz) if known else 0.0)
        looking = search.step(est.status, predicted, est.since_measurement_s, t, sigma, drift,
                              math.hypot(est.tx, est.tz) if known else None, tracker.bearing_residual)
        if looking.changed and looking.state == "searching":
            searches.append({"lost_at_s": t, "found_after_s": None})
        elif looking.changed and looking.state == "following" and searches:
            searches[-1]["found_after_s"] = round(t - searches[-1]["lost_at_s"], 3)
            searches[-1]["out_of_view_for_s"] = round(t - searches[-1]["left_view_at_s"], 3)
        if looking.changed and looking.state == "searching":
            searches[-1]["left_view_at_s"] = last_seen
        if est.status == "tracking":  # the person's measured path, as the controller service keeps it
            trail.add(t, *base_point_to_odom(est.tx, est.tz, xr, yr, th))
        elif est.status == "lost":
            trail.clear()
        state = StateInput(t, est.status, est.tx, est.tz, est.phi, est.vx, est.vz, est.omega, capture)
        cmd = loop.step(state, t, looking.omega_rad_s, pursue=looking.pursue, aim=trail.aim(xr, yr, th))
        setpoint = None
        if looking.pan_rad is not None:
            setpoint = aim.toward(looking.pan_rad)
        elif centroid is not None:
            setpoint = aim.from_centroid(centroid[0], 0.0, centroid[1], 0.0, centroid[2])
        elif cmd.reason == "predict":
            setpoint = aim.from_bearing(est.tx, est.tz)
        if setpoint is not None:  # as the controller service: the search's looks at the top speed
            pan_speed = pacing.speed(aim.pan - pan, t) if setpoint.source != "search" else config.ptu.speed_rad_s
        step = pan_speed * DT_S  # the unit keeps the last speed it was sent
        pan += min(max(aim.pan - pan, -step), step)
        now_in_camera = wrap(bearing - pan)
        image_rate = 0.0 if in_camera is None else wrap(now_in_camera - in_camera) / DT_S
        in_camera = now_in_camera
        xr += cmd.v_m_s * math.cos(th) * DT_S
        yr += cmd.v_m_s * math.sin(th) * DT_S
        th = wrap(th + cmd.omega_rad_s * DT_S)
    start = round(2.0 / DT_S)  # after the start-up
    return Result(float(np.sqrt(np.mean(np.square(errors[start:])))), float(min(distances)), searches,
                  search.state == "given_up")


def main() -> None:
    """A markdown table of hold vs hybrid on every scenario, seed 0, at 1.0 and 1.5 m/s."""
    from services.sim.scenarios import SCENARIOS

    print("| scenario | speed | law | range error rms (m) | min distance (m) | searches: out of view for (s) |")
    print("|---|---|---|---|---|---|")
    for speed in (1.0, 1.5):
        for scenario in SCENARIOS:
            for law in ("hold", "hybrid"):
                r = run(scenario, speed, 0, law)
                found = ", ".join("never" if s["found_after_s"] is None else f"{s['out_of_view_for_s']:.2f}"
                                  for s in r.searches) or "-"
                print(f"| {scenario} | {speed:g} | {law} | {r.range_error_rms_m:.3f} | {r.min_distance_m:.2f} | {found} |",
                      flush=True)


if __name__ == "__main__":
    main()
