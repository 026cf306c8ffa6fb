"""Frames and a template for trying `follow run` without a robot (deploy/config/bench.toml).

    python deploy/bench/make_frames.py bench/ [--frames 8]

Renders the simulated target (services/capture/render/: the textured torso plane, the
sim camera's lens) walking about 1.9-2.1 m ahead into ``bench/frames/*.png`` and its
fronto-parallel enrolment view at 1.5 m into ``bench/template.png``; prints the template's
physical width (``[perception] template_width_m``). The capture service plays the folder
as its camera (``source = "images"``, ``loop = true``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # run from a checkout without installing

from services.capture import render  # noqa: E402
from shared.geometry import rot_y  # noqa: E402


def make(out: Path, frames: int = 8) -> float:
    """Write the frames and the template; return the template's width in metres."""
    (out / "frames").mkdir(parents=True, exist_ok=True)
    template = render.fronto_parallel_template(1.5)
    cv2.imwrite(str(out / "template.png"), template.image)
    for i in range(frames):
        t = np.array([0.1 * np.sin(0.8 * i), 0.0, 1.9 + 0.03 * i])
        cv2.imwrite(str(out / "frames" / f"{i:03d}.png"), render.render_view(rot_y(0.05 * np.sin(i)), t))
    return float(template.image.shape[1] * template.plane_from_pixel[0, 0])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--frames", type=int, default=8)
    args = parser.parse_args()
    width_m = make(args.out, args.frames)
    print(f"wrote {args.out}/frames ({args.frames} frames) and {args.out}/template.png; template_width_m = {width_m:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
