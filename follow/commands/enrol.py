"""`follow enrol`: make the target template (thesis 3.7, step 1).

Take (``--device``, or ``--from-bus`` from the capture service's frames while the robot
runs, giving up after ``--timeout`` seconds without one, default 20) or load (``--image``)
a picture of the shirt, seen square on
(fronto-parallel: the camera's optical axis perpendicular to the shirt) at the following
distance the robot should keep, pick the region with ``--box X Y W H`` (pixels, also
``X,Y,W,H``; default the whole image), or, for a print seen at an angle, give its four
corners with ``--quad x1,y1,...,x4,y4`` (top-left, top-right, bottom-right, bottom-left):
it is rectified to a fronto-parallel view (services.perception.template.rectify_quad).
Give its physical width (``--width-m``), or, with ``--width-from-distance``, take the
width the picture shows at ``--distance-m`` through the calibration (``--camera``): W = d w /
fx (services.perception.template.width_at_distance). Ranges then scale with the enrolment
distance you measured: the focal length's calibration error cancels, and so does a curved
back that looks narrower than the tape says; your distance's error remains (a tape on the
floor: about 2 %). It needs a fronto-parallel picture (``--box``, not ``--quad``) with the
calibration's aspect ratio; ``--width-m`` is still recorded (``width_tape_m``)
and the two are compared. The region goes through the perception
service's own enrolment (services.perception.template.enrol: crop, texture check) and its
matcher (``--matcher``, default sift) counts the features of the fronto-parallel view;
fewer than ``--min-features`` (default 30) is refused (a plain shirt cannot be tracked; the
thesis's ideal count is about 400). The perception service itself refuses templates with
fewer than ``[perception] min_template_features`` (default 12): enrol warns when a template
it accepts (a lowered ``--min-features``) is under that.

Writes the template image (``--out``, default template.png) and a JSON sidecar next to it
(``template.json``): ``box`` (or ``quad``), ``width_m``, ``height_m``, ``features``,
``matcher``, ``distance_m``, ``size_px``, ``source``. The perception service reads the
image file (``[perception] template``, ``template_width_m``) and the calibration
(``camera``, ``--camera``: outside the simulator there is no pose without it); enrol prints
the lines.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import cv2

from follow.commands.common import CliError, emit_json, parse_box, parse_numbers
from follow.config_schema import add_bus_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--image", help="a picture of the target, fronto-parallel")
    source.add_argument("--device", help="take the picture: camera index, URL or video file")
    source.add_argument("--from-bus", action="store_true", help="take the picture from the robot's bus (capture running)")
    parser.add_argument("--warmup", type=int, default=10, help="--device: frames to skip while the camera settles (default 10)")
    parser.add_argument("--timeout", type=float, default=20.0, metavar="S",
                        help="--from-bus: give up after S seconds without camera frames (default 20)")
    region = parser.add_mutually_exclusive_group()
    region.add_argument("--box", nargs="+", metavar="X Y W H", help="the region, pixels: X Y W H or X,Y,W,H (default: whole image)")
    region.add_argument("--quad", nargs="+", metavar="x1,y1,...,x4,y4",
                        help="the print's corners (top-left, top-right, bottom-right, bottom-left), rectified to a fronto-parallel view")
    parser.add_argument("--camera", default="camera.json", help="the calibration for the printed config line (default camera.json)")
    parser.add_argument("--width-m", type=float, required=True, help="physical width of the region, metres")
    parser.add_argument("--distance-m", type=float, help="camera-to-shirt distance of the picture (the following distance)")
    parser.add_argument("--width-from-distance", action="store_true",
                        help="take the template's width from --distance-m and --camera's focal length (the width the "
                             "picture shows) instead of --width-m")
    parser.add_argument("--matcher", default="sift", help="matcher whose features are counted (default sift)")
    parser.add_argument("--min-features", type=int, default=30, help="refuse a template with fewer (default 30)")
    parser.add_argument("--out", default="template.png", help="template image to write (default template.png)")
    parser.add_argument("--json", action="store_true")
    add_bus_arguments(parser)


def grab_bus_frame(args: argparse.Namespace, warmup: int):
    """The first frame after ``warmup`` frames of the capture service's stream."""
    from follow.config_schema import collect_frames
    from shared.config import ConfigError

    frames = []

    def take(image) -> bool:
        frames.append(image)
        return len(frames) > warmup

    try:
        collect_frames(args, take, timeout_s=args.timeout)
    except ConfigError as error:
        raise CliError(str(error)) from None
    if not frames:
        raise CliError(f"no camera frames on the bus in {args.timeout:g} s (is capture running? --config/--connect/--robot)")
    return frames[-1]


def grab_frame(device: str, warmup: int):
    source: int | str = int(device) if device.isdigit() else device
    capture = cv2.VideoCapture(source)
    if not capture.isOpened():
        raise CliError(f"cannot open camera or video {device!r}")
    try:
        frame = None
        for _ in range(max(1, warmup + 1)):
            ok, image = capture.read()
            if ok:
                frame = image
            elif frame is not None:
                break  # a short video: keep its last frame
        if frame is None:
            raise CliError(f"no frame from {device!r}")
        return frame
    finally:
        capture.release()


def enrol_template(image, box, width_m: float, matcher_name: str, quad=None):
    """(template, feature count of the fronto-parallel view) via the perception core;
    TemplateError on an unusable region."""
    from services.perception.matchers import make_matcher
    from services.perception.template import enrol, rectify_quad

    if quad is not None:
        image = rectify_quad(image, quad)
    template = enrol(image, box=tuple(box) if box else None, width_m=width_m, warps="none")
    features = make_matcher(matcher_name).prepare(template)
    return template, int(features)


