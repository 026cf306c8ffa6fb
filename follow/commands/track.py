"""`follow track SOURCE`: the perception service's own pipeline over a recorded source.

SOURCE is a video file, a folder of images (name order; other files ignored) or an MCAP
recording (its camera frames). Every frame goes through ``Perception.process`` in order,
nothing dropped, with the ``[perception]`` defaults of the service (PerceptionServiceConfig)
and ``--matcher`` / ``--pose-method``. ``--template`` is enrolled whole (``follow enrol`` makes
one, ``--quad`` rectifies it from a picture at an angle), ``--width-m`` its physical width.

With ``--camera`` the frames are undistorted and the pose is reported; a calibration of
another size is scaled when its aspect ratio is the frames' (else exit 2). Without one there
is no pose, and stderr says so. ``--json``: one object per frame (fields in the contract),
then a ``summary`` object. ``--out`` writes the frames with the detection drawn
(services/perception/overlay.py). Bad source, template or camera: one line, exit 2.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from follow.commands.common import CliError, camera_from_arg, emit_json, existing_file, progress
from services.perception.matchers import MATCHERS
from services.perception.pose import POSE_METHODS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", help="video file, folder of images, or MCAP recording")
    parser.add_argument("--template", required=True, help="the template image (fronto-parallel; see follow enrol)")
    parser.add_argument("--width-m", type=float, required=True, help="physical width of the template, metres")
    parser.add_argument("--camera", help="camera calibration JSON (undistortion and pose)")
    parser.add_argument("--matcher", choices=MATCHERS, help="default: the perception service's")
    parser.add_argument("--pose-method", choices=POSE_METHODS, help="default: the perception service's")
    parser.add_argument("--out", help="write the annotated frames to this video (.mp4, .avi)")
    parser.add_argument("--json", action="store_true", help="one JSON object per frame, then a summary object")


def open_source(path: str):
    """(frame source, frame count or None, frames per second or None) of SOURCE, or CliError."""
    from services.capture.sources import ImagesSource, ReplaySource, SourceError, VideoSource

    p = Path(path)
    # FFmpeg's own log lines ("moov atom not found") would precede our one line on stderr.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    try:
        if p.is_dir():
            source = ImagesSource(str(p))
            return source, len(source.files), None
        if not p.is_file():
            raise CliError(f"source not found: {p}")
        if p.suffix.lower() == ".mcap":
            source = ReplaySource(str(p), speed=math.inf)
            return source, None, None
        source = VideoSource(str(p))
        probe = cv2.VideoCapture(str(p))  # the count and rate for the progress bar and --out
        count, fps = int(probe.get(cv2.CAP_PROP_FRAME_COUNT)) or None, float(probe.get(cv2.CAP_PROP_FPS)) or None
        probe.release()
        return source, count, fps
    except SourceError as error:
        raise CliError(str(error)) from None


def build(args: argparse.Namespace):
    """(Perception, camera or None) from the service's defaults and the arguments, or CliError."""
    from services.perception.perception_config import algorithm_config
    from services.perception.pipeline import Perception, build_template
    from services.perception.service import PerceptionServiceConfig
    from services.perception.template import TemplateError, read_image

    if not (math.isfinite(args.width_m) and args.width_m > 0):
        raise CliError("--width-m must be a positive number of metres")
    service = PerceptionServiceConfig(template=args.template)
    algorithm = algorithm_config(service)
    algorithm.matcher = args.matcher or algorithm.matcher
    algorithm.pose_method = args.pose_method or algorithm.pose_method
    camera = camera_from_arg(args.camera)
    try:
        template = build_template(algorithm.matcher, read_image(existing_file(args.template, "template")), args.width_m, None, service.warps)
        return Perception(template, camera, algorithm), camera
    except TemplateError as error:
        raise CliError(f"template {args.template}: {error}") from None


def frame_record(index: int, name: str, d) -> dict:
    """The per-frame JSON object of the contract."""
    out = {
        "frame": index, "name": name, "detected": d.detected, "reason": d.reason,
        "H": d.H.tolist() if d.detected else None,
        "corners": d.corners.tolist() if d.detected else None,
        "inliers": d.inliers, "matches": d.matches, "certainty": d.certainty,
        "processing_ms": d.processing_ms, "source": d.source,
    }
    if d.pose is not None and d.detected:
        out["pose"] = {"t_m": d.pose.t.tolist(), "R": d.pose.R.tolist(), "tx_m": d.pose.tx, "tz_m": d.pose.tz,
                       "yaw_rad": d.pose.angles[2]}
    return out


def summary(times_ms: list[float], detected: int, wall_s: float) -> dict:
    times = np.asarray(times_ms, dtype=float)
    p50, p95 = (float(np.percentile(times, q)) for q in (50, 95)) if len(times) else (None, None)
    return {"summary": True, "frames": len(times), "detected": detected,
            "fps": len(times) / wall_s if wall_s > 0 and len(times) else 0.0,
            "processing_ms": {"p50": p50, "p95": p95}}


def run(args: argparse.Namespace) -> int:
    from services.perception.overlay import draw_detection
    from shared.camera import CameraFileError

    cv2.setNumThreads(1)  # the service's default (PerceptionServiceConfig.threads)
    source, count, fps = open_source(args.source)
    writer = None
    try:
        perception, camera = build(args)
        if camera is None:
            print("follow track: no --camera: homographies only, no pose (a pose needs this camera's calibration)", file=sys.stderr)
        if args.out and Path(args.out).suffix.lower() not in (".mp4", ".avi", ".mkv"):
            raise CliError(f"--out {args.out}: use .mp4, .avi or .mkv")
        times, detected, index = [], 0, 0
        start = time.perf_counter()
        with progress(total=count, desc="track", unit="frame") as bar:
            while True:
                captured = source.read()
                if captured is None:
                    break
                if index == 0 and camera is not None and isinstance(captured.image, np.ndarray):
                    height, width = captured.image.shape[:2]
                    try:
                        camera.for_size(width, height)
                    except CameraFileError as error:
                        raise CliError(f"--camera {args.camera}: {error}") from None
                d = perception.process(captured.image, timestamp=float(index))
                times.append(d.processing_ms)
                detected += int(d.detected)
                if args.json:
                    emit_json(frame_record(index, captured.name, d))
                if args.out and isinstance(captured.image, np.ndarray) and captured.image.ndim in (2, 3):
                    image = draw_detection(np.ascontiguousarray(captured.image[..., :3]) if captured.image.ndim == 3 else captured.image, d, f"#{index}")
                    if writer is None:
                        fourcc = cv2.VideoWriter_fourcc(*("mp4v" if args.out.lower().endswith(".mp4") else "MJPG"))
                        writer = cv2.VideoWriter(args.out, fourcc, fps or 30.0, (image.shape[1], image.shape[0]))
                        if not writer.isOpened():
                            raise CliError(f"cannot write video {args.out}")
                    writer.write(image)
                index += 1
                bar.update(1)
        if index == 0:
            raise CliError(f"{args.source}: no frames")
        result = summary(times, detected, time.perf_counter() - start)
    finally:
        source.close()
        if writer is not None:
            writer.release()
    if args.json:
        emit_json(result)
    else:
        print(f"{result['frames']} frames, target detected in {detected} ({100.0 * detected / result['frames']:.0f} %), "
              f"{result['fps']:.1f} frames/s, processing p50 {result['processing_ms']['p50']:.1f} ms")
    return 0
