"""The plausibility checks of services/perception/plausibility.py on hand-made quads, and the
pipeline refusing an implausible homography as "not detected"."""
import numpy as np
import pytest

from services.perception.plausibility import implausible, inlier_floor, quad_area, quad_aspect

QUAD = np.array([[100.0, 100.0], [300.0, 100.0], [300.0, 400.0], [100.0, 400.0]])
IMAGE = (640, 480)


def test_quad_measures():
    assert quad_area(QUAD) == 200 * 300
    assert quad_aspect(QUAD) == pytest.approx(200 / 300)


def test_a_quad_inside_or_partly_out_of_view_is_plausible():
    assert implausible(QUAD, IMAGE) is None
    assert implausible(QUAD + [450.0, 0.0], IMAGE) is None  # right half out of the frame, within the margin


@pytest.mark.parametrize("quad", [QUAD + [1100.0, 0.0], QUAD * [1.0, 5.0], QUAD - [600.0, 0.0]])
def test_corners_far_outside_the_image_are_refused(quad):
    assert "beyond the image" in implausible(quad, IMAGE)


def test_jumps_from_the_last_frame_are_refused_and_small_changes_are_not():
    centre = QUAD.mean(axis=0)
    grown = centre + (QUAD - centre) * 1.3  # area x1.69: within x2
    assert implausible(grown, IMAGE, previous=QUAD) is None
    doubled = centre + (QUAD - centre) * 1.5  # area x2.25
    assert "area jumped" in implausible(doubled, IMAGE, previous=QUAD)
    assert "area jumped" in implausible(QUAD, IMAGE, previous=doubled)
    squashed = centre + (QUAD - centre) * [1.0, 0.6]  # aspect x1.67, area x0.6
    assert "aspect ratio jumped" in implausible(squashed, IMAGE, previous=QUAD)


def test_the_inlier_floor_follows_the_template_feature_count():
    assert inlier_floor(400, 10, 0.01) == 10
    assert inlier_floor(3100, 10, 0.01) == 31
    assert inlier_floor(0, 10, 0.01) == 10


def test_the_pipeline_refuses_a_sudden_jump_then_accepts_the_target_again(enrolment, camera, render):
    from services.perception.perception_config import PerceptionConfig
    from services.perception.pipeline import Perception, build_template

    perception = Perception(build_template("sift", *enrolment), camera, PerceptionConfig())
    near, _, _ = render(yaw_deg=0, tz=1.5)
    far, _, _ = render(yaw_deg=0, tz=3.0)  # a quarter of the area in one frame: not a person walking
    assert perception.process(near).detected
    d = perception.process(far)
    assert not d.detected and "area jumped" in d.reason
    assert perception.process(far).detected  # after a loss anything plausible is accepted
