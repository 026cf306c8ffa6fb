"""Perception alone in a sim world, open loop: how often it finds the target, how well it ranges it, who it mistakes.

``python deploy/bench/world_perception.py --world realistic --scenario straight --seconds 20``

The camera rides exactly ``--distance`` behind the walking target, the PTU aimed at it
(no controller, no tracker, no bus): each frame of ``--fps`` is rendered by the sim camera
(services/capture/sources.SimSource, with the world's people, light and cloth) and given
to the perception pipeline built as ``follow sim`` builds it (follow/sim_world.py: the
template enrolled from a rendered frame, the miscalibrated camera). Every frame is
processed, however long it takes, so the figures say what perception can do, not how fast
a loaded machine lets it run. Printed (JSON): frames, detections, detections while the
print was fully hidden, range error rms of the detections (horizontal distance camera to
print centre), detections nearer another person than the target, and the CPU time per
frame of rendering and of perception (thread time: what the work costs, not the wait),
perception's per result path (``by_source``: frames, CPU ms p50, CPU s in all), and the yaw
error by the print's visible share (``yaw_error_deg``, :func:`yaw_error_summary`: of every
detection, and of those that say they measured the yaw, ``Detection.yaw_measured``).

``--recording R.mcap`` (a ``follow sim --world realistic --record R.mcap`` run) replaces the walk
by the frames perception processed in that closed-loop run (the recorded poses' frame_seq), in
their order, through a pipeline built the same way: the searches after losses that the open loop
rarely has, at their share of the closed loop's frames.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run from a checkout without installing

from follow.sim_world import world_files  # noqa: E402
from services.capture.sources import SimSource  # noqa: E402
from services.perception.service import PerceptionServiceConfig, build_perception  # noqa: E402
from services.sim.people import default_pedestrians, pedestrian_poses, target_visibility  # noqa: E402
from services.sim.scenarios import Scenario  # noqa: E402
from shared.camera import sim_camera  # noqa: E402
from shared.geometry import TORSO_CENTRE_HEIGHT_M, camera_pose, wrap_angle  # noqa: E402
from shared.messages import Header, SimTruth  # noqa: E402
from shared.world import world_preset  # noqa: E402


def sim_perception(world, distance_m: float, seed: int):
    """The pipeline as ``follow sim`` builds it (follow/sim_world.py)."""
    folder = Path(tempfile.mkdtemp(prefix="world-perception-"))
    files = world_files(world, folder, distance_m, seed, "sift")
    return build_perception(PerceptionServiceConfig(template=str(files.template), template_width_m=files.template_width_m,
                                                    camera=str(files.perception_camera)))


def by_source(sources: list[str], cpu_s: list[float]) -> dict:
    """Per result path: [frames, CPU ms p50, CPU s in all]."""
    out = {}
    for source in dict.fromkeys(sources):
        values = [c for s, c in zip(sources, cpu_s) if s == source]
        out[source] = [len(values), round(1000 * float(np.median(values)), 1), round(float(np.sum(values)), 3)]
    return out


#: the visible shares the yaw error is summarised over: [low, high)
VISIBLE_BANDS = ((0.4, 0.7), (0.7, 0.9), (0.9, 1.01))


def yaw_error_summary(rows: list[dict]) -> dict:
    """Per visible band ("0.4-0.7", ...; rows' ``visible``), over the rows with a
    ``yaw_error_deg``: the detections' count and |error| p50 / p90 and counts over 10 and 20
    deg, all of them (``all``) and those with ``yaw_measured`` (``measured``). Empty bands
    give a count of 0 and None for the percentiles."""
    def figures(errors: list[float]) -> dict:
        e = np.abs(np.asarray(errors, dtype=float))
        if not e.size:
            return {"n": 0, "p50": None, "p90": None, "over_10": 0, "over_20": 0}
        return {"n": int(e.size), "p50": round(float(np.median(e)), 2), "p90": round(float(np.percentile(e, 90)), 2),
                "over_10": int(np.sum(e > 10.0)), "over_20": int(np.sum(e > 20.0))}

    out = {}
    for low, high in VISIBLE_BANDS:
        band = [r for r in rows if "yaw_error_deg" in r and low <= r["visible"] < high]
        out[f"{low:g}-{min(high, 1.0):g}"] = {"all": figures([r["yaw_error_deg"] for r in band]),
                                              "measured": figures([r["yaw_error_deg"] for r in band if r["yaw_measured"]])}
    return out


def recorded_frames(path: str) -> list[np.ndarray]:
    """The frames of a recording that perception processed (its poses' frame_seq), in order."""
    from shared import recording
    from shared.messages import Frame, PoseMeasurement

    keys = list(recording.info(path).counts)
    processed = {PoseMeasurement.decode(s.payload).frame_seq for s in recording.read(path, [k for k in keys if k.endswith("/perception/pose")])}
    frames = (Frame.decode(s.payload) for s in recording.read(path, [k for k in keys if k.endswith("/camera/frame")]))
    return [frame.image() for frame in frames if frame.header.seq in processed]


def replay(path: str, world_name: str, seed: int, distance_m: float) -> dict:
    """Perception over a closed-loop run's processed frames (``--recording``)."""
    cv2.setNumThreads(1)
    perception = sim_perception(world_preset(world_name), distance_m, seed)
    cpu, sources, detected = [], [], 0
    for k, image in enumerate(recorded_frames(path)):
        start = time.thread_time()
        detection = perception.process(image, float(k))
        cpu.append(time.thread_time() - start)
        sources.append(detection.source or "none")
        detected += bool(detection.detected)
    return {"recording": path, "frames": len(cpu), "detected": detected,
            "perception_cpu_ms_p50": round(1000 * float(np.median(cpu)), 1),
            "perception_cpu_ms_p95": round(1000 * float(np.percentile(cpu, 95)), 1),
            "perception_cpu_s": round(float(np.sum(cpu)), 3), "by_source": by_source(sources, cpu)}


def run(world_name: str, scenario_name: str, seconds: float, seed: int, distance_m: float, fps: float) -> dict:
    cv2.setNumThreads(1)
    world = world_preset(world_name)
    perception = sim_perception(world, distance_m, seed)
    scenario = Scenario(scenario_name, 1.0, seed, start=(distance_m, 0.0, 0.0))

    def path(t):
        s = scenario.state(max(0.0, t))
        return s.path_x_m, s.path_y_m, s.path_heading_rad

    people = default_pedestrians(world.people)
    source = SimSource(sim_camera(), seed=seed, world=world)
    previous = None
    rows = []
    render_cpu, perceive_cpu, sources = [], [], []
    for k in range(int(seconds * fps)):
        t = k / fps
        p = scenario.state(t)
        th = p.path_heading_rad
        rx, ry = p.path_x_m - distance_m * math.cos(th), p.path_y_m - distance_m * math.sin(th)
        pan, tilt = math.atan2(p.y_m - ry, p.x_m - rx) - th, math.atan2(TORSO_CENTRE_HEIGHT_M - 1.2, distance_m)
        poses = pedestrian_poses(people, t, path, distance_m) if people else []
        T = camera_pose(rx, ry, th, pan, tilt)
        in_view, visible = target_visibility(T, sim_camera(), (p.x_m, p.y_m, p.heading_rad), poses, TORSO_CENTRE_HEIGHT_M)
        truth = SimTruth(Header(k, t, t), t_s=t, person_x_m=p.x_m, person_y_m=p.y_m, person_heading_rad=p.heading_rad,
                         robot_x_m=rx, robot_y_m=ry, robot_theta_rad=th, pan_rad=pan, tilt_rad=tilt,
                         person_speed_m_s=p.speed_m_s, people=poses, target_in_view=in_view, target_visible=visible)
        a = time.thread_time()
        image, _ = source.render(truth, previous)
        b = time.thread_time()
        detection = perception.process(image, t)
        perceive_cpu.append(time.thread_time() - b)
        render_cpu.append(b - a)
        sources.append(detection.source or "none")
        previous = truth
        row = {"t": t, "visible": visible, "detected": bool(detection.detected)}
        if detection.detected and detection.pose is not None:
            est = np.asarray(detection.pose.t, float)
            true_range = math.hypot(p.x_m - T[0, 3], p.y_m - T[1, 3])
            row["range_error_m"] = math.hypot(est[0], est[2]) - true_range
            world_est = T[:3, :3] @ est + T[:3, 3]
            to_target = math.hypot(world_est[0] - p.x_m, world_est[1] - p.y_m)
            row["wrong"] = any(math.hypot(world_est[0] - x, world_est[1] - y) < to_target for x, y, _ in poses)
            # the true yaw: the print's normal (the person's heading) against the line of sight
            sight = math.atan2(p.y_m - T[1, 3], p.x_m - T[0, 3])
            true_yaw = -wrap_angle(p.heading_rad - sight)
            row["yaw_error_deg"] = math.degrees(wrap_angle(detection.pose.angles[2] - true_yaw))
            row["yaw_measured"] = bool(detection.yaw_measured)
        rows.append(row)
    detected = [r for r in rows if r["detected"]]
    errors = np.array([r["range_error_m"] for r in detected if "range_error_m" in r])
    return {
        "world": world.summary(), "scenario": scenario_name, "seed": seed, "distance_m": distance_m, "frames": len(rows),
        "frames_visible": sum(1 for r in rows if r["visible"] >= 0.5),
        "detected": len(detected),
        "detected_while_visible": sum(1 for r in detected if r["visible"] >= 0.5),
        "detected_while_hidden": sum(1 for r in detected if r["visible"] == 0.0),
        "range_error_rms_m": round(float(np.sqrt(np.mean(errors ** 2))), 4) if errors.size else None,
        "range_error_mean_m": round(float(errors.mean()), 4) if errors.size else None,
        "wrong_target_frames": sum(1 for r in detected if r.get("wrong")),
        "render_cpu_ms_p50": round(1000 * float(np.median(render_cpu)), 1),
        "perception_cpu_ms_p50": round(1000 * float(np.median(perceive_cpu)), 1),
        "perception_cpu_ms_p95": round(1000 * float(np.percentile(perceive_cpu, 95)), 1),
        "perception_cpu_s": round(float(np.sum(perceive_cpu)), 3), "by_source": by_source(sources, perceive_cpu),
        "yaw_error_deg": yaw_error_summary(rows),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="realistic", choices=("ideal", "realistic"))
    parser.add_argument("--scenario", default="straight")
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--distance", type=float, default=1.5)
    parser.add_argument("--fps", type=float, default=20.0)
    parser.add_argument("--recording", metavar="R.mcap", help="perception alone over the frames it processed in this follow sim recording")
    args = parser.parse_args()
    if args.recording:
        print(json.dumps(replay(args.recording, args.world, args.seed, args.distance)))
    else:
        print(json.dumps(run(args.world, args.scenario, args.seconds, args.seed, args.distance, args.fps)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
