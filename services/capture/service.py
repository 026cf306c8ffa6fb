"""The capture service: frames from a source onto ``camera/frame``.

Config section ``[capture]`` (:class:`CaptureConfig`); ``--source``, ``--fps``,
``--path``, ``--device`` override it.

- ``sim``: renders, at ``fps``, the first ``sim/truth`` from the world process to arrive
  after each frame's due time (the person, the robot, the PTU angles, the other people;
  ``[world]`` says which realism parts to draw; the newest one when none comes within a
  frame period); ``header.capture_stamp`` is the stamp of that truth (the instant the
  depicted world state held) and ``pan_rad``/``tilt_rad`` its PTU angles (with
  ``[world] sensor_errors``: the reported ``hardware/ptu_state``'s at the capture stamp, as
  on the robot). No fresh truth (older than ``truth_timeout_s``): no frame.
- ``camera`` (``device``: index or URL), ``video`` / ``images`` (``path``, paced at
  ``fps``, ``loop`` to start over), ``replay`` (the camera frames of an MCAP recording
  at their recorded pace, with their recorded PTU angles): ``capture_stamp`` is the read
  time; pan/tilt (except replay's) are the reported ``hardware/ptu_state``'s at the
  capture stamp (interpolated between reports, or extrapolated at most 0.15 s beyond the
  newest: services/capture/ptu_angles.py) when a report is fresh, else 0.

Frame size: ``width``/``height`` 0 (the default) take the source's own size (a camera's
default mode, a video's, the first image's or recorded frame's; sim: 640x480). A size
that is configured and differs from what the source delivers is a config error at start
(exit 2) naming both sizes. Images that are empty or of another size or type later on are
refused (counter ``frames_refused``, a rate-limited warning, the reason in the heartbeat's
``notes`` for ``follow monitor``) and never published. At the end of a video or image
folder the service logs it and exits 0.
"""
from __future__ import annotations

import asyncio
import collections
import functools
import time
import cv2
import msgspec

from services.capture import render
from services.capture.ptu_angles import PtuHistory
from services.capture.sources import (SOURCES, CameraSource, ImagesSource, ReplaySource, SimSource, SourceError,
                                      VideoSource, check_image)
from shared import config as configlib
from shared.allocator import map_large_blocks
from shared.camera import CameraFileError, CameraModel, sim_camera
from shared.geometry import CameraMount
from shared.world import WorldConfig
from shared.messages import Frame, Header, PtuState, SimTruth, now
from shared.runner import compute_executor

PTU_STATE_FRESH_S = 0.5
SIM_SIZE = (640, 480)  # the simulated camera's (shared.camera.sim_camera)


class CaptureConfig(msgspec.Struct, forbid_unknown_fields=True):
    """``[capture]``: the frame source and its rate and size (the module docstring says more)."""

    source: str = "sim"
    fps: float = 20.0
    width: int = 0  # 0: the source's own size (sim: SIM_SIZE)
    height: int = 0
    device: str = "0"  # camera index or URL
    path: str = ""  # video file, image folder or recording
    loop: bool = False
    camera_file: str = ""  # calibration JSON; sim: the lens to render (default: shared.camera.sim_camera)
    noise_std: float = 2.0  # sim: sensor noise, grey levels
    exposure_s: float = render.DEFAULT_EXPOSURE_S  # sim: motion blur grows with it
    distort: bool = True  # sim: apply the lens distortion
    seed: int = 0
    truth_timeout_s: float = 0.5

    def validate(self) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"unknown source {self.source!r}; choose one of {', '.join(SOURCES)}")
        if not 0.1 <= self.fps <= 240.0:
            raise ValueError(f"fps must be in [0.1, 240], not {self.fps}")
        if (self.width, self.height) != (0, 0) and not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ValueError(f"bad frame size {self.width}x{self.height} (both 0: the source's own size)")
        if self.source in ("video", "images", "replay") and not self.path:
            raise ValueError(f"source {self.source!r} needs path")
        if not (0.0 <= self.noise_std <= 50.0 and 0.0 <= self.exposure_s <= 0.2 and self.truth_timeout_s > 0):
            raise ValueError("noise_std must be in [0, 50], exposure_s in [0, 0.2], truth_timeout_s > 0")


