"""The target's shirt as cloth (services/capture/render/cloth.py) and how the renderer draws it."""
import math

import numpy as np
import pytest

from services.capture.render.cloth import Cloth
from shared.geometry import TORSO_SIZE_M


def test_the_back_is_a_0_25_m_cylinder_with_its_centre_where_the_plane_model_puts_it():
    cols, xz = Cloth(fold_m=0.0).edges(TORSO_SIZE_M, 0.0, 480)
    assert cols[0] == 0 and cols[-1] == 480 and len(cols) == 13
    np.testing.assert_allclose(np.hypot(xz[:, 0], xz[:, 1] - 0.25), 0.25, atol=1e-12)  # on the cylinder
    assert xz[len(xz) // 2].tolist() == pytest.approx([0.0, 0.0])  # the centre on the plane's
    assert xz[0, 1] > 0.07 and xz[-1, 1] > 0.07  # the edges curve away from a camera behind
    assert Cloth().chord_m(0.40) == pytest.approx(2 * 0.25 * math.sin(0.8))


def test_the_folds_move_by_more_than_a_centimetre():
    cloth = Cloth()
    flat = Cloth(fold_m=0.0).edges(TORSO_SIZE_M, 0.0, 480)[1]
    offsets = [np.linalg.norm(cloth.edges(TORSO_SIZE_M, t, 480)[1] - flat, axis=1) for t in np.linspace(0, 2, 9)]
    assert max(o.max() for o in offsets) >= 0.01
    assert np.ptp([o[3] for o in offsets]) >= 0.01  # one point of the surface moves in and out over time


def test_the_curved_print_is_drawn_narrower_and_without_seams(white_renderer):
    R, t = np.eye(3), np.array([0.0, 0.0, 1.5])
    flat, info = white_renderer.render(R, t, distort=False, background=False)
    curved, _ = white_renderer.render(R, t, distort=False, background=False, cloth=Cloth(fold_m=0.0))
    lit = lambda f: f[..., 1] > 192  # noqa: E731
    widths = lit(curved).sum(axis=1)
    assert 0.85 < widths.max() / lit(flat).sum(axis=1).max() < 0.93  # the chord: 0.359 of 0.40 m
    y = int(info.corners_px[:, 1].mean())
    row = curved[y, :, 1]
    inside = row[lit(curved)[y]]
    assert inside.min() > 240  # no seam lets the grey through between the strips
