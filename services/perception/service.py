"""The perception service: frames in, pose measurements out (thesis 3.2-3.3).

Subscribes ``camera/frame`` (Frame) through a latest-value-wins slot: while a frame is
being processed newer ones overwrite each other, so the service always works on the
newest frame and never queues; frames older than ``max_frame_age_s`` at the time they
would be processed are dropped as stale. Publishes ``perception/pose``
(PoseMeasurement) for every processed frame, detected or not, with the frame's
``capture_stamp``, ``seq`` and PTU angles copied through for latency accounting and for
the tracker's bearing.

Config section ``[perception]`` (:class:`PerceptionServiceConfig`): the algorithm keys of
:class:`~services.perception.perception_config.PerceptionConfig` (``matcher``, ``pose_method``,
``ideal_features``, ``warps``, ROI and KLT tuning) plus ``template`` (image file),
``template_width_m`` (its physical width; or ``template = "sim"`` / ``"sim:D"`` to enrol
the capture renderer's fronto-parallel view at D metres, default 1.5, width taken from
the render), ``template_box`` ([x, y, w, h] or empty),
``camera`` (calibration JSON, or ``"sim"`` for shared.camera.sim_camera(); empty, the default:
the sim's lens when the template is the sim's, else none: no pose, and a loud warning at start
and in every heartbeat's ``no_calibration`` counter, never the sim's lens on real footage),
``threads``
(cv2.setNumThreads, default 1; docs/perception.md "Speed at 640x480" has the measurements) and
``max_frame_age_s``.

Counters in the heartbeat: ``frames``, ``processed``, ``detected``, ``dropped_frames``
(overwritten before processing), ``stale_frames``, ``bad_frames``, ``frames_rewritten``
(read in place from capture's ring and rewritten before the copy out was complete: dropped),
``published``, ``yaw_unmeasured`` (detections placed, their yaw not measured: a part hidden); per path that made the frame's result (Detection.source: ``klt``, ``aligned``, or
a search's region kind, search.py), ``frames_<source>`` and ``cpu_ms_<source>`` (the processing
thread's CPU time for those frames, OpenCV's helper threads not included): where the time goes.
"""
from __future__ import annotations

import asyncio
import math
import time
from typing import Optional

import cv2
import msgspec
import numpy as np

from services.perception.perception_config import PerceptionConfig, algorithm_config
from services.perception.pipeline import Detection, Perception, build_template
from services.perception.template import TemplateError, as_gray, read_image
from shared.camera import CameraFileError, CameraModel, sim_camera
from shared.allocator import map_large_blocks
from shared.config import ConfigError
from shared.messages import Frame, MessageError, PoseMeasurement, header, now
from shared.runner import compute_executor


class PerceptionServiceConfig(PerceptionConfig, forbid_unknown_fields=True):
    """``[perception]``: the algorithm's keys plus the files and the service's own (the module docstring says more)."""

    template: str = ""
    template_width_m: float = 0.4
    template_box: list[int] = msgspec.field(default_factory=list)
    camera: str = ""
    threads: int = 1
    max_frame_age_s: float = 0.5

    def validate(self) -> None:
        super().validate()
        if not self.template:
            raise ValueError("template: set the template image file")
        if not (self.template_width_m > 0):
            raise ValueError("template_width_m must be positive")
        if self.template_box and (len(self.template_box) != 4 or min(self.template_box[2:]) <= 0):
            raise ValueError("template_box must be [x, y, w, h] with positive w, h")
        if not 1 <= self.threads <= 16 or not self.max_frame_age_s > 0:
            raise ValueError("threads in 1..16 and max_frame_age_s > 0 required")


def is_sim_template(spec: str) -> bool:
    return spec == "sim" or spec.startswith("sim:")


