"""The camera model's size rules (issue 18 item 2): scaled only when the aspect ratio matches."""
import pytest

from shared.camera import CameraFileError, sim_camera


def test_a_calibration_at_the_frames_size_is_used_as_is():
    camera = sim_camera()
    assert camera.for_size(640, 480) is camera


def test_another_resolution_of_the_same_aspect_scales_the_intrinsics():
    scaled = sim_camera().for_size(1280, 960)
    assert (scaled.width, scaled.height) == (1280, 960)
    assert scaled.fx == pytest.approx(2 * sim_camera().fx) and scaled.cy == pytest.approx(2 * sim_camera().cy)


def test_another_aspect_ratio_is_an_error_naming_both_sizes():
    with pytest.raises(CameraFileError, match="640x480.*1280x720"):
        sim_camera().for_size(1280, 720)
