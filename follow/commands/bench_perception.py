"""`follow bench perception`: perception speed on 640x480 frames of the simulated target.

Frames come from the capture renderer (services/capture/render/): the textured torso
plane (a photograph from matplotlib's sample data) over the procedural background, lens
distortion and sensor noise, along a smooth walk (range 1.2-2.6 m, lateral +-0.3 m,
yaw +-45 deg, a little roll/pitch, 30 frames per second). They are rendered before timing.
The template is the renderer's fronto-parallel enrolment view at 1.5 m.

Each configuration runs the whole sequence in this one process through
services.perception.pipeline.Perception (undistortion included):
``sift_full`` searches the whole frame every time (the thesis's baseline), ``sift_roi``
and ``orb_roi`` use windowing (3.2.5), ``sift_roi_ecc`` adds the photometric homography
refinement (pipeline ``refine = "ecc"``), ``klt`` tracks with SIFT re-initialisation,
``ferns`` classifies with windowing. Results: fps (frames / wall time), per-frame ms
p50/p95, the process's CPU time per frame (``cpu_ms_p50``, ``fps_cpu`` = frames / CPU
seconds: the figure that other processes on the cores do not distort; all threads
counted), and the detection rate and median errors against the rendered truth.
``--yaw-range`` adds ``yaw_range_deg``: per matcher and distance, the largest |yaw| up to
which every view is detected with a yaw error under 10 deg.
"""
from __future__ import annotations

import math
import time

import cv2
import numpy as np

from follow.commands.common import CliError, emit_json, progress

CONFIGS = {
    "sift_full": dict(matcher="sift", use_roi=False),
    "sift_roi": dict(matcher="sift"),
    "sift_roi_ecc": dict(matcher="sift", refine="ecc"),
    "orb_roi": dict(matcher="orb"),
    "klt": dict(matcher="klt"),
    "ferns": dict(matcher="ferns"),
}


def trajectory(n: int, fps: float = 30.0):
    """Plane poses (R, t) of a person walking ahead and turning, n frames at ``fps``."""
    from services.perception.pose import matrix_from_euler

    for k in range(n):
        s = k / fps
        yaw = math.radians(45.0) * math.sin(2 * math.pi * s / 6.0)
        roll = math.radians(5.0) * math.sin(2 * math.pi * s / 2.3)
        pitch = math.radians(5.0) * math.sin(2 * math.pi * s / 3.1)
        t = np.array([0.3 * math.sin(2 * math.pi * s / 4.0), 0.05 * math.sin(2 * math.pi * s / 1.1), 1.9 + 0.7 * math.sin(2 * math.pi * s / 5.0)])
        yield matrix_from_euler(roll, pitch, yaw), t


def render_frames(n: int):
    from services.capture.render import Renderer, fronto_parallel_template
    from shared.camera import sim_camera

    camera = sim_camera()
    renderer = Renderer(camera, seed=1)
    enrolment = fronto_parallel_template(1.5, renderer=renderer)
    frames, truth = [], []
    for R, t in progress(trajectory(n), total=n, desc="render"):
        frames.append(renderer.render(R, t, noise_std=2.0)[0])
        truth.append((R, t))
    width_m = enrolment.plane_from_pixel[0, 0] * enrolment.image.shape[1]
    return camera, enrolment.image, width_m, frames, truth


def bench(name: str, camera, template_image, width_m, frames, truth) -> dict:
    from services.perception.perception_config import PerceptionConfig
    from services.perception.pipeline import Perception, build_template
    from services.perception.pose import euler_from_matrix

    config = PerceptionConfig(**CONFIGS[name])
    perception = Perception(build_template(config.matcher, template_image, width_m), camera, config)
    times, cpu, yaw_err, range_err, detected = [], [], [], [], 0
    start = time.perf_counter()
    for frame, (R, t) in zip(frames, truth):
        t0, c0 = time.perf_counter(), time.process_time()
        d = perception.process(frame)
        times.append((time.perf_counter() - t0) * 1000.0)
        cpu.append((time.process_time() - c0) * 1000.0)
        if d.detected and d.pose is not None:
            detected += 1
            yaw_err.append(abs(math.degrees(d.pose.angles[2] - euler_from_matrix(R)[2])))
            range_err.append(abs(d.pose.tz - t[2]))
    wall = time.perf_counter() - start
    return {
        "fps": len(frames) / wall,
        "ms_p50": float(np.percentile(times, 50)),
        "ms_p95": float(np.percentile(times, 95)),
        # CPU time of this process: what the frame costs without the other processes on the cores
        "cpu_ms_p50": float(np.percentile(cpu, 50)),
        "fps_cpu": 1000.0 * len(frames) / float(np.sum(cpu)),
        "detection_rate": detected / len(frames),
        "yaw_error_deg_p50": float(np.median(yaw_err)) if yaw_err else None,
        "range_error_m_p50": float(np.median(range_err)) if range_err else None,
    }


