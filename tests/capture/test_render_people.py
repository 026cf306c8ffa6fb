"""Other pedestrians as the sim camera draws them (services/capture/render/people.py) and their depth order."""
import math

import numpy as np

from services.capture.render.people import Body
from services.capture.render.renderer import Billboard
from services.capture.render.textures import PRINT_BANK_SIZE, load_texture, print_bank
from shared.geometry import camera_pose, plane_in_camera, torso_pose
from shared.world import BODY_HEIGHT_M


def test_the_bank_has_six_or_more_prints_none_the_targets():
    bank = print_bank()
    target = load_texture()
    assert len(bank) == PRINT_BANK_SIZE >= 6
    small = [np.asarray(p, float)[::10, ::10] for p in bank]
    ref = np.asarray(target[::2, ::2][:len(small[0]), :len(small[0][0])], float)
    for i, p in enumerate(small):
        assert p.std() > 20  # textured, something a matcher can find
        assert np.abs(p - ref[:p.shape[0], :p.shape[1]]).mean() > 20
        for q in small[i + 1:]:
            assert np.abs(p - q).mean() > 10  # all different


def test_a_body_shows_its_print_from_behind_and_a_plain_shirt_from_the_front():
    body = Body.make(print_bank()[0], seed=1)
    behind = body.billboard(bearing_to_camera=math.pi, yaw=0.0)  # walking away from the camera
    front = body.billboard(bearing_to_camera=0.0, yaw=0.0)
    rows = slice(int(0.25 / 1.75 * behind.shape[0]), int(0.45 / 1.75 * behind.shape[0]))  # chest height
    cols = slice(behind.shape[1] // 3, 2 * behind.shape[1] // 3)
    assert behind[rows, cols, :3].reshape(-1, 3).std(axis=0).max() > 30
    assert front[rows, cols, :3].reshape(-1, 3).std(axis=0).max() < 8  # shading only
    assert behind.shape[2] == 4 and behind[0, 0, 3] == 0 and behind[rows, cols, 3].min() == 255  # no shirt beside the head


def billboard(T, x, y, yaw=0.0):
    C = T[:3, 3]
    body = Body.make(print_bank()[1], seed=0)
    R, t = plane_in_camera(T, torso_pose(x, y, math.atan2(y - C[1], x - C[0]), BODY_HEIGHT_M / 2))
    return Billboard(R, t, body.billboard(math.atan2(C[1] - y, C[0] - x), yaw), body.size_m)


def test_people_are_painted_in_depth_order(white_renderer):
    T = camera_pose(0.0, 0.0, 0.0, 0.0, math.atan2(0.1, 2.0))
    R, t = plane_in_camera(T, torso_pose(2.0, 0.0, 0.0))
    alone, info = white_renderer.render(R, t, T, distort=False, background=False)
    behind, _ = white_renderer.render(R, t, T, distort=False, background=False, people=[billboard(T, 3.5, 0.0)])
    front, _ = white_renderer.render(R, t, T, distort=False, background=False, people=[billboard(T, 1.0, 0.0)])
    x0, y0 = info.corners_px.min(axis=0).astype(int) + 3
    x1, y1 = info.corners_px.max(axis=0).astype(int) - 3
    target = (slice(y0, y1), slice(x0, x1))
    assert np.array_equal(behind[target], alone[target])  # the farther person is behind the print
    assert (front[target][..., 1] > 240).mean() < 0.05  # the nearer one hides it
    # Listed order does not matter: the renderer sorts by distance.
    both, _ = white_renderer.render(R, t, T, distort=False, background=False, people=[billboard(T, 1.0, 0.0), billboard(T, 3.5, 0.0)])
    assert np.array_equal(both[target], front[target])