def width_from_distance(args: argparse.Namespace, image, box, quad) -> float:
    """``--width-from-distance``: the region's width at ``--distance-m`` through ``--camera``'s
    focal length; a line on stderr when it differs from the tape's ``--width-m`` by over 5 %."""
    from services.perception.template import TemplateError, width_at_distance
    from shared.camera import CameraFileError, CameraModel

    if quad is not None:
        raise CliError("--width-from-distance needs a fronto-parallel picture (--box), not --quad")
    if args.distance_m is None:
        raise CliError("--width-from-distance needs --distance-m (the camera-to-shirt distance of the picture)")
    height, width = image.shape[:2]
    try:
        camera = CameraModel.load(args.camera).for_size(width, height)
    except CameraFileError as error:
        raise CliError(f"--width-from-distance needs the calibration --camera {args.camera}: {error}") from None
    width_px = box[2] if box else width
    try:
        width_m = width_at_distance(width_px, args.distance_m, camera.fx)
    except TemplateError as error:
        raise CliError(str(error)) from None
    if abs(width_m / args.width_m - 1.0) > 0.05:
        print(f"follow enrol: the picture shows {width_m:.3f} m at {args.distance_m:g} m where the tape says {args.width_m:.3f} m "
              "(a curved back, or the distance or the calibration is off): ranges scale with the distance", file=sys.stderr)
    return width_m


def sidecar_path(image_path: Path) -> Path:
    return image_path.with_suffix(".json")


def run(args: argparse.Namespace) -> int:
    from services.perception.matchers import MATCHERS
    from services.perception.perception_config import PerceptionConfig
    from services.perception.template import TemplateError, read_image

    if not (math.isfinite(args.width_m) and args.width_m > 0):
        raise CliError("--width-m must be a positive number of metres")
    if args.distance_m is not None and not (math.isfinite(args.distance_m) and args.distance_m > 0):
        raise CliError("--distance-m must be a positive number of metres")
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise CliError("--timeout must be a positive number of seconds")
    if args.matcher not in MATCHERS:
        raise CliError(f"--matcher {args.matcher!r}: use one of {', '.join(MATCHERS)}")
    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".bmp", ".tif", ".tiff", ".ppm"):
        raise CliError(f"--out {out}: use a lossless image format (.png)")
    if not out.parent.exists() and str(out.parent) not in ("", "."):
        raise CliError(f"folder not found: {out.parent}")
    cv2.setNumThreads(2)
    try:
        if args.image:
            image = read_image(args.image)
        elif args.device:
            image = grab_frame(args.device, args.warmup)
        else:
            image = grab_bus_frame(args, min(args.warmup, 3))
    except TemplateError as error:
        raise CliError(str(error)) from None
    box = parse_box(args.box) if args.box else None
    quad = parse_numbers(args.quad, 8, "--quad", float) if args.quad else None
    if box:
        x, y, w, h = box
        H, W = image.shape[:2]
        if x < 0 or y < 0 or x + w > W or y + h > H:
            raise CliError(f"--box {x} {y} {w} {h} is not inside the {W}x{H} image")
    width_m = args.width_m
    if args.width_from_distance:
        width_m = width_from_distance(args, image, box, quad)
    try:
        template, features = enrol_template(image, box, width_m, args.matcher, quad)
    except TemplateError as error:
        raise CliError(f"cannot enrol: {error}") from None
    if features < args.min_features:
        raise CliError(f"the region has {features} {args.matcher} features, fewer than --min-features {args.min_features}: "
                       "pick a more textured region or move closer")
    floor = PerceptionConfig().min_template_features
    if features < floor:
        print(f"follow enrol: warning: {features} features is under the perception service's floor of {floor} "
              "([perception] min_template_features): it will refuse this template unless you lower that too", file=sys.stderr)
    w, h = template.size
    region = {"quad": [quad[i:i + 2] for i in range(0, 8, 2)]} if quad else {"box": list(box) if box else [0, 0, w, h]}
    if not cv2.imwrite(str(out), template.color):
        raise CliError(f"cannot write {out}")
    sidecar = {
        "template": out.name,
        "source": str(args.image or args.device or "bus"),
        **region,
        "size_px": [w, h],
        "width_m": width_m,
        "height_m": width_m * h / w,
        "width_tape_m": args.width_m,
        "width_from_distance": args.width_from_distance,
        "features": features,
        "matcher": args.matcher,
        "distance_m": args.distance_m,
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    sidecar_path(out).write_text(json.dumps(sidecar, indent=2) + "\n")
    snippet = (f'[perception]\ntemplate = "{out}"\ntemplate_width_m = {width_m:.4f}\nmatcher = "{args.matcher}"\n'
               f'camera = "{args.camera}"  # the calibration (follow calibrate --out {args.camera}): no pose without it outside the sim\n')
    if args.distance_m:
        snippet += f"[controller]\ndesired_range_m = {args.distance_m}\n"
    if args.json:
        emit_json({**sidecar, "file": str(out), "sidecar": str(sidecar_path(out)), "config": snippet})
    else:
        print(f"template {w}x{h} px, {width_m:.3f} m wide, {features} {args.matcher} features -> {out} (+ {sidecar_path(out).name})")
        print("robot config:\n" + "".join(f"  {line}\n" for line in snippet.splitlines()), end="", file=sys.stderr)
    return 0
