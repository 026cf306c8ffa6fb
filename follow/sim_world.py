"""The world side of `follow sim`'s run files: the ``[world]`` table, the enrolled template, perception's calibration.

- ideal world: the template is the renderer's ideal fronto-parallel view
  (``services.capture.render.fronto_parallel_template``), perception gets the exact camera
  and print width (today's best case, kept for regressions);
- realistic world: enrolment as a user does it: one frame of the standing person as the
  sim camera renders it (lens, noise, light, cloth; nobody else in view) goes through
  ``follow enrol --image --box --width-m`` (a subprocess, the user's command); the box is
  the print's outline 3 px inside, and the width the print's straight width across the
  curved back. With ``sensor_errors`` the width given is ``PRINT_WIDTH_ERROR`` (3 %) too
  wide and perception's camera file has focal lengths ``INTRINSICS_ERROR`` (2 %) too long,
  as a user's measuring and calibration would be (both errors make ranges read long; they
  do not cancel).
"""
from __future__ import annotations

import json
import math
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.child_python import child_env, module_command
from shared.world import WorldConfig

INTRINSICS_ERROR = 0.02
PRINT_WIDTH_ERROR = 0.03
#: the user's measured enrolment distance: 2 % long (3 cm at 1.5 m, a tape on the floor)
ENROL_DISTANCE_ERROR = 0.02
ENROL_BOX_INSET_PX = 3


class EnrolError(RuntimeError):
    """`follow enrol` refused the rendered enrolment frame (its one-line reason)."""


@dataclass(frozen=True)
class WorldFiles:
    """What the services' config takes from the world: perception's camera file, the
    template image and its width, and the ``[world]`` table."""

    perception_camera: Path
    template: Path
    template_width_m: float
    table: dict


def _start_truth(world: WorldConfig, start_distance_m: float, seed: int):
    """The world's truth while the person stands at the start (as ``follow sim`` begins)."""
    from services.hardware.emulators import PioneerEmulator, PtuEmulator
    from services.sim.world import SimConfig, World
    from shared.messages import header

    alone = WorldConfig(**{**world.summary(), "people": 0, "sensor_errors": False})
    sim = World(SimConfig(start_distance_m=start_distance_m, seed=seed), PioneerEmulator(), PtuEmulator(), world=alone)
    return sim.truth(header(0)), sim.mount, alone


def enrolment_frame(world: WorldConfig, start_distance_m: float, seed: int):
    """(frame, box (x, y, w, h), width_m of the box) of the standing target as the sim camera
    renders it; the box is the print's outline ``ENROL_BOX_INSET_PX`` inside."""
    import cv2

    from services.capture.render.cloth import Cloth
    from services.capture.sources import SimSource
    from shared.camera import sim_camera
    from shared.geometry import TORSO_SIZE_M

    truth, mount, alone = _start_truth(world, start_distance_m, seed)
    source = SimSource(sim_camera(), mount, seed=seed, world=alone)
    frame, _ = source.render(truth)
    width_m, height_m = TORSO_SIZE_M
    cloth = Cloth() if world.cloth else None
    half = (cloth.chord_m(width_m) if cloth else width_m) / 2.0
    sag = cloth.radius_m * (1.0 - math.cos(width_m / (2.0 * cloth.radius_m))) if cloth else 0.0
    outline = np.array([[x, y, z] for x, z in ((-half, sag), (0.0, 0.0), (half, sag)) for y in (-height_m / 2, height_m / 2)])
    T, R, t = source.view(truth, source.scene.torso_height_m(truth))
    rvec, _ = cv2.Rodrigues(R)
    camera = source.camera
    pixels, _ = cv2.projectPoints(outline, rvec, t, camera.K, camera.dist)
    pixels = pixels.reshape(-1, 2)
    x0, y0 = np.ceil(pixels.min(axis=0)).astype(int) + ENROL_BOX_INSET_PX
    x1, y1 = np.floor(pixels.max(axis=0)).astype(int) - ENROL_BOX_INSET_PX
    box = (int(x0), int(y0), int(x1 - x0), int(y1 - y0))
    print_px = float(pixels[:, 0].max() - pixels[:, 0].min())
    return frame, box, 2.0 * half * box[2] / print_px


def world_files(world: WorldConfig, run_dir: Path, start_distance_m: float, seed: int, matcher: str) -> WorldFiles:
    """Write the camera files (``camera.json``, the sim's own; perception's) and the template for
    ``world`` into ``run_dir``."""
    import cv2

    from services.capture import render
    from shared.camera import CameraModel, sim_camera

    camera = sim_camera()
    camera.save(run_dir / "camera.json")  # the exact one: capture's, and perception's without sensor errors
    template_path = run_dir / "template.png"
    if world.name == "ideal":
        template = render.fronto_parallel_template(start_distance_m)
        cv2.imwrite(str(template_path), template.image)
        return WorldFiles(run_dir / "camera.json", template_path, template.size_m[0], world.summary())
    frame, box, width_m = enrolment_frame(world, start_distance_m, seed)
    frame_path = run_dir / "enrol_frame.png"
    cv2.imwrite(str(frame_path), frame)
    perception_camera = run_dir / "camera.json"
    if world.sensor_errors:
        width_m *= 1.0 + PRINT_WIDTH_ERROR
        K = camera.K.copy()
        K[0, 0] *= 1.0 + INTRINSICS_ERROR
        K[1, 1] *= 1.0 + INTRINSICS_ERROR
        perception_camera = run_dir / "camera_calibrated.json"
        CameraModel(camera.width, camera.height, K, camera.dist).save(perception_camera)
    # as a user enrols: the width the picture shows at the distance they measured, through their
    # calibration (follow enrol --width-from-distance; the tape's width is recorded beside it)
    distance_m = start_distance_m * (1.0 + ENROL_DISTANCE_ERROR) if world.sensor_errors else start_distance_m
    command = module_command("follow", "enrol", "--image", str(frame_path), "--box", *map(str, box),
                             "--width-m", f"{width_m:.4f}", "--distance-m", f"{distance_m:.4f}", "--width-from-distance",
                             "--camera", str(perception_camera), "--matcher", matcher, "--out", str(template_path), "--json")
    done = subprocess.run(command, capture_output=True, text=True, env=child_env())
    if done.returncode != 0:
        reason = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise EnrolError(f"follow enrol refused the rendered enrolment frame: {reason}")
    enrolled = json.loads(done.stdout.strip().splitlines()[-1])
    return WorldFiles(perception_camera, template_path, float(enrolled["width_m"]), world.summary())