def load_camera(spec: str, template: str = "") -> CameraModel | None:
    """The calibration of ``[perception] camera``; unset: the sim's lens for the sim's own
    template, else None (no pose: a real camera's lens is not the simulator's)."""
    if spec == "sim" or (not spec and is_sim_template(template)):
        return sim_camera()
    if not spec:
        return None
    try:
        return CameraModel.load(spec)
    except CameraFileError as error:
        raise ConfigError(f"perception.camera: {error}") from None


def sim_enrolment(spec: str, camera: CameraModel):
    """(image, width_m) of the simulated enrolment view for ``template = "sim[:D]"``."""
    from services.capture.render import Renderer, fronto_parallel_template

    try:
        distance = float(spec.partition(":")[2] or 1.5)
        view = fronto_parallel_template(distance, renderer=Renderer(camera))
    except ValueError as error:
        raise ConfigError(f"perception.template: {spec!r}: {error}") from None
    return view.image, float(view.plane_from_pixel[0, 0] * view.image.shape[1])


def build_perception(cfg: PerceptionServiceConfig) -> Perception:
    """The pipeline from the config, or ConfigError naming the file at fault."""
    camera = load_camera(cfg.camera, cfg.template)
    try:
        if is_sim_template(cfg.template):
            image, width_m = sim_enrolment(cfg.template, camera)
        else:
            image, width_m = read_image(cfg.template), cfg.template_width_m
        template = build_template(cfg.matcher, image, width_m, tuple(cfg.template_box) or None, cfg.warps)
        return Perception(template, camera, algorithm_config(cfg))
    except TemplateError as error:
        raise ConfigError(f"perception.template: {error}") from None


def process_in_place(perception: Perception, frame: Frame, image: np.ndarray) -> Optional[Detection]:
    """``perception.process`` of a frame read in place from the publisher's ring
    (``bus.latest(..., copy=False)``): its pixels are converted to gray in memory of our own
    first (the one copy out of the ring, a conversion perception makes anyway), and if the
    publisher rewrote the slot meanwhile (``frame.intact()`` False) the frame is dropped
    (None). A frame that owns its bytes is always intact."""
    try:
        gray = as_gray(image)
    except TemplateError:
        return perception.process(image, frame.header.capture_stamp)  # refused there, as a bad frame
    if np.may_share_memory(gray, image):  # already gray: as_gray returned the slot itself
        gray = gray.copy()
    if not frame.intact():
        return None
    start = time.thread_time()
    detection = perception.process(gray, frame.header.capture_stamp)
    detection.extra["thread_cpu_s"] = time.thread_time() - start
    return detection


def to_message(d: Detection, frame: Frame, seq: int) -> PoseMeasurement:
    """The bus message of a detection; pose fields zero unless detected with a finite pose."""
    msg = PoseMeasurement(
        header(seq, frame.header.capture_stamp),
        detected=False,
        certainty=float(d.certainty), weight=float(d.weight), inliers=int(d.inliers), matches=int(d.matches),
        roi=[int(v) for v in d.roi], frame_pan_rad=float(frame.pan_rad), frame_tilt_rad=float(frame.tilt_rad),
        frame_seq=int(frame.header.seq), matcher=d.matcher, processing_ms=float(d.processing_ms),
    )
    if d.detected and d.pose is not None:
        roll, pitch, yaw = d.pose.angles
        values = [d.pose.tx, d.pose.ty, d.pose.tz, roll, pitch, yaw, *d.centroid, d.pan_error_rad, d.tilt_error_rad]
        if all(math.isfinite(v) for v in values) and d.pose.tz > 0:
            msg.detected = True
            msg.tx, msg.ty, msg.tz, msg.roll, msg.pitch, msg.yaw = (float(v) for v in values[:6])
            msg.centroid = [float(d.centroid[0]), float(d.centroid[1])]
            if d.corners is not None and np.all(np.isfinite(d.corners)):
                msg.corners = [float(v) for v in np.asarray(d.corners, dtype=float).reshape(-1)[:8]]
            msg.pan_error_rad, msg.tilt_error_rad = float(d.pan_error_rad), float(d.tilt_error_rad)
            msg.yaw_measured = bool(d.yaw_measured)
            msg.yaw_sigma_rad = float(min(d.yaw_sigma_rad, math.pi))
    return msg


