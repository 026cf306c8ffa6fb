"""The ideal enrolment view (services/capture/render/template.py)."""
import numpy as np
import pytest

from services.capture import render
from shared.camera import sim_camera
from shared.geometry import TORSO_SIZE_M

CAM = sim_camera()


@pytest.mark.parametrize("distance", [1.0, 1.5, 2.0, 3.0])
def test_fronto_parallel_template_has_the_pinhole_size(distance):
    template = render.fronto_parallel_template(distance)
    w, h = TORSO_SIZE_M
    assert abs(template.image.shape[1] - CAM.fx * w / distance) <= 1.0
    assert abs(template.image.shape[0] - CAM.fy * h / distance) <= 1.0
    assert template.camera.width == template.image.shape[1]
    # Its pixel-to-plane map puts the crop's outer pixel edges on (within a pixel of) the plane's edges.
    corner = template.plane_from_pixel @ np.array([-0.5, -0.5, 1.0])
    pixel_m = distance / CAM.fx
    assert abs(corner[0] + w / 2) <= pixel_m and abs(corner[1] + h / 2) <= pixel_m
    x, y, bw, bh = template.box
    np.testing.assert_array_equal(template.frame[y:y + bh, x:x + bw], template.image)
    assert template.image.std() > 30  # a photograph, not a flat colour
