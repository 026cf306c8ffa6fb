"""Enrolment and its refusals; synthetic views map back to template pixels."""
import math

import cv2
import numpy as np
import pytest

from services.perception.matchers import make_matcher
from services.perception.template import TemplateError, enrol, make_view, read_image


def test_bad_images_and_arguments_are_refused(tmp_path, enrolment):
    image, width = enrolment
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "junk.png").write_bytes(b"\x89PNG\r\n junk")
    for name in ("empty.png", "junk.png", "missing.png"):
        with pytest.raises(TemplateError):
            read_image(tmp_path / name)
    bad_inputs = [
        dict(image=np.zeros((0, 0, 3), np.uint8)),
        dict(image=np.full((100, 100), 128, np.uint8)),                      # no texture
        dict(image=np.full((100, 100), np.nan)),                             # non-finite pixels
        dict(image=np.zeros((8, 8, 3), np.uint8)),                           # too small
        dict(image=image, width_m=float("nan")),
        dict(image=image, width_m=-0.4),
        dict(image=image, box=(500, 500, 50, 50)),                           # outside the image
        dict(image=image, box="left half"),
        dict(image=image, warps="fisheye"),
    ]
    for kwargs in bad_inputs:
        with pytest.raises(TemplateError):
            enrol(**{"width_m": width, **kwargs})


def test_a_template_with_too_few_features_is_refused_at_the_documented_floor():
    from services.perception.perception_config import PerceptionConfig
    from services.perception.pipeline import Perception

    image = np.full((120, 160), 100, np.uint8)
    cv2.circle(image, (80, 60), 30, 200, -1)  # one smooth blob: a couple of features at most
    template = enrol(cv2.GaussianBlur(image, (0, 0), 4), width_m=0.3)
    for name in ("sift", "orb", "ferns"):
        count = make_matcher(name).prepare(template)  # counting never refuses: the floor is the caller's
        assert count < 12
        with pytest.raises(TemplateError, match=f"fewer than {PerceptionConfig().min_template_features}: too little texture"):
            Perception(template, None, PerceptionConfig(matcher=name))
        if count >= 4:  # the floor is the documented [perception] min_template_features, nothing hidden below it
            Perception(template, None, PerceptionConfig(matcher=name, min_template_features=max(4, count)))


def test_box_crop_and_metric_frame(enrolment):
    image, width = enrolment
    template = enrol(image, box=(10, 20, 100, 120), width_m=0.25)
    assert template.size == (100, 120)
    assert np.array_equal(template.color, image[20:140, 10:110])
    assert template.plane.scale_m_per_px == pytest.approx(0.0025)
    assert np.allclose(template.plane.to_plane([template.centre]), 0.0)


def test_views_map_points_back_to_the_template(enrolment):
    gray = cv2.cvtColor(enrolment[0], cv2.COLOR_BGR2GRAY)
    for tilt, phi in ((2.0, 0.0), (2.0, 90.0), (np.sqrt(2), 45.0), (4.0, 126.0)):
        view = make_view(gray, tilt, phi)
        pts = np.array([[20.0, 30.0], [100.0, 150.0], [70.0, 88.0]])
        moved = pts @ view.A[:, :2].T + view.A[:, 2]
        assert np.allclose(view.to_template(moved), pts)
        # a blob drawn at a template point shows up at its mapped place in the view
        canvas = np.zeros_like(gray)
        cv2.circle(canvas, (70, 88), 6, 255, -1)
        warped = make_view(canvas, tilt, phi).image.astype(float)
        ys, xs = np.nonzero(warped > 100)
        assert np.hypot(xs.mean() - moved[2, 0], ys.mean() - moved[2, 1]) < 0.6
    assert len(enrol(gray, width_m=0.4, warps="asift").views) == 28


def test_width_at_distance_is_the_pinhole_width_and_refuses_nonsense():
    from services.perception.template import TemplateError, width_at_distance

    assert width_at_distance(140.0, 1.5, 525.0) == pytest.approx(0.4)
    # a focal length 2 % long gives a template 2 % narrow, and ranges (fx W / w) unchanged
    fx, w_enrol, w_later = 525.0, 140.0, 70.0
    W = width_at_distance(w_enrol, 1.5, fx * 1.02)
    assert fx * 1.02 * W / w_later == pytest.approx(3.0)
    for bad in ((0.0, 1.5, 525.0), (140.0, -1.0, 525.0), (140.0, 1.5, math.nan)):
        with pytest.raises(TemplateError):
            width_at_distance(*bad)