def add_arguments(parser) -> None:
    parser.add_argument("--source", help=", ".join(SOURCES))
    parser.add_argument("--fps", type=float)
    parser.add_argument("--path", help="video file, image folder or recording")
    parser.add_argument("--device", help="camera index or URL")


def capture_config(ctx) -> CaptureConfig:
    cfg = ctx.section(CaptureConfig, "capture")
    a = ctx.args
    cfg = msgspec.structs.replace(cfg, **{k: v for k, v in dict(source=a.source, fps=a.fps, path=a.path, device=a.device).items() if v is not None})
    try:
        cfg.validate()
    except ValueError as error:
        raise configlib.ConfigError(f"capture: {error}") from None
    if cfg.source == "sim" and (cfg.width, cfg.height) == (0, 0):
        cfg = msgspec.structs.replace(cfg, width=SIM_SIZE[0], height=SIM_SIZE[1])
    return cfg


def frame_size(cfg: CaptureConfig, source) -> tuple[int, int]:
    """The size of the frames to publish: the source's own unless configured; a configured
    size the source does not deliver is a ConfigError naming both."""
    configured = (cfg.width, cfg.height)
    native = source.frame_size
    where = f"{cfg.source} {cfg.path or cfg.device}"
    if configured == (0, 0):
        if native is None:
            raise configlib.ConfigError(f"capture: {where}: cannot tell its frame size; set [capture] width and height")
        return native
    if native is not None and native != configured:
        raise configlib.ConfigError(
            f"capture: configured size {configured[0]}x{configured[1]} differs from the source's {native[0]}x{native[1]} "
            f"({where}); remove [capture] width and height to take the source's size")
    return configured


def sim_camera_mount(sim_section) -> CameraMount:
    """The sim camera's mount from the ``[sim]`` table (its ``camera_height_m``: the world and the
    sim camera share that one setting; the world process validates the rest of the table)."""
    sim_section = {} if sim_section is None else sim_section  # no [sim] table: the default mount
    height = sim_section.get("camera_height_m", CameraMount.height_m) if isinstance(sim_section, dict) else None
    if isinstance(height, bool) or not isinstance(height, (int, float)) or not 0.2 <= height <= 2.5:
        raise configlib.ConfigError(f"sim.camera_height_m must be a number in [0.2, 2.5], not {height!r}")
    return CameraMount(height_m=float(height))


def ptu_history(ctx) -> PtuHistory:
    """The reported ``hardware/ptu_state`` history, fed from the bus: a frame's angles are the
    PTU's at its capture stamp (ptu_angles.py), else (0, 0), what a frame of a real camera
    without a PTU carries."""
    history = PtuHistory(fresh_s=PTU_STATE_FRESH_S)
    ctx.bus.subscribe(ctx.keys.ptu_state, PtuState,
                      lambda m: history.add(m.header.stamp, m.connected, m.pan_rad, m.tilt_rad))
    return history


def camera_model(cfg: CaptureConfig) -> CameraModel:
    if not cfg.camera_file:
        return sim_camera(cfg.width, cfg.height)
    try:
        model = CameraModel.load(cfg.camera_file)
    except CameraFileError as error:
        raise configlib.ConfigError(f"capture.camera_file: {error}") from None
    return model if (model.width, model.height) == (cfg.width, cfg.height) else model.scaled(cfg.width, cfg.height)


class Refusals:
    """Counts refused frames, keeps the last reason in the heartbeat's notes and logs them at
    most once a second."""

    def __init__(self, ctx) -> None:
        self.ctx = ctx
        self._last_log = 0.0

    def refuse(self, reason: str, name: str = "") -> None:
        self.ctx.count("frames_refused")
        self.ctx.notes["frames_refused"] = reason
        if time.monotonic() - self._last_log > 1.0:
            self._last_log = time.monotonic()
            self.ctx.log.warning("frame refused%s: %s (refused so far: %d)", f" ({name})" if name else "", reason,
                                 int(self.ctx.counters["frames_refused"]))


