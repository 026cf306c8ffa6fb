"""Frame sources of the capture service: ``camera``, ``video``, ``images``, ``replay``, ``sim``.

No bus, no asyncio: each source is a small class with a blocking ``read()`` (the service
calls it from a worker thread) returning a :class:`Captured` image, or ``None`` at the
end of the stream, and ``close()``. Decoding and device access are OpenCV's
(``cv2.VideoCapture``, ``cv2.imread``); the sim source renders with
services/capture/render/ (world geometry: shared/geometry.py).

Every image a source yields passes :func:`check_image` in the service before it becomes
a :class:`~shared.messages.Frame`: the wrong size, type or channel count, or an empty
image, is refused, counted and logged, never published and never resized silently.
Each source reports the size it delivers (``frame_size``, width x height, None when it
cannot tell before reading), which the service takes as the frame size unless the config
sets one.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from services.capture import render
from services.capture.render.scene import Scene
from shared.camera import CameraModel
from shared.geometry import TORSO_CENTRE_HEIGHT_M, CameraMount, camera_pose, plane_in_camera, torso_pose, wrap_angle
from shared.messages import SimTruth
from shared.world import WorldConfig, world_preset

log = logging.getLogger("follow.capture.sources")

SOURCES = ("sim", "camera", "video", "images", "replay")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")


class SourceError(RuntimeError):
    """A source that cannot be used (no device, missing file, not implemented): one line."""


@dataclass
class Captured:
    """One image from a source. ``stamp``: wall-clock capture time (``time.time()``);
    ``pan_rad``/``tilt_rad``: PTU angles at capture when the source knows them (sim), else None."""

    image: object
    stamp: float
    pan_rad: Optional[float] = None
    tilt_rad: Optional[float] = None
    name: str = ""


def check_image(image, width: int, height: int) -> Optional[str]:
    """Why ``image`` cannot be a frame of ``width`` x ``height`` (BGR or mono, uint8), or None."""
    if image is None:
        return "empty (no image)"
    if not isinstance(image, np.ndarray):
        return f"not an image array ({type(image).__name__})"
    if image.size == 0:
        return "empty (zero pixels)"
    if image.dtype != np.uint8:
        return f"pixel type {image.dtype}, expected uint8"
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        return f"shape {image.shape}, expected (H, W) or (H, W, 3)"
    if image.shape[:2] != (height, width):
        return f"size {image.shape[1]}x{image.shape[0]}, expected {width}x{height}"
    return None


# --------------------------------------------------------------------------------------
# Real sources
# --------------------------------------------------------------------------------------


class CameraSource:
    """A camera by index (``"0"``) or URL (RTSP/HTTP/GStreamer, anything ``cv2.VideoCapture``
    opens), asking for ``width`` x ``height`` at ``fps``. Read failures are counted; after
    ``reopen_after`` failures in a row the device is released and reopened (a camera that
    was unplugged comes back)."""

    name = "camera"

    def __init__(self, device: str, width: int, height: int, fps: float, reopen_after: int = 30):
        """``width``/``height`` 0: the camera's own size."""
        self.device = device
        self.width, self.height, self.fps = width, height, fps
        self.reopen_after = reopen_after
        self.failures = 0
        self.reopens = 0
        self._cap = self._open()

    def _open(self):
        target = int(self.device) if self.device.strip().isdigit() else self.device
        cap = cv2.VideoCapture(target)
        if not cap.isOpened():
            cap.release()
            raise SourceError(f"camera {self.device!r}: cannot open (no such device or URL)")
        if self.width and self.height:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        cap.set(cv2.CAP_PROP_FPS, self.fps)
        self.frame_size = _reported_size(cap)
        return cap

    def read(self, out: Optional[np.ndarray] = None) -> Optional[Captured]:
        """The next image; decoded into ``out`` (a loaned bus slot) when it has the frame's shape."""
        ok, image = self._cap.read(out)
        stamp = time.time()
        if ok:
            self.failures = 0
            return Captured(image, stamp)
        self.failures += 1
        if self.failures >= self.reopen_after:
            log.warning("camera %s: %d failed reads in a row, reopening", self.device, self.failures)
            self._cap.release()
            time.sleep(0.5)
            try:
                self._cap = self._open()
                self.reopens += 1
            except SourceError as error:
                log.warning("%s", error)
            self.failures = 0
        return Captured(None, stamp)  # refused (and counted) by the service

    def close(self) -> None:
        self._cap.release()


