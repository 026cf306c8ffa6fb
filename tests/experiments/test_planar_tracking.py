"""The POT scoring of experiments/planar_tracking.py on hand-made cases, and its dataset reader."""
import math

import numpy as np
import pytest

from experiments.planar_tracking import DatasetError, alignment_error, load_sequence, markdown, median_error, precision

SQUARE = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])


def test_alignment_error_is_the_rms_of_the_four_corner_distances():
    assert alignment_error(SQUARE, SQUARE) == 0.0
    assert alignment_error(SQUARE + [3.0, 4.0], SQUARE) == pytest.approx(5.0)  # every corner 5 px off
    one_off = SQUARE.copy()
    one_off[2] += [0.0, 8.0]  # one corner 8 px off, three exact: sqrt(64 / 4) = 4, not the mean 2
    assert alignment_error(one_off, SQUARE) == pytest.approx(4.0)
    assert alignment_error(None, SQUARE) == math.inf
    assert alignment_error(SQUARE * np.nan, SQUARE) == math.inf


def test_precision_counts_failures_as_misses_and_includes_the_threshold():
    assert precision([1.0, 5.0, 5.01, math.inf]) == 0.5
    assert precision([]) == 0.0
    assert median_error([1.0, 2.0, math.inf]) == 2.0
    assert median_error([1.0, math.inf, math.inf]) == math.inf


def test_sequence_reader_keeps_only_clean_annotations(tmp_path):
    (tmp_path / "frames").mkdir()
    for k in range(1, 5):
        (tmp_path / "frames" / f"{k:08d}.jpg").write_bytes(b"")
    rows = ["1 1 9 1 9 9 1 9", "0 0 0 0 0 0 0 0", "2 2 8 2 8 8 2 8", "3 3 7 3 7 7 3 7", "4 4 6 4 6 6 4 6"]
    (tmp_path / "S_gt_points.txt").write_text("\n".join(rows) + "\n")
    (tmp_path / "S_flag.txt").write_text("0\n0\n0\n1\n0\n")
    seq = load_sequence(tmp_path)
    assert len(seq.frames) == 4 and seq.clean.tolist() == [True, False, True, False]
    assert np.isnan(seq.corners[1]).all() and seq.corners[2][0].tolist() == [2.0, 2.0]
    with pytest.raises(DatasetError):
        load_sequence(tmp_path / "frames")


def test_markdown_has_one_row_per_method():
    report = {"results": [{"method": m, "precision": 1.0, "scored": 3, "median_error_px": 1.5, "max_error_px": 2.0, "ms": 10.0,
                           "speed_vs_plain": 3.0} for m in ("sift", "plain_sift")]}
    table = markdown(report).splitlines()
    assert len(table) == 4 and table[2].startswith("| sift | 100 % (3 frames) | 1.50")