async def main(ctx) -> None:
    if ctx.args.threads is None:
        cv2.setNumThreads(1)  # one core for rendering/decoding; perception needs the other
    # The renderer's frame-sized float layers change size with what is in view; in the compute
    # thread's arena they left its free space resident and fragmenting, RSS rising in steps over a
    # soak (shared/allocator.py): blocks of 1 MB and more get their own mappings instead.
    map_large_blocks()
    cfg = capture_config(ctx)
    publisher = ctx.bus.publisher(ctx.keys.frame, shared_memory=True)
    executor = compute_executor("capture")  # its thread keeps every CPU when the bus threads are pinned
    try:
        if cfg.source == "sim":
            await run_sim(ctx, cfg, publisher, executor)
        else:
            await run_reader(ctx, cfg, publisher, executor)
    finally:
        executor.shutdown(wait=True)


def _frame(loan, image, header: Header, pan: float, tilt: float, source: str) -> Frame:
    """The frame to put: the loan's, when ``image`` was written into it; else one of ``image``
    (which the publisher copies into its ring)."""
    if loan is not None and image is loan.image:
        return loan.frame(header, pan, tilt, source)
    return Frame.from_image(image, header, pan, tilt, source=source, copy=False)


async def _wait_for_event(ctx, event: asyncio.Event, timeout_s: float) -> None:
    """Until ``event`` is set, the service stops or ``timeout_s`` passes."""
    waits = [asyncio.ensure_future(event.wait()), asyncio.ensure_future(ctx.stop.wait())]
    try:
        await asyncio.wait(waits, timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for waiting in waits:
            waiting.cancel()


async def _sleep_until(ctx, deadline: float) -> None:
    delay = deadline - asyncio.get_running_loop().time()
    if delay > 0:
        try:
            await asyncio.wait_for(ctx.stop.wait(), delay)
        except asyncio.TimeoutError:
            pass


async def run_sim(ctx, cfg: CaptureConfig, publisher, executor) -> None:
    mount = sim_camera_mount(ctx.config.get("sim"))
    world = ctx.section(WorldConfig, "world")
    loop = asyncio.get_running_loop()
    sim = await loop.run_in_executor(executor, lambda: SimSource(camera_model(cfg), mount, noise_std=cfg.noise_std,
                                                                 exposure_s=cfg.exposure_s, distort=cfg.distort, seed=cfg.seed,
                                                                 world=world))
    # With sensor errors the frames carry the PTU angles the driver reported, as on the robot.
    ptu = ptu_history(ctx) if world.sensor_errors else None
    truths: collections.deque = collections.deque(maxlen=2)  # (monotonic arrival, SimTruth)
    truth_arrived = asyncio.Event()

    def on_truth(msg: SimTruth) -> None:  # in the loop: the bus's subscribe hands it over
        truths.append((time.monotonic(), msg))
        truth_arrived.set()

    ctx.bus.subscribe(ctx.keys.truth, SimTruth, on_truth)
    refusals = Refusals(ctx)
    ctx.log.info("sim camera %dx%d at %.1f fps, noise %.1f, exposure %.3f s, distortion %s, world %s (%s)",
                 cfg.width, cfg.height, cfg.fps, cfg.noise_std, cfg.exposure_s, "on" if cfg.distort else "off",
                 world.name, world.summary())
    period = 1.0 / cfg.fps
    next_t = loop.time()
    last_seq = None
    while not ctx.stop.is_set():
        next_t += period
        if next_t < loop.time():  # rendering fell behind: skip, do not burst
            ctx.count("frames_late")
            next_t = loop.time() + period
        # A camera exposes at its own frame clock: draw the world as it is now, the first truth to
        # arrive from here (at most a frame period's wait), not the newest one, which is up to a
        # world step old (0-20 ms at the world's 50 Hz: a latency no camera has)
        truth_arrived.clear()
        await _wait_for_event(ctx, truth_arrived, min(period, cfg.truth_timeout_s))
        if not truths or time.monotonic() - truths[-1][0] > cfg.truth_timeout_s:
            ctx.count("waiting_for_truth")
            await _sleep_until(ctx, next_t)
            continue
        truth = truths[-1][1]
        previous = truths[0][1] if len(truths) == 2 else None
        if truth.header.seq == last_seq:
            ctx.count("truth_repeated")
        last_seq = truth.header.seq
        # Rendered straight into the bus's next ring slot: no copy of the frame on its way out.
        loan = publisher.loan_frame(cfg.width, cfg.height)
        try:
            image, blur = await loop.run_in_executor(executor, functools.partial(sim.render, truth, previous, out=loan.image))
        except Exception as error:  # noqa: BLE001 - a truth the renderer cannot draw costs one frame, not the service
            refusals.refuse(f"render failed: {type(error).__name__}: {error}")
            await _sleep_until(ctx, next_t)
            continue
        reason = check_image(image, cfg.width, cfg.height)
        if reason:
            refusals.refuse(reason)
        else:
            pan, tilt = ptu.at(truth.header.stamp, now()) if ptu is not None else (truth.pan_rad, truth.tilt_rad)
            publisher.put(_frame(loan, image, Header(0, now(), truth.header.stamp), pan, tilt, "sim"))
            ctx.count("frames_out")
            ctx.counters["target_blur_px"] = round(float((blur[0] ** 2 + blur[1] ** 2) ** 0.5), 2)
        await _sleep_until(ctx, next_t)


def open_source(cfg: CaptureConfig):
    if cfg.source == "camera":
        return CameraSource(cfg.device, cfg.width, cfg.height, cfg.fps)
    if cfg.source == "video":
        return VideoSource(cfg.path, cfg.loop)
    if cfg.source == "images":
        return ImagesSource(cfg.path, cfg.loop)
    return ReplaySource(cfg.path, cfg.loop)


async def run_reader(ctx, cfg: CaptureConfig, publisher, executor) -> None:
    loop = asyncio.get_running_loop()
    try:
        source = await loop.run_in_executor(executor, open_source, cfg)
    except SourceError as error:
        raise configlib.ConfigError(str(error)) from None
    try:
        cfg = msgspec.structs.replace(cfg, **dict(zip(("width", "height"), frame_size(cfg, source))))
    except configlib.ConfigError:
        source.close()
        raise
    ptu = ptu_history(ctx)
    refusals = Refusals(ctx)
    paced = cfg.source in ("video", "images")  # a camera delivers at its own rate
    period = 1.0 / cfg.fps
    next_t = loop.time()
    ctx.log.info("source %s %s, %dx%d, at %s", cfg.source, cfg.path or cfg.device, cfg.width, cfg.height,
                 f"{cfg.fps:.1f} fps" if paced else "camera rate")
    decodes_into_loans = isinstance(source, (CameraSource, VideoSource))  # cv2.VideoCapture.read(out)
    try:
        while not ctx.stop.is_set():
            # A camera or video decodes straight into the bus's next ring slot (no copy on the way out).
            loan = publisher.loan_frame(cfg.width, cfg.height) if decodes_into_loans else None
            captured = await loop.run_in_executor(executor, source.read, *(() if loan is None else (loan.image,)))
            if captured is None:
                ctx.log.info("end of %s %s after %d frames", cfg.source, cfg.path, int(ctx.counters.get("frames_out", 0)))
                return
            reason = check_image(captured.image, cfg.width, cfg.height)
            if reason:
                refusals.refuse(reason, captured.name)
            else:
                if captured.pan_rad is not None:  # the source knows them (a recording)
                    pan, tilt = captured.pan_rad, captured.tilt_rad
                else:
                    pan, tilt = ptu.at(captured.stamp, now())
                image = captured.image[..., 0] if captured.image.ndim == 3 and captured.image.shape[2] == 1 else captured.image
                publisher.put(_frame(loan, image, Header(0, now(), captured.stamp), pan, tilt, cfg.source))
                ctx.count("frames_out")
            if paced:
                next_t += period
                if next_t < loop.time():
                    next_t = loop.time()
                await _sleep_until(ctx, next_t)
    finally:
        source.close()
