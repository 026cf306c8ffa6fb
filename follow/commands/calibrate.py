"""`follow calibrate`: chessboard camera calibration (OpenCV), written as the camera file the
capture and perception services read (shared.camera.CameraModel JSON).

Views come from a folder of images (``--images DIR``), or live from a camera or video
(``--device 0``, a V4L2 index, a URL or a video file) or from the frames the capture
service publishes on the robot's bus (``--from-bus``, the robot running): a view is taken
every ``--every`` seconds while the board is in sight, until ``--views`` are collected.
Per view: ``cv2.findChessboardCorners`` (``--board COLSxROWS`` inner corners), refined
with ``cv2.cornerSubPix``; then ``cv2.calibrateCamera`` (Zhang's method) with
``--square`` metres per square. The RMS reprojection error (pixels) and the per-view
errors are reported; views whose error is over 3x the median are listed as suspect.

JSON: ``file``, ``views_used``, ``views_rejected`` (no board found), ``views_still`` (live: the
board where an accepted view had it, skipped), ``rms_px``,
``per_view_rms_px``, ``suspect_views``, ``K``, ``dist``, ``fx``, ``fy``, ``cx``, ``cy``,
``width``, ``height``.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from follow.commands.common import CliError, emit_json, progress
from follow.config_schema import add_bus_arguments
from shared.camera import CameraModel
from shared.config import ConfigError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".webp")
MIN_VIEWS = 4


class CalibrationError(ValueError):
    """Not enough usable views, or images that do not fit together."""


@dataclass
class Calibration:
    camera: CameraModel
    rms_px: float
    per_view_rms_px: list[float]
    views: list[str]


def parse_board(text: str) -> tuple[int, int]:
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CliError(f"--board {text!r}: expected COLSxROWS inner corners, e.g. 9x6") from None
    if cols < 3 or rows < 3 or cols == rows:
        raise CliError(f"--board {text!r}: need at least 3x3 inner corners, and cols != rows (so the board's orientation is unambiguous)")
    return cols, rows


def board_points(board: tuple[int, int], square_m: float) -> np.ndarray:
    """The inner corners in the board's plane (z = 0), metres, row by row (OpenCV's order)."""
    cols, rows = board
    grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2).astype(np.float32)
    return np.c_[grid * square_m, np.zeros(len(grid), np.float32)]


def find_corners(gray: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners (N, 1, 2) of the board in a gray image, or None."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    found, corners = cv2.findChessboardCorners(gray, board, flags=flags)
    if not found:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    return cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria)


def calibrate(corners: list[np.ndarray], names: list[str], board: tuple[int, int], square_m: float,
              size: tuple[int, int], fix_k3: bool = True) -> Calibration:
    """Zhang's calibration (cv2.calibrateCamera) from the corner sets of several views."""
    if len(corners) < MIN_VIEWS:
        raise CalibrationError(f"{len(corners)} views with the board found; at least {MIN_VIEWS} needed (10-20 recommended)")
    objp = board_points(board, square_m)
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera([objp] * len(corners), corners, size, None, None, flags=flags)
    per_view = []
    for c, r, t in zip(corners, rvecs, tvecs):
        projected, _ = cv2.projectPoints(objp, r, t, K, dist)
        per_view.append(float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - c.reshape(-1, 2)) ** 2, axis=1)))))
    camera = CameraModel(size[0], size[1], K, dist.ravel()[:5])
    return Calibration(camera, float(rms), per_view, names)


