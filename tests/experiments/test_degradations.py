"""experiments/degradations.py on synthetic clips where the right answer is known: the truth
moves exactly as the frames do, photometric changes move nothing, every degradation is
deterministic and leaves frame 1 (the enrolment frame) alone."""
import functools
import math

import cv2
import numpy as np
import pytest

from experiments.degradations import (DEGRADATIONS, Clip, bursts, downscale, every_kth, jpeg, line_kernel, motion_blur,
                                      occlusion, photometric, turn_ramp, warp, zoom_ramp)

W, H, N = 320, 240, 10
QUAD = np.array([[100.0, 70.0], [220.0, 74.0], [216.0, 170.0], [104.0, 166.0]])


def dots_clip(n: int = N) -> Clip:
    """Frames with a bright Gaussian dot on each ground-truth corner (sub-pixel positions)."""
    clip = _dots(n)
    return Clip([f.copy() for f in clip.frames], clip.corners.copy(), clip.scored.copy())


@functools.lru_cache(maxsize=None)
def _dots(n: int) -> Clip:
    corners = np.array([QUAD + [3.0 * k, -1.5 * k] for k in range(n)])
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    frames = []
    for c in corners:
        img = sum(np.exp(-((xs - x) ** 2 + (ys - y) ** 2) / (2 * 2.0 ** 2)) for x, y in c)
        frames.append(np.repeat((30 + 200 * img).clip(0, 255).astype(np.uint8)[..., None], 3, axis=2))
    scored = np.array([k > 0 and k % 2 == 1 for k in range(n)])
    return Clip(frames, corners, scored)


def dot_centroid(frame: np.ndarray, near: np.ndarray, radius: int = 9) -> np.ndarray:
    """Intensity-weighted centroid (above the background) of the dot near ``near``."""
    gray = frame[..., 0].astype(np.float64)
    x0, y0 = int(round(near[0])) - radius, int(round(near[1])) - radius
    patch = np.clip(gray[y0:y0 + 2 * radius + 1, x0:x0 + 2 * radius + 1] - np.median(gray), 0, None)
    ys, xs = np.mgrid[0:patch.shape[0], 0:patch.shape[1]]
    return np.array([(xs * patch).sum() / patch.sum() + x0, (ys * patch).sum() / patch.sum() + y0])


def assert_dots_on_truth(clip: Clip, tolerance_px: float) -> None:
    for frame, corners in zip(clip.frames, clip.corners):
        for corner in corners:
            assert np.linalg.norm(dot_centroid(frame, corner) - corner) < tolerance_px, (corner, dot_centroid(frame, corner))


def test_the_stand_in_clip_has_its_dots_on_the_truth():
    assert_dots_on_truth(dots_clip(), 0.05)


def test_a_line_kernel_is_normalised_centred_and_as_long_as_asked():
    for length, angle in ((9, 0.0), (17, math.pi / 2), (25, 0.7)):
        k = line_kernel(length, angle)
        assert k.shape[0] % 2 == 1 and k.sum() == pytest.approx(1.0)
        ys, xs = np.mgrid[0:k.shape[0], 0:k.shape[1]]
        c = k.shape[0] // 2
        assert (xs * k).sum() == pytest.approx(c, abs=0.05) and (ys * k).sum() == pytest.approx(c, abs=0.05)
        # The spread along the line is that of a uniform segment of the length: length / sqrt(12).
        along = (xs - c) * math.cos(angle) + (ys - c) * math.sin(angle)
        assert math.sqrt((along ** 2 * k).sum()) == pytest.approx(length / math.sqrt(12), rel=0.15)


@pytest.mark.parametrize("degrade,tolerance", [
    (lambda c: motion_blur(c, 9, seed=1), 0.3),
    (lambda c: downscale(c, 1 / 2), 0.1),
    (lambda c: downscale(c, 1 / 3), 0.15),
    (lambda c: zoom_ramp(c, 0.5), 0.2),  # the dots shrink to a few pixels: 8-bit rounding
    (lambda c: zoom_ramp(c, 1.5), 0.2),  # the dots grow; the window clips them a little
    (lambda c: turn_ramp(c, 30.0), 0.15),
    (lambda c: warp(c, [np.array([[1.1, 0.05, -12.3], [-0.02, 0.95, 7.7], [1e-4, -5e-5, 1.0]])] * N), 0.15),
])
def test_geometric_degradations_move_the_truth_with_the_frames(degrade, tolerance):
    clip = degrade(dots_clip())
    assert len(clip.frames) == N and clip.scored.tolist() == dots_clip().scored.tolist()
    assert_dots_on_truth(clip, tolerance)


def test_a_downscale_by_three_maps_a_box_edge_to_the_pixel_convention():
    """A white box over pixels 30..59 x 21..50 of a 120x90 frame: its edges are at 29.5 / 59.5
    (pixel centres on integers); a third of the size puts them at 9.5 / 19.5 (pixels 10..19)."""
    frame = np.zeros((90, 120, 3), np.uint8)
    frame[21:51, 30:60] = 255
    box = np.array([[29.5, 20.5], [59.5, 20.5], [59.5, 50.5], [29.5, 50.5]])
    small = downscale(Clip([frame, frame], np.array([box, box]), np.array([False, True])), 1 / 3)
    assert small.frames[1].shape == (30, 40, 3)
    white = np.argwhere(small.frames[1][..., 0] == 255)
    assert white[:, 1].min() == 10 and white[:, 1].max() == 19 and white[:, 0].min() == 7 and white[:, 0].max() == 16
    np.testing.assert_allclose(small.corners[1], [[9.5, 6.5], [19.5, 6.5], [19.5, 16.5], [9.5, 16.5]])


