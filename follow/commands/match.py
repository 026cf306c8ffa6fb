"""`follow match TEMPLATE IMAGE`: match an enrolled template against one image.

The whole TEMPLATE image (or ``--box``) is enrolled as the template, ``--width-m`` its
physical width. With ``--camera FILE`` the image is undistorted with that calibration and
the pose of the template plane is reported (metres, radians; camera optical frame).
A template without enough texture, an unreadable image or a bad camera file exits 2.
"""
from __future__ import annotations

import cv2

from follow.commands.common import CliError, camera_from_arg, emit_json, parse_box
from services.perception.matchers import MATCHERS
from services.perception.perception_config import PerceptionConfig
from services.perception.pipeline import Perception, build_template
from services.perception.pose import POSE_METHODS
from services.perception.template import WARP_PRESETS, TemplateError, read_image


def add_arguments(parser) -> None:
    parser.add_argument("template", help="template image file (the fronto-parallel view)")
    parser.add_argument("image", help="image to search")
    parser.add_argument("--matcher", default="sift", choices=MATCHERS, help="klt: one image is its SIFT initialisation")
    parser.add_argument("--camera", help="camera calibration JSON (enables undistortion and pose)")
    parser.add_argument("--width-m", type=float, default=0.4, help="physical width of the template in metres")
    parser.add_argument("--box", nargs="+", metavar="X,Y,W,H", help="enrol only this region of TEMPLATE: X,Y,W,H or X Y W H")
    parser.add_argument("--warps", choices=WARP_PRESETS, help="synthetic template views (default: the matcher's)")
    parser.add_argument("--pose-method", choices=POSE_METHODS, default="best")
    parser.add_argument("--json", action="store_true")


def run(args) -> int:
    cv2.setNumThreads(1)
    camera = camera_from_arg(args.camera)
    if not (args.width_m > 0):
        raise CliError("--width-m must be positive")
    box = parse_box(args.box) if args.box else None
    try:
        template = build_template(args.matcher, read_image(args.template), args.width_m, box, args.warps or "")
        image = read_image(args.image)
        perception = Perception(template, camera, PerceptionConfig(matcher=args.matcher, pose_method=args.pose_method))
    except TemplateError as error:
        raise CliError(str(error)) from None
    d = perception.process(image)
    out = {
        "detected": d.detected,
        "reason": d.reason,
        "homography": d.H.tolist() if d.detected else None,
        "matches": d.matches,
        "inliers": d.inliers,
        "certainty": d.certainty,
        "weight": d.weight,
        "corners": d.corners.tolist() if d.detected else None,
        "centroid": list(d.centroid) if d.detected else None,
        "ms": d.processing_ms,
        "matcher": args.matcher,
    }
    if camera is not None:
        out["pose"] = d.pose.as_dict() if d.detected and d.pose is not None else None
    if args.json:
        emit_json(out)
    else:
        if d.detected:
            print(f"detected: {d.inliers}/{d.matches} inliers, certainty {d.certainty:.2f}, {d.processing_ms:.1f} ms")
            if out.get("pose"):
                print("pose: " + ", ".join(f"{k}={v:.4f}" for k, v in out["pose"].items()))
        else:
            print(f"not detected ({d.reason}), {d.matches} matches, {d.processing_ms:.1f} ms")
    return 0
