"""The world side of `follow sim`'s run files (follow/sim_world.py): enrolment from a rendered frame, the miscalibration."""
import json
import math

import pytest

from follow.sim_world import (ENROL_BOX_INSET_PX, ENROL_DISTANCE_ERROR, INTRINSICS_ERROR, PRINT_WIDTH_ERROR,
                              enrolment_frame, world_files)
from services.capture.render.cloth import Cloth
from shared.camera import CameraModel, sim_camera
from shared.world import world_preset


def test_the_enrolment_box_lies_inside_the_rendered_print_and_spans_its_chord():
    frame, (x, y, w, h), width_m = enrolment_frame(world_preset("realistic"), 1.5, 0)
    assert frame.shape == (480, 640, 3)
    cloth = Cloth()
    chord, sag = cloth.chord_m(0.40), cloth.radius_m * (1 - math.cos(0.20 / cloth.radius_m))
    print_px = sim_camera().fx * chord / (1.5 + sag)  # the print's edges curve away, 7.6 cm farther
    assert abs(w - (print_px - 2 * ENROL_BOX_INSET_PX)) < 3 and 0 < x and x + w < 640 and 0 < y and y + h < 480
    assert width_m == pytest.approx(chord * w / print_px, rel=0.02)


def test_the_realistic_world_enrols_with_follow_enrol_and_miscalibrates_perception(tmp_path):
    files = world_files(world_preset("realistic"), tmp_path, 1.5, 0, "sift")
    sidecar = json.loads((tmp_path / "template.json").read_text())  # written by `follow enrol` itself
    assert sidecar["source"].endswith("enrol_frame.png") and sidecar["features"] >= 30
    _, box, true_width = enrolment_frame(world_preset("realistic"), 1.5, 0)
    calibrated = CameraModel.load(files.perception_camera)
    assert calibrated.fx == pytest.approx(sim_camera().fx * (1 + INTRINSICS_ERROR))
    # the width the picture shows at the distance the user measured (2 % long), through their
    # calibration (fx 2 % long): follow enrol --width-from-distance; the tape's 3 % recorded beside
    distance = 1.5 * (1 + ENROL_DISTANCE_ERROR)
    assert files.template_width_m == pytest.approx(distance * box[2] / calibrated.fx, rel=1e-3)
    assert sidecar["width_tape_m"] == pytest.approx(true_width * (1 + PRINT_WIDTH_ERROR), rel=1e-3)
    assert sidecar["width_from_distance"] is True
    assert files.table == world_preset("realistic").summary()


def test_the_ideal_world_keeps_the_ideal_template_and_the_exact_camera(tmp_path):
    files = world_files(world_preset("ideal"), tmp_path, 1.5, 0, "sift")
    assert files.template_width_m == pytest.approx(0.40) and files.perception_camera.name == "camera.json"
    assert files.table["name"] == "ideal"
