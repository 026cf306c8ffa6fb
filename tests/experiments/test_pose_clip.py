"""The pose-clip comparison's error measures on hand-made cases, and a short clip run."""
import math

import numpy as np
import pytest

from experiments.pose_clip import rotation_error_deg, run, summary
from services.perception.pose import matrix_from_euler


def test_rotation_error_is_the_angle_between_the_rotations():
    R = matrix_from_euler(0.1, -0.2, 0.3)
    assert rotation_error_deg(R, R) == pytest.approx(0.0, abs=1e-6)
    assert rotation_error_deg(matrix_from_euler(0, 0, math.radians(10)) @ R, R) == pytest.approx(10.0)


def test_summary_counts_misses_as_infinite():
    s = summary([0.001, math.inf, 0.003], [0.1, math.inf, 0.3])
    assert s["detected"] == 2 and s["position_median_m"] == 0.003 and s["position_max_m"] == math.inf


def test_a_short_clip_the_pipeline_is_not_worse_than_plain_ippe():
    report = run(frames=6)["methods"]
    ours, plain = report["pipeline"], report["plain_sift_ippe"]
    assert ours["detected"] == 6 and ours["position_max_m"] < 0.01 and ours["rotation_max_deg"] < 1.0
    assert ours["position_median_m"] <= plain["position_median_m"] * 1.05