class VideoSource:
    """A video file, frame by frame (the service paces it at the configured fps); with
    ``loop`` it starts over at the end."""

    name = "video"

    def __init__(self, path: str, loop: bool = False):
        if not Path(path).is_file():
            raise SourceError(f"video {path!r}: no such file")
        self.path, self.loop = path, loop
        self._cap = cv2.VideoCapture(path)
        if not self._cap.isOpened():
            raise SourceError(f"video {path!r}: OpenCV cannot decode it")
        self.frame_size = _reported_size(self._cap)
        self.index = 0

    def read(self, out: Optional[np.ndarray] = None) -> Optional[Captured]:
        """The next image; decoded into ``out`` (a loaned bus slot) when it has the frame's shape."""
        ok, image = self._cap.read(out)
        if not ok and self.loop and self.index > 0:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            self.index = 0
            ok, image = self._cap.read(out)
        if not ok:
            return None
        self.index += 1
        return Captured(image, time.time(), name=f"{Path(self.path).name}#{self.index}")

    def close(self) -> None:
        self._cap.release()


class ImagesSource:
    """The images of a folder in name order (``IMAGE_SUFFIXES``); unreadable files come out as
    empty captures, which the service refuses and counts. ``loop`` starts over at the end."""

    name = "images"

    def __init__(self, folder: str, loop: bool = False):
        root = Path(folder)
        if not root.is_dir():
            raise SourceError(f"images {folder!r}: no such folder")
        self.files = sorted(p for p in root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not self.files:
            raise SourceError(f"images {folder!r}: no image files ({', '.join(IMAGE_SUFFIXES)})")
        self.loop = loop
        self.index = 0
        self.frame_size = next((_image_size(image) for image in map(_imread, self.files) if image is not None), None)

    def read(self) -> Optional[Captured]:
        if self.index >= len(self.files):
            if not self.loop:
                return None
            self.index = 0
        path = self.files[self.index]
        self.index += 1
        return Captured(_imread(path), time.time(), name=path.name)

    def close(self) -> None:
        pass


class ReplaySource:
    """The camera frames of an MCAP recording of ``follow record`` (read with
    shared/recording.py), at their recorded pace (``speed`` x real time), with their recorded
    PTU angles. A recorded payload that is not a valid frame comes out as an empty capture,
    which the service refuses and counts. ``loop`` starts over at the end."""

    name = "replay"

    def __init__(self, path: str, loop: bool = False, speed: float = 1.0):
        from shared import recording

        self._recording = recording
        try:
            summary = recording.info(path)
        except recording.RecordingError as error:
            raise SourceError(f"replay: {error}") from None
        self.keys = sorted(k for k in summary.counts if k.endswith("/camera/frame"))
        if not self.keys:
            raise SourceError(f"replay {path!r}: the recording holds no camera frames")
        self.path, self.loop, self.speed = path, loop, speed
        self.frame_size = self._first_frame_size()
        self._start()

    def _first_frame_size(self) -> Optional[tuple[int, int]]:
        from shared.messages import Frame, MessageError

        samples = self._recording.read(self.path, self.keys)
        try:
            for sample in samples:
                try:
                    frame = Frame.decode(sample.payload)
                except MessageError:
                    continue
                return frame.width, frame.height
        finally:
            samples.close()
        return None

    def _start(self) -> None:
        self._samples = self._recording.read(self.path, self.keys)
        self._first_ns: Optional[int] = None
        self._t0 = time.monotonic()

    def read(self) -> Optional[Captured]:
        from shared.messages import Frame, MessageError

        sample = next(self._samples, None)
        if sample is None and self.loop and self._first_ns is not None:
            self._start()
            sample = next(self._samples, None)
        if sample is None:
            return None
        if self._first_ns is None:
            self._first_ns = sample.log_time_ns
        delay = self._t0 + self._recording.schedule_s(sample.log_time_ns, self._first_ns, self.speed) - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        try:
            frame = Frame.decode(sample.payload)
        except MessageError as error:
            return Captured(None, time.time(), name=f"recorded seq {sample.sequence}: {error}")
        return Captured(frame.image(), time.time(), frame.pan_rad, frame.tilt_rad, name=f"seq {frame.header.seq}")

    def close(self) -> None:
        close = getattr(self._samples, "close", None)
        if close:
            close()


def _reported_size(cap) -> Optional[tuple[int, int]]:
    """The frame size a ``cv2.VideoCapture`` reports, or None when it reports none."""
    size = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    return size if min(size) > 0 else None


def _imread(path: Path):
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED)


