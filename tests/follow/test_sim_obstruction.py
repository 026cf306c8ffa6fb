"""follow/sim_obstruction.py on hand-made runs: who stands in the robot's path, and the following error away from them."""
import math

import numpy as np
import pytest

from follow.sim_obstruction import AHEAD_M, CATCH_UP_S, HALF_WIDTH_M, obstructed, obstruction_summary


def test_only_a_body_ahead_within_the_corridor_obstructs():
    people = [[(1.0, 0.0, 0.0)],  # 1 m straight ahead
              [(1.0, HALF_WIDTH_M + 0.05, 0.0)],  # just beside the corridor
              [(-1.0, 0.0, 0.0)],  # behind
              [(AHEAD_M + 0.1, 0.0, 0.0)],  # too far ahead
              [],  # nobody
              [(0.0, 1.0, 0.0)]]  # robot turned left (theta = 90 deg): 1 m ahead of it
    flags = obstructed([0.0] * 6, [0.0] * 6, [0.0] * 5 + [math.pi / 2], people)
    assert flags.tolist() == [True, False, False, False, False, True]


def test_the_unobstructed_error_leaves_out_the_obstruction_and_its_catch_up_time():
    t = np.arange(0.0, 20.0, 0.5)
    blocked = (t >= 5.0) & (t < 7.0)  # 2 s with someone 1 m ahead
    people = [[(1.0, 0.0, 0.0)] if b else [(1.0, 5.0, 0.0)] for b in blocked]
    err = np.where((t >= 5.0) & (t < 7.0 + CATCH_UP_S), 1.0, 0.1)  # behind by 1 m then, 0.1 m otherwise
    out = obstruction_summary(t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t), people, err, 0.0, 19.5)
    assert out["obstructed_s"] == pytest.approx(2.0)
    assert out["following_error_unobstructed_rms_m"] == pytest.approx(0.1)
    # the run's own window: an obstruction outside it does not count
    late = obstruction_summary(t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t), people, err, 12.0, 19.5)
    assert late["obstructed_s"] == 0.0 and late["following_error_unobstructed_rms_m"] == pytest.approx(0.1)


def test_a_run_obstructed_throughout_has_no_unobstructed_error():
    t = np.arange(0.0, 5.0, 0.5)
    people = [[(0.5, 0.0, 0.0)]] * len(t)
    out = obstruction_summary(t, np.zeros_like(t), np.zeros_like(t), np.zeros_like(t), people, np.ones_like(t), 0.0, 4.5)
    assert out["obstructed_s"] == pytest.approx(4.5) and out["following_error_unobstructed_rms_m"] is None