async def main(ctx) -> None:
    cfg: PerceptionServiceConfig = ctx.section(PerceptionServiceConfig, "perception")
    threads = getattr(ctx.args, "threads", None) or cfg.threads
    cv2.setNumThreads(threads)
    # A search's pyramids and a window's temporaries change size from frame to frame; in the compute
    # thread's arena they stayed resident as its high-water mark (a 64 MB heap, 34-57 MB of it
    # free; shared/allocator.py): blocks of 1 MB and more get their own mappings instead.
    map_large_blocks()
    loop = asyncio.get_running_loop()
    # One worker thread: OpenCV releases the GIL, so the event loop keeps receiving
    # (and overwriting) frames while one is processed. It also builds the pipeline: OpenCV's
    # own threads start with its first parallel call and take that thread's CPUs (all of
    # them, even when the bus threads are pinned).
    executor = compute_executor("perception")
    try:
        perception = await loop.run_in_executor(executor, build_perception, cfg)
    except BaseException:
        executor.shutdown(wait=False, cancel_futures=True)
        raise
    ctx.log.info("template %dx%d px, %.3f m wide, matcher=%s pose=%s ideal_features=%d threads=%d",
                 *perception.template.size, perception.template.width_m, cfg.matcher, cfg.pose_method,
                 perception.ideal_features, threads)
    if perception.undistort is None:
        ctx.log.warning("NO CAMERA CALIBRATION: [perception] camera is not set, so no pose is published (detections "
                        "stay image-only and the robot will not follow); set camera = \"camera.json\" from follow calibrate")
        ctx.counters["no_calibration"] = 1
    for name in ("frames", "processed", "detected", "yaw_unmeasured", "dropped_frames", "stale_frames", "bad_frames",
                 "frames_rewritten", "published"):
        ctx.counters.setdefault(name, 0)
    # Frames are read in place from capture's shared-memory ring (no copy of 900 KB on the
    # bus's latency path); process_in_place makes the one copy perception needs and drops
    # a frame whose slot was rewritten meanwhile.
    slot = ctx.bus.latest(ctx.keys.frame, Frame, copy=False)
    publisher = ctx.bus.publisher(ctx.keys.pose)
    seen, seq = 0, 0
    try:
        while not ctx.stop.is_set():
            frame = await slot.wait_new(timeout=0.5)
            if frame is None:
                continue
            ctx.counters["frames"] = slot.count
            ctx.counters["dropped_frames"] += max(0, slot.count - seen - 1)
            seen = slot.count
            if now() - frame.header.capture_stamp > cfg.max_frame_age_s:
                ctx.count("stale_frames")
                continue
            try:
                image = frame.image()
            except (ValueError, MessageError) as error:
                ctx.count("bad_frames")
                ctx.log.warning("bad frame %d: %s", frame.header.seq, error)
                continue
            detection = await loop.run_in_executor(executor, process_in_place, perception, frame, image)
            if detection is None:  # its ring slot was rewritten while we read it: what we read may be torn
                ctx.count("frames_rewritten")
                continue
            if detection.reason.startswith("bad frame"):
                ctx.count("bad_frames")
            ctx.count("processed")
            source = detection.source or "none"
            ctx.count(f"frames_{source}")
            ctx.count(f"cpu_ms_{source}", round(1000.0 * detection.extra.get("thread_cpu_s", 0.0), 3))
            seq += 1
            msg = to_message(detection, frame, seq)
            ctx.count("detected", int(msg.detected))
            ctx.count("yaw_unmeasured", int(msg.detected and not msg.yaw_measured))
            try:
                publisher.put(msg)
                ctx.count("published")
            except MessageError as error:  # a bug, not bad input: log it and keep serving
                ctx.log.error("pose not published: %s", error)
    finally:
        executor.shutdown(wait=False, cancel_futures=True)
