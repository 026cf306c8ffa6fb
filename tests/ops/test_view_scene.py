"""follow/view_scene.py on hand-made messages: frames, paths, series, the snapshot."""
import math
from collections import deque

import numpy as np
import pytest

from follow.view_scene import PATH_STEP_M, SAMPLE_PERIOD_S, Series, ViewScene, extend_path, person_in_odom
from shared.messages import Frame, Odometry, PoseMeasurement, SimTruth, TrackerState, VelocityCommand, header


def _hdr(seq: int, t: float):
    h = header(seq, t)
    h.stamp = t
    return h


def test_person_in_odom_rotates_the_tracker_frame():
    # tz forward, tx right: at the origin facing +x, (tx 0.5, tz 2) is at x 2, y -0.5
    assert person_in_odom(0, 0, 0, 0.5, 2.0) == pytest.approx((2.0, -0.5))
    # facing +y (90 deg left): forward is +y, right is +x
    assert person_in_odom(1, 1, math.pi / 2, 0.5, 2.0) == pytest.approx((1.5, 3.0))
    # the pan axis 0.2 m ahead of the base centre adds to forward
    assert person_in_odom(0, 0, 0, 0.0, 2.0, pan_forward_m=0.2) == pytest.approx((2.2, 0.0))


def test_extend_path_keeps_steps_and_refuses_non_finite():
    path = deque(maxlen=10)
    extend_path(path, (0.0, 0.0))
    extend_path(path, (PATH_STEP_M / 2, 0.0))  # too close: dropped
    extend_path(path, (PATH_STEP_M * 1.5, 0.0))
    extend_path(path, (float("nan"), 0.0))
    assert list(path) == [[0.0, 0.0], [PATH_STEP_M * 1.5, 0.0]]


def test_series_decimates_and_drops_non_finite():
    s = Series(maxlen=5)
    for i in range(20):
        s.add(100.0 + i * SAMPLE_PERIOD_S / 2, float(i), t0=100.0)
    s.add(200.0, float("inf"), t0=100.0)
    assert s.values == [10.0, 12.0, 14.0, 16.0, 18.0]  # every other sample, the newest five
    assert s.points[0] == [pytest.approx(0.5), 10.0]  # time from t0


def test_snapshot_from_a_short_run():
    scene = ViewScene()
    t0 = 1000.0
    for i in range(30):
        t = t0 + 0.05 * i
        scene.on_message(Odometry(_hdr(i, t), x_m=0.05 * i, theta_rad=0.0))
        scene.on_message(TrackerState(_hdr(i, t), status="tracking", tx=0.0, tz=1.5, bearing_rad=0.0))
        scene.on_message(VelocityCommand(_hdr(i, t), v_m_s=0.4, omega_rad_s=-0.1))
        scene.on_message(SimTruth(_hdr(i, t), person_x_m=1.5 + 0.05 * i, robot_x_m=0.05 * i))
    frame = Frame.from_image(np.zeros((4, 6, 3), np.uint8), _hdr(7, t0))
    scene.on_message(frame)
    scene.on_message(PoseMeasurement(_hdr(8, t0), detected=True, tz=1.5, centroid=[3.0, 2.0],
                                     corners=[0, 0, 6, 0, 6, 4, 0, 4], frame_seq=7))
    snap = scene.snapshot()
    assert snap["frame"] == {"seq": 7, "width": 6, "height": 4} and scene.latest_frame is frame
    assert snap["detection"]["corners"] == [0, 0, 6, 0, 6, 4, 0, 4] and snap["detection"]["centroid"] == [3.0, 2.0]
    assert snap["tracker"]["status"] == "tracking" and snap["tracker"]["range_m"] == pytest.approx(1.5)
    assert snap["person_estimate"]["x_m"] == pytest.approx(0.05 * 29 + 1.5)
    assert snap["truth"]["person"]["x_m"] == pytest.approx(1.5 + 0.05 * 29) and snap["truth"]["people"] == []
    assert len(snap["paths"]["robot"]) == 30 and snap["paths"]["robot"][-1] == [pytest.approx(1.45), 0.0]
    ranges = snap["series"]["range_m"]
    assert 14 <= len(ranges) <= 16 and all(v == pytest.approx(1.5) for _, v in ranges)  # 10 Hz of 20 Hz
    assert snap["series"]["truth_range_m"][-1][1] == pytest.approx(1.5)
    assert snap["follower"] is None  # no controller/state messages


def test_lost_tracker_has_no_estimate_and_adds_no_range():
    scene = ViewScene()
    scene.on_message(Odometry(_hdr(0, 5.0)))
    scene.on_message(TrackerState(_hdr(0, 5.0), status="lost", tx=3.0, tz=9.0))
    snap = scene.snapshot()
    assert snap["person_estimate"] is None and snap["series"]["range_m"] == [] and snap["paths"]["person"] == []


def test_follower_state_and_sonar_echoes_in_odom():
    from shared.messages import FollowerState, Sonar

    scene = ViewScene()
    scene.on_message(Odometry(_hdr(0, 5.0), x_m=1.0, y_m=2.0, theta_rad=math.pi / 2))
    scene.on_message(FollowerState(_hdr(0, 5.0), state="searching", since=4.0, bearing_rad=0.5))
    # one transducer 0.1 m ahead looking forward with an echo at 1 m, one without an echo
    scene.on_message(Sonar(_hdr(0, 5.0), max_range_m=5.0, ranges_m=[1.0, 5.0], ages_s=[0.0, 0.0], x_m=[0.1, 0.0],
                           y_m=[0.0, 0.0], heading_rad=[0.0, math.pi]))
    snap = scene.snapshot()
    assert snap["follower"] == {"state": "searching", "since": 4.0, "bearing_rad": 0.5}
    assert snap["sonar"]["nearest_m"] == 1.0
    # facing +y: 1.1 m forward of (1, 2) is (1, 3.1)
    assert snap["sonar"]["echoes"] == [[pytest.approx(1.0), pytest.approx(3.1)]]