def _image_size(image: np.ndarray) -> tuple[int, int]:
    return int(image.shape[1]), int(image.shape[0])


# --------------------------------------------------------------------------------------
# The simulated camera
# --------------------------------------------------------------------------------------


class SimSource:
    """Renders what the robot's camera sees from the world's truth (``SimTruth``): the torso
    plane at the person's pose, the background from the camera's pose (robot pose plus PTU
    pan/tilt), smeared by the motion between the two newest truth samples, distorted by the
    lens and noised. With ``world`` (``[world]``, default the ideal world) also the other
    people, the cloth and the light (services/capture/render/scene.py). Not a ``read()``
    source: the service hands it the newest truths."""

    name = "sim"

    def __init__(self, camera: CameraModel, mount: CameraMount = CameraMount(), *, noise_std: float = 2.0,
                 exposure_s: float = render.DEFAULT_EXPOSURE_S, distort: bool = True, seed: int = 0,
                 world: Optional[WorldConfig] = None):
        self.camera = camera
        self.mount = mount
        self.noise_std = noise_std
        self.exposure_s = exposure_s
        self.distort = distort
        self.renderer = render.Renderer(camera, seed=seed)
        self.world = world or world_preset("ideal")
        self.scene = Scene(self.world, self.renderer.lens.canvas_size[0] if distort else camera.width, camera.fx, camera.width, seed)

    def view(self, truth: SimTruth, centre_height_m: float = TORSO_CENTRE_HEIGHT_M):
        """(T_world_camera, R, t): the camera pose and the torso plane in the camera frame."""
        T = camera_pose(truth.robot_x_m, truth.robot_y_m, truth.robot_theta_rad, truth.pan_rad, truth.tilt_rad, self.mount)
        R, t = plane_in_camera(T, torso_pose(truth.person_x_m, truth.person_y_m, truth.person_heading_rad, centre_height_m))
        return T, R, t

    def render(self, truth: SimTruth, previous: Optional[SimTruth] = None,
               out: Optional[np.ndarray] = None) -> tuple[np.ndarray, tuple[float, float]]:
        """The frame for ``truth`` (written into ``out`` if given) and the target smear (pixels) used."""
        height = self.scene.torso_height_m(truth)
        T, R, t = self.view(truth, height)
        target_blur = background_blur = (0.0, 0.0)
        if previous is not None and 0.0 < truth.t_s - previous.t_s < 0.5:
            dt = truth.t_s - previous.t_s
            _, R0, t0 = self.view(previous, height)
            yaw_rate = wrap_angle(truth.robot_theta_rad + truth.pan_rad - previous.robot_theta_rad - previous.pan_rad) / dt
            pitch_rate = (truth.tilt_rad - previous.tilt_rad) / dt
            target_blur, background_blur = render.blur_vectors(self.camera, R0, t0, R, t, yaw_rate, pitch_rate, dt, self.exposure_s)
        image, _ = self.renderer.render(R, t, T, target_blur_px=target_blur, background_blur_px=background_blur,
                                        noise_std=self.noise_std, distort=self.distort, out=out,
                                        **self.scene.render_options(truth, T))
        return image, target_blur
