"""KltTracker.coverage on hand-made tracks (matchers/klt.py)."""
import numpy as np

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
