"""KltTracker (matchers/klt.py): coverage on hand-made tracks, seeding on the template's box against the whole frame."""
import cv2
import numpy as np

from services.perception.homography import project
from services.perception.matchers.klt import KltTracker


def test_coverage_counts_the_occupied_cells_of_a_4x4_grid():
    tracker = KltTracker()
    assert tracker.coverage((100, 80)) == 0.0  # no tracks
    # cells (col, row) of 25 x 20 px: (0, 0) twice, (3, 0), (1, 2); one point beyond the corner clips into (3, 3)
    tracker.template_pts = np.array([[1.0, 1.0], [24.0, 19.0], [99.0, 0.0], [30.0, 45.0], [130.0, 95.0]])
    assert tracker.coverage((100, 80)) == 4 / 16
    tracker.template_pts = np.array([[12.5 + 25 * i, 10.0 + 20 * j] for i in range(4) for j in range(4)])
    assert tracker.coverage((100, 80)) == 1.0
    # the same cell twice in transposed order is still one cell: (1, 2) and (2, 1) are two
    tracker.template_pts = np.array([[30.0, 45.0], [55.0, 25.0]])
    assert tracker.coverage((100, 80)) == 2 / 16


class _Box:
    """What KltTracker.seed reads of a template: its size and corners."""

    size = (120, 160)
    corners = np.array([[0.0, 0.0], [120.0, 0.0], [120.0, 160.0], [0.0, 160.0]])


def _seed_on_whole_frame(image, H, max_tracks):
    """The reference: the corner detector over the whole frame, masked to the eroded template."""
    mask = np.zeros(image.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, np.rint(project(H, _Box.corners)).astype(np.int32), 255)
    pts = cv2.goodFeaturesToTrack(image, maxCorners=max_tracks, qualityLevel=0.01, minDistance=6,
                                  mask=cv2.erode(mask, np.ones((7, 7), np.uint8)))
    if pts is None:
        return np.zeros((0, 2), np.float32)
    pts = pts.reshape(-1, 2)
    tpl = project(np.linalg.inv(H), pts)
    w, h = _Box.size
    return pts[(tpl[:, 0] >= 0) & (tpl[:, 0] < w) & (tpl[:, 1] >= 0) & (tpl[:, 1] < h)]


def test_seed_on_the_template_box_finds_the_whole_frames_corners_in_order(render):
    rng = np.random.default_rng(0)
    seeded = 0
    for yaw, tz in ((0.0, 1.5), (30.0, 2.0), (-40.0, 1.2)):
        image = cv2.cvtColor(render(yaw, tz)[0], cv2.COLOR_BGR2GRAY)
        for _ in range(12):  # targets of 0.05-3x the box, sheared, in and partly out of the frame
            s = rng.uniform(0.05, 3.0)
            H = np.array([[s, rng.uniform(-0.3, 0.3) * s, rng.uniform(-200, 640)],
                          [rng.uniform(-0.3, 0.3) * s, s, rng.uniform(-200, 480)],
                          [rng.uniform(-1e-3, 1e-3), rng.uniform(-1e-3, 1e-3), 1.0]])
            tracker = KltTracker()
            count = tracker.seed(_Box, image, H)
            reference = _seed_on_whole_frame(image, H, tracker.max_tracks)
            assert count == len(reference)
            np.testing.assert_array_equal(tracker.points.reshape(-1, 2), reference)
            seeded += count > 0
    assert seeded >= 10