def test_a_turn_foreshortens_the_target_and_keeps_it_in_view():
    clip = turn_ramp(dots_clip(), 45.0)
    last = clip.corners[-1]
    left, right = np.linalg.norm(last[3] - last[0]), np.linalg.norm(last[2] - last[1])
    assert abs(left / right - 1.0) > 0.1  # one side nearer the camera than the other
    assert np.all(last >= 0) and np.all(last < [W, H])


@pytest.mark.parametrize("name", list(DEGRADATIONS))
def test_every_degradation_is_deterministic_and_leaves_the_enrolment_frame(name):
    first, second = DEGRADATIONS[name](dots_clip()), DEGRADATIONS[name](dots_clip())
    assert all(np.array_equal(a, b) for a, b in zip(first.frames, second.frames))
    np.testing.assert_array_equal(first.corners, second.corners)
    original = dots_clip()
    if first.frames[0].shape == original.frames[0].shape:
        assert np.array_equal(first.frames[0], original.frames[0])
    assert first.scored[0] == original.scored[0]


def test_photometric_changes_keep_the_truth_and_ramp_to_the_last_value():
    clip = dots_clip()
    dim = photometric(clip, gain=(1.0, 0.25))
    np.testing.assert_array_equal(dim.corners, clip.corners)
    assert np.array_equal(dim.frames[0], clip.frames[0])
    expected = np.clip(np.rint(0.25 * clip.frames[-1].astype(np.float64) * (1 - 1e-9)), 0, 255)
    assert np.abs(dim.frames[-1].astype(int) - expected).max() <= 1
    gamma = photometric(clip, gamma=(1.0, 2.0))
    v = clip.frames[-1][120, 160, 0]
    assert abs(int(gamma.frames[-1][120, 160, 0]) - 255 * (v / 255) ** 2) <= 1
    assert_dots_on_truth(photometric(clip, gain=(1.0, 0.5), offset=(0, 20)), 0.05)


def test_jpeg_recompression_changes_the_pixels_not_the_truth():
    clip = dots_clip()
    coarse = jpeg(clip, 10)
    assert coarse.frames[3].shape == clip.frames[3].shape and not np.array_equal(coarse.frames[3], clip.frames[3])
    np.testing.assert_array_equal(coarse.corners, clip.corners)
    assert_dots_on_truth(coarse, 1.0)  # blocking moves the blobs' centroids, a little


def test_occlusion_covers_the_asked_share_of_the_target_during_its_stretches():
    clip = dots_clip(20)
    hidden = occlusion(clip, 0.5, stretches=((0.25, 0.5),), seed=3)
    np.testing.assert_array_equal(hidden.corners, clip.corners)
    changed = [k for k in range(20) if not np.array_equal(hidden.frames[k], clip.frames[k])]
    assert changed == list(range(5, 10))
    for k in changed:
        x0, y0 = np.floor(clip.corners[k].min(axis=0)).astype(int)
        x1, y1 = np.ceil(clip.corners[k].max(axis=0)).astype(int)
        diff = np.any(hidden.frames[k] != clip.frames[k], axis=2)
        covered = diff[y0:y1, x0:x1].mean()
        assert 0.4 < covered < 0.55, covered  # about half the box (texture equal to the frame in a few pixels)
        assert not diff[:y0 - 1].any() and not diff[y1 + 1:].any()
    # It sweeps: the box starts at the target's left edge and ends at its right one.
    first = np.argwhere(np.any(hidden.frames[5] != clip.frames[5], axis=2))[:, 1]
    last = np.argwhere(np.any(hidden.frames[9] != clip.frames[9], axis=2))[:, 1]
    assert abs(first.min() - clip.corners[5][:, 0].min()) <= 1 and abs(last.max() - clip.corners[9][:, 0].max()) <= 1


def test_dropped_frames_keep_frame_one_and_carry_truth_and_scores_with_them():
    clip = dots_clip(20)
    fourth = every_kth(clip, 4)
    kept = [0, 3, 7, 11, 15, 19]  # frame numbers 1, 4, 8, 12, 16, 20
    assert len(fourth.frames) == len(kept)
    assert all(np.array_equal(a, clip.frames[k]) for a, k in zip(fourth.frames, kept))
    np.testing.assert_array_equal(fourth.corners, clip.corners[kept])
    assert fourth.scored.tolist() == clip.scored[kept].tolist()
    burst = bursts(clip, 2, 3)  # numbers 2, 3 kept, 4-6 lost, 7, 8 kept, 9-11 lost, ...
    assert [k + 1 for k in range(20) if any(f is clip.frames[k] for f in burst.frames)] == [1, 2, 3, 7, 8, 12, 13, 17, 18]