#: (label, matcher, warps) compared by --yaw-range
RANGE_CONFIGS = (("sift_plain", "sift", "none"), ("sift_yaw_warps", "sift", "yaw"), ("orb_yaw_warps", "orb", "yaw"), ("ferns", "ferns", "none"))


def yaw_range(camera, template_image, width_m, distances=(1.5, 2.5), step_deg: float = 2.5) -> dict:
    """Largest |yaw| up to which every view (both signs, step ``step_deg``) at each distance
    is detected with a yaw error under 10 deg: the matchers' orientation range (thesis
    figure 3.19 / table 4.1: about +-60 deg for SURF)."""
    from services.capture.render import Renderer
    from services.perception.perception_config import PerceptionConfig
    from services.perception.pipeline import Perception, build_template
    from services.perception.pose import matrix_from_euler

    renderer = Renderer(camera, seed=5)
    out = {}
    for label, matcher, warps in RANGE_CONFIGS:
        config = PerceptionConfig(matcher=matcher, warps=warps)
        perception = Perception(build_template(matcher, template_image, width_m, warps=warps), camera, config)
        limits = {}
        for distance in distances:
            reached = 0.0
            for yaw in np.arange(0.0, 89.0, step_deg):
                ok = True
                for sign in (1, -1):
                    perception.reset()
                    frame = renderer.render(matrix_from_euler(0.0, 0.0, math.radians(sign * yaw)), np.array([0.0, 0.0, distance]), noise_std=2.0)[0]
                    d = perception.process(frame)
                    ok &= bool(d.detected and d.pose is not None and abs(math.degrees(d.pose.angles[2]) - sign * yaw) < 10.0)
                if not ok:
                    break
                reached = float(yaw)
            limits[f"{distance:g}m"] = reached
        out[label] = limits
    return out


def add_arguments(parser) -> None:
    parser.add_argument("--frames", type=int, default=300, help="frames per configuration")
    parser.add_argument("--threads", type=int, default=1, help="cv2.setNumThreads for this process (measured: 1 is faster)")
    parser.add_argument("--only", nargs="+", choices=sorted(CONFIGS), help="run only these configurations")
    parser.add_argument("--yaw-range", action="store_true", help="also measure each matcher's yaw range (adds yaw_range_deg)")
    parser.add_argument("--json", action="store_true")


def run(args) -> int:
    if args.frames < 10:
        raise CliError("--frames must be at least 10")
    if args.threads < 1:
        raise CliError("--threads must be at least 1")
    cv2.setNumThreads(args.threads)
    camera, template_image, width_m, frames, truth = render_frames(args.frames)
    results = {}
    for name in progress(args.only or list(CONFIGS), desc="bench"):
        results[name] = bench(name, camera, template_image, width_m, frames, truth)
    base = results.get("sift_full", {}).get("fps")
    out = {
        "frame_size": [camera.width, camera.height],
        "frames": args.frames,
        "threads": args.threads,
        "results": results,
        "speedup_vs_sift_full": {k: v["fps"] / base for k, v in results.items()} if base else {},
    }
    if args.yaw_range:
        out["yaw_range_deg"] = yaw_range(camera, template_image, width_m)
    if args.json:
        emit_json(out)
    else:
        for name, r in results.items():
            print(f"{name:12s} {r['fps']:7.1f} fps  p50 {r['ms_p50']:6.1f} ms  p95 {r['ms_p95']:6.1f} ms  "
                  f"cpu {r['fps_cpu']:7.1f} fps {r['cpu_ms_p50']:6.1f} ms  detected {r['detection_rate']:.2f}")
        for name, limits in out.get("yaw_range_deg", {}).items():
            print(f"yaw range {name:15s} " + "  ".join(f"{k}: +-{v:g} deg" for k, v in limits.items()))
    return 0