def _gray(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def views_from_folder(folder: Path, board: tuple[int, int]):
    """(corner sets, names, image size, names without a board) from every image in ``folder``."""
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise CliError(f"no images ({', '.join(IMAGE_SUFFIXES)}) in {folder}")
    corners, names, rejected, size = [], [], [], None
    for path in progress(files, desc="calibrate", unit="image"):
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            rejected.append(f"{path.name} (unreadable)")
            continue
        this_size = (image.shape[1], image.shape[0])
        if size is None:
            size = this_size
        elif this_size != size:
            raise CliError(f"{path.name} is {this_size[0]}x{this_size[1]}, the others {size[0]}x{size[1]}: one camera mode per calibration")
        found = find_corners(image, board)
        if found is None:
            rejected.append(path.name)
        else:
            corners.append(found)
            names.append(path.name)
    return corners, names, size, rejected


#: a live view whose board corners moved less than this share of the image's diagonal (mean
#: over the corners) from an accepted view's adds nothing to the calibration: it is skipped
STILL_SHARE = 0.01


class LiveViews:
    """Collects views from a stream of frames: one every ``every_s`` seconds (of the stream's
    clock) in which the board is found and has moved since every accepted view (``STILL_SHARE``:
    a still board, or the same frame seen twice, would weigh one pose twice), until ``wanted``."""

    def __init__(self, board: tuple[int, int], wanted: int, every_s: float) -> None:
        self.board, self.wanted, self.every_s = board, wanted, every_s
        self.corners: list[np.ndarray] = []
        self.names: list[str] = []
        self.rejected: list[str] = []
        self.still = 0  # views skipped: the board where an accepted view already had it
        self.size: tuple[int, int] | None = None
        self.frames = 0
        self._last = -float("inf")
        self._bar = progress(total=wanted, desc="calibrate", unit="view")

    @property
    def done(self) -> bool:
        return len(self.corners) >= self.wanted

    def offer(self, image: np.ndarray, now: float) -> bool:
        """Consider one frame; True once enough views are collected."""
        self.frames += 1
        if now - self._last < self.every_s:
            return self.done
        gray = _gray(image)
        size = (gray.shape[1], gray.shape[0])
        if self.size is not None and size != self.size:
            raise CliError(f"frame {self.frames} is {size[0]}x{size[1]}, the first {self.size[0]}x{self.size[1]}: one camera mode per calibration")
        self.size = size
        found = find_corners(gray, self.board)
        if found is None:
            self.rejected.append(f"frame {self.frames}")
            return False
        still = STILL_SHARE * float(np.hypot(*size))
        if any(float(np.mean(np.linalg.norm(found.reshape(-1, 2) - seen.reshape(-1, 2), axis=1))) < still for seen in self.corners):
            self.still += 1
            return False
        self._last = now
        self.corners.append(found)
        self.names.append(f"frame {self.frames}")
        self._bar.update(1)
        return self.done

    def result(self):
        self._bar.close()
        return self.corners, self.names, self.size, self.rejected


def views_from_device(device: str, views: LiveViews, timeout_s: float):
    """Views from a live camera or a video file."""
    source: int | str = int(device) if device.isdigit() else device
    is_file = Path(device).is_file()
    capture = cv2.VideoCapture(source)
    if not capture.isOpened():
        raise CliError(f"cannot open camera or video {device!r}")
    deadline = time.monotonic() + timeout_s
    try:
        while not views.done and time.monotonic() < deadline:
            ok, frame = capture.read()
            if not ok:
                break  # end of a video file, or the camera went away
            # a video file runs on its own clock (decoding is faster than real time)
            views.offer(frame, capture.get(cv2.CAP_PROP_POS_MSEC) / 1e3 if is_file else time.monotonic())
    finally:
        capture.release()
    return views.result()


def views_from_bus(args: argparse.Namespace, views: LiveViews, timeout_s: float):
    """Views from the frames the capture service publishes (the robot running)."""
    from follow.config_schema import collect_frames

    try:
        seen = collect_frames(args, lambda image: views.offer(image, time.monotonic()), timeout_s)
    except ConfigError as error:
        raise CliError(str(error)) from None
    if seen == 0:
        raise CliError(f"no camera frames on the bus in {timeout_s:.0f} s (is capture running? --config/--connect/--robot)")
    return views.result()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--images", metavar="DIR", help="folder of chessboard images")
    source.add_argument("--device", help="live: camera index, URL or video file")
    source.add_argument("--from-bus", action="store_true", help="live: the camera frames on the robot's bus (capture running)")
    parser.add_argument("--board", default="9x6", help="inner corners COLSxROWS (default 9x6)")
    parser.add_argument("--square", type=float, default=0.025, help="square side in metres (default 0.025)")
    parser.add_argument("--views", type=int, default=15, help="live: views to collect (default 15)")
    parser.add_argument("--every", type=float, default=1.0, help="live: seconds between views (default 1; move the board)")
    parser.add_argument("--timeout", type=float, default=120.0, help="live: give up after S seconds")
    parser.add_argument("--free-k3", action="store_true", help="estimate k3 too (wide-angle lenses)")
    parser.add_argument("--out", default="camera.json", help="calibration file to write (default camera.json)")
    parser.add_argument("--json", action="store_true")
    add_bus_arguments(parser)


def run(args: argparse.Namespace) -> int:
    board = parse_board(args.board)
    if not args.square > 0:
        raise CliError("--square must be a positive length in metres")
    if args.views < MIN_VIEWS or not args.every >= 0 or not args.timeout > 0:
        raise CliError(f"--views must be at least {MIN_VIEWS}, --every >= 0 and --timeout > 0")
    out = Path(args.out)
    if not out.parent.exists() and str(out.parent) not in ("", "."):
        raise CliError(f"folder not found: {out.parent}")
    cv2.setNumThreads(2)  # a one-off tool: use both cores
    live = None
    if args.images:
        folder = Path(args.images)
        if not folder.is_dir():
            raise CliError(f"image folder not found: {folder}")
        corners, names, size, rejected = views_from_folder(folder, board)
    else:
        live = LiveViews(board, args.views, args.every)
        if args.device:
            corners, names, size, rejected = views_from_device(args.device, live, args.timeout)
        else:
            corners, names, size, rejected = views_from_bus(args, live, args.timeout)
    if size is None:
        raise CliError("no readable image")
    try:
        result = calibrate(corners, names, board, args.square, size, fix_k3=not args.free_k3)
    except CalibrationError as error:
        raise CliError(f"{error} (board {board[0]}x{board[1]} inner corners; rejected: {len(rejected)})") from None
    median = float(np.median(result.per_view_rms_px))
    suspect = [n for n, e in zip(result.views, result.per_view_rms_px) if e > 3 * max(median, 0.05)]
    try:
        result.camera.save(out, rms_px=result.rms_px, views=len(result.views), board=list(board), square_m=args.square)
    except OSError as error:
        raise CliError(f"cannot write {out}: {error.strerror or error}") from None
    cam = result.camera
    summary = {
        "file": str(out), "width": cam.width, "height": cam.height,
        "views_used": len(result.views), "views_rejected": rejected,
        "views_still": live.still if live is not None else 0,
        "rms_px": result.rms_px, "per_view_rms_px": dict(zip(result.views, result.per_view_rms_px)),
        "suspect_views": suspect,
        "fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "K": cam.K, "dist": cam.dist,
    }
    if args.json:
        emit_json(summary)
    else:
        print(f"{len(result.views)} views ({len(rejected)} without the board): RMS reprojection error {result.rms_px:.3f} px")
        print(f"fx {cam.fx:.1f}  fy {cam.fy:.1f}  cx {cam.cx:.1f}  cy {cam.cy:.1f}  dist {np.round(cam.dist, 4).tolist()}")
        if suspect:
            print(f"suspect views (error > 3x median): {', '.join(suspect)}", file=sys.stderr)
        print(f"wrote {out}")
    return 0
