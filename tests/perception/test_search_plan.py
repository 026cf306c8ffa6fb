"""The search plan after a loss (services/perception/search.py), on hand-made boxes."""
import numpy as np
import pytest

from services.perception.search import detail_scale, grow_box, search_region, tile

W, H, TEMPLATE = 640, 480, (113, 167)
LIMITS = dict(roi_max_pixels=240 * 180, search_max_pixels=320 * 240, lost_grow=2.0)


def quad(x, y, w, h):
    return np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]], dtype=float)


def plan(attempts, lost_quad, acquire=False):
    return [search_region(a, W, H, TEMPLATE, None, None, lost_quad, acquire=acquire, **LIMITS) for a in attempts]


def test_grow_box():
    assert grow_box((100, 100, 60, 30), 2 / 3, 640, 480) == (80, 90, 100, 50)
    assert grow_box((0, 0, 600, 470), 2 / 3, 640, 480) == (0, 0, 640, 480)


def test_tracking_searches_the_window_at_the_templates_detail():
    box = (200, 100, 150, 200)
    region = search_region(5, W, H, TEMPLATE, box, quad(230, 140, 90, 120), None, acquire=False, **LIMITS)
    assert region.kind == "roi" and region.box == box
    assert region.scale == pytest.approx(min(1.0, (240 * 180 / (150 * 200)) ** 0.5))  # 90x120 is smaller than the template


def test_a_target_larger_than_the_template_is_shrunk_to_its_size():
    assert detail_scale(300 * 400, 226 * 334, 113 * 167, 10 ** 9) == pytest.approx(0.5, rel=1e-3)
    assert detail_scale(100, 10, 113 * 167, 10 ** 9) == 1.0  # never enlarged


def test_acquisition_is_the_whole_frame_at_full_resolution():
    region = search_region(0, W, H, TEMPLATE, None, None, None, acquire=True, **LIMITS)
    assert region.kind == "full" and region.box == (0, 0, W, H) and region.scale == 1.0


def test_after_a_loss_window_centre_window_then_coarse_or_tile_in_turn():
    last = quad(300, 150, 100, 150)
    regions = plan(range(32), last)
    assert [r.kind for r in regions[:8]] == ["window", "centre", "window", "coarse", "window", "centre", "window", "tile"]
    # the centre: the middle third of the frame at full resolution (the PTU aims at the
    # prediction), at least the template's size
    assert regions[1].box == (213, 156, 213, 167) and regions[1].scale == 1.0
    # the window is the last box grown by lost_grow (half on each side), at its detail
    assert regions[0].box == grow_box((300, 150, 100, 150), 2.0, W, H) == (200, 0, 300, 450)
    assert regions[0].target_area == pytest.approx(100 * 150)
    # the coarse frame holds at most search_max_pixels
    coarse = regions[3]
    assert coarse.box == (0, 0, W, H) and (W * coarse.scale) * (H * coarse.scale) <= 320 * 240 + 1
    # four full-resolution quarters in 32 searches: every part of the frame
    tiles = [r.box for r in regions if r.kind == "tile"]
    assert len(tiles) == 4 and len(set(tiles)) == 4 and all(r.scale == 1.0 for r in regions if r.kind == "tile")
    covered = np.zeros((H, W), bool)
    for x, y, w, h in tiles:
        covered[y:y + h, x:x + w] = True
    assert covered.all()


def test_quarters_overlap_by_the_template_so_a_template_sized_target_lies_whole_in_one():
    tiles = [tile(k, W, H, TEMPLATE) for k in range(4)]
    rng = np.random.default_rng(0)
    for _ in range(200):
        x, y = rng.uniform(0, W - TEMPLATE[0]), rng.uniform(0, H - TEMPLATE[1])
        assert any(tx <= x and ty <= y and x + TEMPLATE[0] <= tx + tw and y + TEMPLATE[1] <= ty + th for tx, ty, tw, th in tiles)


def test_never_seen_alternates_coarse_and_quarters():
    kinds = [r.kind for r in plan(range(1, 9), None)]
    assert kinds == ["tile", "coarse"] * 4
    assert len({r.box for r in plan(range(1, 9), None) if r.kind == "tile"}) == 4


def test_a_window_too_small_to_search_falls_back_to_the_frame():
    region = plan([0], quad(635, 475, 3, 3))[0]
    assert region.kind in ("coarse", "tile")


def test_every_search_after_a_loss_costs_about_a_window():
    """The pixels searched per frame after a loss stay within a few windows' worth, where the
    thesis's whole frame is 7 of them."""
    regions = plan(range(32), quad(300, 150, 100, 150))
    pixels = [(r.box[2] * r.scale) * (r.box[3] * r.scale) for r in regions]
    assert max(pixels) <= 0.45 * W * H
    assert np.mean(pixels) <= 0.25 * W * H


def test_a_target_too_small_for_the_coarse_frame_is_searched_in_the_quarters_instead():
    # last seen at 0.35 of the template's size: at the coarse frame's half size it would be 0.17
    small = quad(300, 200, 0.35 * TEMPLATE[0], 0.35 * TEMPLATE[1])
    regions = plan(range(16), small)
    assert [r.kind for r in regions] == ["window", "centre", "window", "tile"] * 4
    assert len({r.box for r in regions if r.kind == "tile"}) == 4  # all four quarters, each once
    # at 0.7 of the template's size (0.35 in the coarse frame) the coarse frame still finds it
    assert "coarse" in [r.kind for r in plan(range(8), quad(300, 200, 0.7 * TEMPLATE[0], 0.7 * TEMPLATE[1]))]
