"""The world-anchored background (services/capture/render/background.py)."""
import numpy as np

from shared.camera import sim_camera
from shared.geometry import camera_pose

CAM = sim_camera()


def test_background_is_textured_and_anchored_to_the_world(renderer):
    bg = renderer.background
    a = bg.view(camera_pose(0, 0, 0.0, 0, 0), CAM.K, (CAM.width, CAM.height))
    b = bg.view(camera_pose(0, 0, 0.1, 0, 0), CAM.K, (CAM.width, CAM.height))
    assert a.std() > 20
    # Yawing left by 0.1 rad moves the wall right by fx * 0.1 pixels.
    shift = int(round(CAM.fx * 0.1))
    wall = slice(0, 200)
    np.testing.assert_array_equal(b[wall, shift:], a[wall, :-shift])
    # Driving forward by one floor texel period changes nothing (seamless tiling), half a tile does.
    period = bg.period_m
    c = bg.view(camera_pose(period, 0, 0.0, 0, 0), CAM.K, (CAM.width, CAM.height))
    d = bg.view(camera_pose(bg.period_m / 8, 0, 0.0, 0, 0), CAM.K, (CAM.width, CAM.height))
    floor = slice(300, 480)
    assert np.abs(c[floor].astype(int) - a[floor].astype(int)).max() <= 1
    assert np.abs(d[floor].astype(int) - a[floor].astype(int)).mean() > 5
