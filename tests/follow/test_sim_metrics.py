"""The summary of a sim run (follow/sim_metrics.py), every function on hand-made cases: the
error statistics, the ground-truth geometry, the whole summary of a constructed recording, the
fault report's arithmetic on constructed timelines, the memory and latency-over-time summaries."""
import math

import numpy as np
import pytest

from follow import sim_metrics
from follow.sim_records import CommandSample, PoseSample, Recording, StateSample, TruthSample
from shared.geometry import CameraMount

MOUNT = CameraMount()
#: the camera's distance ahead of the robot's origin with the PTU centred and level
CAMERA_AHEAD_M = MOUNT.pan_forward_m + MOUNT.optical_forward_m


def test_wrap_maps_onto_minus_pi_to_pi():
    assert sim_metrics.wrap(1.5 * math.pi) == pytest.approx(-0.5 * math.pi)
    assert sim_metrics.wrap(math.pi) == pytest.approx(-math.pi)  # the half-open interval [-pi, pi)
    np.testing.assert_allclose(sim_metrics.wrap([0.0, 2 * math.pi + 0.1, -3 * math.pi]), [0.0, 0.1, -math.pi], atol=1e-12)


def test_rms_skips_non_finite_values_and_is_none_when_nothing_is_left():
    assert sim_metrics.rms([3.0, -4.0]) == pytest.approx(math.sqrt(12.5))
    assert sim_metrics.rms([2.0, math.nan, math.inf]) == pytest.approx(2.0)
    assert sim_metrics.rms([]) is None and sim_metrics.rms([math.nan]) is None


def test_path_length():
    assert sim_metrics.path_length([0, 1, 1, 0, 0], [0, 0, 1, 1, 0]) == pytest.approx(4.0)
    assert sim_metrics.path_length([0, 3], [0, 4]) == pytest.approx(5.0)
    assert sim_metrics.path_length([1.0], [2.0]) == 0.0 and sim_metrics.path_length([], []) == 0.0


def test_longest_gap_between_detections_and_to_the_end():
    assert sim_metrics.longest_gap([1.0, 2.0, 5.0, 5.5], 0.0, 6.0) == pytest.approx(3.0)
    assert sim_metrics.longest_gap([1.0, 2.0], 0.0, 6.0) == pytest.approx(4.0)  # a loss at the end counts
    assert sim_metrics.longest_gap([], 10.0, 16.0) == pytest.approx(6.0)  # never detected: the whole run


def test_first_command_per_frame():
    # frame captured at 0.0 acted on at 0.05 and re-issued at 0.10; frame at 0.05 acted on at 0.09
    commands = [(0.05, 0.0), (0.09, 0.05), (0.10, 0.0), (0.15, 0.05)]
    latencies = sorted(round(x, 6) for x in sim_metrics.first_command_latencies(commands))
    assert latencies == [0.04, 0.05]
    assert sim_metrics.first_command_latencies([]) == []


def test_percentiles_in_milliseconds():
    out = sim_metrics.percentiles_ms(np.arange(1, 101) / 1000.0)  # 1..100 ms
    assert out["p50"] == pytest.approx(50.5) and out["p95"] == pytest.approx(95.05) and out["max"] == pytest.approx(100.0)
    assert sim_metrics.percentiles_ms([]) == {"p50": None, "p95": None, "max": None}
    assert sim_metrics.percentiles_ms([math.nan, 0.02])["max"] == pytest.approx(20.0)


def _truth(t, person_x, person_y=0.0, heading=0.0, camera_x=0.0, camera_y=0.0, theta=0.0, pan=0.0):
    n = len(t)
    full = lambda v: np.broadcast_to(np.asarray(v, float), (n,)).copy()  # noqa: E731
    return sim_metrics.Truth(np.asarray(t, float), full(person_x), full(person_y), full(heading), full(camera_x),
                             full(camera_y), full(theta), full(pan))


def test_truth_interpolates_positions_and_unwraps_angles():
    truth = _truth([0.0, 1.0], person_x=[0.0, 2.0], heading=[math.pi - 0.1, -math.pi + 0.1])
    at = truth.at([0.5])
    assert at["person_x"][0] == pytest.approx(1.0)
    assert abs(at["person_heading"][0]) == pytest.approx(math.pi)  # across +-pi, not through 0


def test_truth_relative_range_bearing_and_orientation():
    # the person 2 m east of the camera, heading north; the robot faces north
    truth = _truth([0.0, 1.0], person_x=2.0, heading=math.pi / 2, theta=math.pi / 2)
    rel = truth.relative([0.5])
    assert rel["range"][0] == pytest.approx(2.0)
    assert rel["bearing"][0] == pytest.approx(-math.pi / 2)  # to the right
    assert rel["orientation"][0] == pytest.approx(0.0)


def test_estimation_errors_against_the_truth_at_the_same_instant():
    truth = _truth([0.0, 10.0], person_x=[2.0, 12.0], camera_x=[0.0, 10.0])  # range 2 m throughout
    times = np.array([1.0, 2.0, 3.0, 4.0])
    out = sim_metrics.estimation_errors(truth, times, [2.1, 1.9, 2.1, 1.9], [0.01, -0.01, 0.01, -0.01],
                                        [math.pi - 0.01] * 4)
    assert out["range_error_rms_m"] == pytest.approx(0.1)
    assert out["bearing_error_rms_deg"] == pytest.approx(math.degrees(0.01))
    assert out["orientation_error_rms_deg"] == pytest.approx(180.0 - math.degrees(0.01))
    np.testing.assert_allclose(out["series"]["range"], [0.1, -0.1, 0.1, -0.1], atol=1e-12)
    # the wrap: an estimate just under +pi against a truth just over -pi is 0.02 rad off, not 2 pi
    behind = _truth([0.0, 10.0], person_x=-2.0, camera_y=0.01)
    near_pi = sim_metrics.estimation_errors(behind, [5.0], [2.0], [math.pi - 0.01], [0.0])
    assert near_pi["bearing_error_rms_deg"] < 1.2
    none = sim_metrics.estimation_errors(truth, [], [], [], [])
    assert none == {"range_error_rms_m": None, "bearing_error_rms_deg": None, "orientation_error_rms_deg": None}


def test_following_error_is_the_true_range_minus_the_desired_one_inside_the_run():
    truth = _truth(np.arange(0.0, 10.0, 0.5), person_x=2.0)
    assert sim_metrics.following_error_rms(truth, 1.5, 0.0, 10.0) == pytest.approx(0.5)
    assert sim_metrics.following_error_rms(truth, 2.5, 0.0, 10.0) == pytest.approx(0.5)  # too close counts too
    assert sim_metrics.following_error_rms(truth, 1.5, 20.0, 30.0) is None


def _sample(stamp, person_x, robot_x=0.0, robot_theta=0.0, pan=0.0, **kw):
    return TruthSample(stamp, stamp, person_x, 0.0, 0.0, robot_x, 0.0, robot_theta, pan, 0.0, 0.0, 0.0, **kw)


def test_truth_series_puts_the_camera_on_the_ptu_ahead_of_the_robot():
    truth = sim_metrics.truth_series([_sample(0.0, 3.0, robot_x=1.0), _sample(1.0, 3.0, robot_x=1.0, robot_theta=math.pi / 2)])
    assert truth.camera_x[0] == pytest.approx(1.0 + CAMERA_AHEAD_M, abs=1e-9)
    assert truth.camera_y[0] == pytest.approx(MOUNT.pan_left_m, abs=1e-9)
    assert truth.camera_x[1] == pytest.approx(1.0 - MOUNT.pan_left_m, abs=1e-9)  # turned to face north
    assert truth.camera_y[1] == pytest.approx(CAMERA_AHEAD_M, abs=1e-9)
    np.testing.assert_array_equal(truth.t, [0.0, 1.0])
    np.testing.assert_array_equal(truth.robot_theta, [0.0, math.pi / 2])


def test_orientation_estimate_is_minus_phi_wrapped():
    np.testing.assert_allclose(sim_metrics.orientation_estimate([0.3, -math.pi + 0.1]), [-0.3, math.pi - 0.1])


def _walk(start=100.0, duration=10.0, blind=(3.0, 6.0), range_m=1.5, lost=(0.0, 0.0), wrong=(0.0, 0.0),
          hidden=(), in_view=True, beside_m=1.0):
    """A recording of a walk east at 1 m/s with the robot holding ``range_m`` behind the person and
    an exact tracker (its last state before the walk: tracking); perception at 20 Hz detects except
    in ``blind`` (seconds after ``start``); the tracker says lost in ``lost`` and its estimate sits
    on the other person, who walks ``beside_m`` to the target's left, in ``wrong``; the target's
    print is hidden (visible 0) in the ``hidden`` intervals; every frame is acted on 50 ms after
    its capture."""
    inside = lambda span, x: span[0] <= x < span[1]  # noqa: E731
    rec = Recording()
    for k in range(int(duration * 10) + 1):
        t = start + 0.1 * k
        robot_x = t - start
        person_x = robot_x + CAMERA_AHEAD_M + range_m
        visible = 0.0 if any(inside(h, t - start) for h in hidden) else 1.0
        rec.truth.append(_sample(t, person_x, robot_x=robot_x, people=((person_x, beside_m, 0.0),),
                                 target_in_view=in_view, target_visible=visible))
    rec.states.append(StateSample(start - 0.01, start - 0.05, "tracking", 0.0, range_m, 0.0, 0.0))
    for k in range(int(duration * 20)):
        t = start + 0.05 * k
        detected = not inside(blind, t - start)
        rec.poses.append(PoseSample(t, t + 0.03, detected, 0.0, range_m, 0.0, 50 if detected else 0))
        rec.frame_stamps.append(t)
        status = "lost" if inside(lost, t - start) else ("tracking" if detected else "predicting")
        tx, tz = (-beside_m, range_m) if inside(wrong, t - start) else (0.0, range_m)
        rec.states.append(StateSample(t + 0.04, t, status, tx, tz, 0.0, math.atan2(-tx, tz)))
        rec.commands.append(CommandSample(t + 0.05, t, 1.0, 0.0, "track" if detected else "predict"))
    rec.rejected_by_service = {"supervisor": 1, "tracker": 2}
    rec.counters = {"perception": {"frames": 200}}
    return rec


SETUP = {"scenario": "straight", "controller": "hybrid", "matcher": "sift", "speed_m_s": 1.0,
         "world": {"name": "ideal", "people": 0}}


def _summary(rec, start=100.0, end=110.0, aborted=None):
    return sim_metrics.summarise(rec, SETUP, 1.5, start, end, aborted)


def test_summarise_a_constructed_walk():
    rec = _walk()
    out = _summary(rec)
    assert {k: out[k] for k in SETUP} == SETUP  # the world passed through as the run set it up
    assert out["duration_s"] == 10.0 and out["frames"] == 200
    assert out["frames_with_detection"] == 140  # 60 frames in the 3 s without detection
    assert out["longest_loss_s"] == pytest.approx(3.05) and out["lost"] is True  # over the tracker's 1 s
    assert out["tracker_lost_s"] == 0.0  # this tracker kept predicting: lost because it should have said so
    assert out["perception_fps"] == pytest.approx(20.0)
    assert out["range_error_rms_m"] == pytest.approx(0.0, abs=1e-6)
    assert out["bearing_error_rms_deg"] == pytest.approx(0.0, abs=1e-6)
    assert out["orientation_error_rms_deg"] == pytest.approx(0.0, abs=1e-6)
    assert out["following_error_rms_m"] == pytest.approx(0.0, abs=1e-9)
    assert out["robot_distance_m"] == pytest.approx(10.0) and out["target_distance_m"] == pytest.approx(10.0)
    assert out["latency_ms"]["p50"] == pytest.approx(50.0) and out["latency_ms"]["max"] == pytest.approx(50.0)
    assert out["latency_breakdown_ms"]["perception"]["p95"] == pytest.approx(30.0)
    assert out["latency_breakdown_ms"]["tracker"]["p50"] == pytest.approx(40.0)
    tracked = [c for c in rec.commands if c.reason == "track" and 100.0 <= c.stamp < 110.0]
    assert [w["commands"] for w in out["latency_windows_ms"]] == [len(tracked)]
    assert out["rejected_messages"] == 3 and out["rejected_by_service"] == {"supervisor": 1, "tracker": 2}
    assert out["counters"] == {"perception": {"frames": 200}} and "aborted" not in out
    assert out["wrong_target_s"] == 0.0 and out["occlusions"] == [] and out["searches"] == []
    assert out["min_distance_m"] == pytest.approx(1.5)  # the target; the person beside it is 1.8 m from the camera


def test_per_frame_latency_per_minute_counts_each_frame_once_at_its_first_command():
    """Two minutes of frames, each acted on 50 ms after capture in the first minute and 150 ms in
    the second, every command re-issued 25 ms later (a fixed-rate tick): the per-frame windows
    say 50 and 150 ms over every frame; the command age windows count both commands and reach
    75 and 175 ms."""
    rec = _walk(duration=120.0, blind=(0.0, 0.0))
    commands = []
    for c in rec.commands:
        late = 0.1 if c.capture_stamp >= 160.0 else 0.0
        first = CommandSample(c.stamp + late, c.capture_stamp, c.v, c.omega, c.reason)
        commands += [first, CommandSample(first.stamp + 0.025, c.capture_stamp, c.v, c.omega, c.reason)]
    rec.commands = commands
    out = sim_metrics.summarise(rec, SETUP, 1.5, 100.0, 220.0, None)
    frames = out["frame_latency_windows_ms"]
    assert [(w["from_s"], w["to_s"]) for w in frames] == [(0.0, 60.0), (60.0, 120.0)]
    assert [w["p50"] for w in frames] == [pytest.approx(50.0), pytest.approx(150.0)]
    assert [w["max"] for w in frames] == [pytest.approx(50.0), pytest.approx(150.0)]
    acted_in_run = sum(1 for first in rec.commands[::2] if first.stamp < 220.0)  # once per frame, not per command
    assert sum(w["commands"] for w in frames) == acted_in_run > 2300
    ages = out["latency_windows_ms"]
    assert [w["max"] for w in ages] == [pytest.approx(75.0), pytest.approx(175.0)]
    assert sum(w["commands"] for w in ages) > 1.9 * sum(w["commands"] for w in frames)


def test_the_nearest_person_is_reported_to_the_millimetre_and_can_still_miss_the_safe_distance():
    """A person kept at 0.8 m from the camera (a sum that comes out 0.8 less 1e-16, as the
    world's pedestrians stepping round the robot did) reads 0.8; one 2 mm nearer reads 0.798,
    under #14's 0.8 m."""
    keeps_clear = _summary(_walk(range_m=0.1 + 0.7, beside_m=3.0))
    assert keeps_clear["min_distance_m"] == 0.8
    nearer = _summary(_walk(range_m=0.798, beside_m=3.0))
    assert nearer["min_distance_m"] == 0.798 and nearer["min_distance_m"] < 0.8


def test_a_gap_within_the_trackers_timeout_is_no_loss_and_an_aborted_run_is_lost():
    timeout = sim_metrics.LOST_AFTER_S
    short = _summary(_walk(blind=(3.0, 3.0 + timeout - 0.1)))
    assert short["lost"] is False and short["longest_loss_s"] == pytest.approx(timeout - 0.05)
    just_over = _summary(_walk(blind=(3.0, 3.0 + timeout + 0.1)))
    assert just_over["lost"] is True and just_over["longest_loss_s"] == pytest.approx(timeout + 0.15, abs=0.06)
    aborted = _summary(_walk(blind=(0.0, 0.0)), aborted="perception keeps crashing")
    assert aborted["lost"] is True and aborted["aborted"] == "perception keeps crashing"


def test_a_loss_at_the_start_of_the_walk_counts():
    out = _summary(_walk(blind=(0.0, 2.5)))
    assert out["longest_loss_s"] == pytest.approx(2.5) and out["lost"] is True


def test_a_loss_at_the_end_of_the_walk_counts():
    out = _summary(_walk(blind=(10.0 - sim_metrics.LOST_AFTER_S - 0.5, 99.0)))
    assert out["longest_loss_s"] == pytest.approx(sim_metrics.LOST_AFTER_S + 0.55) and out["lost"] is True


def test_the_trackers_own_loss_is_timed_and_makes_the_run_lost():
    out = _summary(_walk(blind=(4.0, 4.6), lost=(4.0, 4.6)))  # a short gap, but the tracker said lost
    assert out["tracker_lost_s"] == pytest.approx(0.6, abs=0.06) and out["longest_loss_s"] < 1.0 and out["lost"] is True
    silent = _walk(blind=(0.0, 0.0))
    silent.states = [x for x in silent.states if not 105.0 <= x.stamp < 107.0]  # the tracker said nothing for 2 s
    out = _summary(silent)
    assert out["tracker_lost_s"] == pytest.approx(2.0 - sim_metrics.STATE_HOLD_S, abs=0.06) and out["lost"] is True


def test_frames_with_detection_never_exceed_frames():
    rec = _walk(blind=(0.0, 0.0))
    rec.frame_stamps = rec.frame_stamps[::2]  # the supervisor missed half the frames perception processed
    out = _summary(rec)
    assert out["frames"] == 200 and out["frames_with_detection"] == 200


def test_wrong_target_interval():
    out = _summary(_walk(blind=(0.0, 0.0), wrong=(5.0, 7.0)))
    assert out["wrong_target_s"] == pytest.approx(2.0, abs=0.06)
    # all of it while tracking (detections fused): none coasted
    split = out["wrong_target_by_status_s"]
    assert split["tracking"] == pytest.approx(2.0, abs=0.06) and split["predicting"] == split["lost"] == 0.0
    # the same estimate while the tracker coasts through a gap in the detections
    coasted = _summary(_walk(blind=(5.0, 7.0), wrong=(5.0, 7.0)))["wrong_target_by_status_s"]
    assert coasted["predicting"] == pytest.approx(2.0, abs=0.06) and coasted["tracking"] == 0.0
    # the estimate moved 1 m to the left: that is the bearing error of those 2 s of 10
    assert out["bearing_error_rms_deg"] == pytest.approx(math.degrees(math.atan2(1.0, 1.5)) * math.sqrt(0.2), rel=0.05)


def test_occlusions_recovered_and_never_recovered():
    out = _summary(_walk(blind=(3.0, 4.7), hidden=((3.0, 4.5), (8.0, 99.0))))
    assert out["occlusions"] == [{"start_s": pytest.approx(3.0), "duration_s": pytest.approx(1.5), "reacquired_after_s": pytest.approx(0.2),
                                  "observed_after_s": pytest.approx(3.5)},  # to the next occlusion
                                 {"start_s": pytest.approx(8.0), "duration_s": pytest.approx(2.0), "reacquired_after_s": None,
                                  "observed_after_s": None}]  # still hidden at the end
    # out of view is not an occlusion; neither is a world that does not report visibility
    assert _summary(_walk(hidden=((3.0, 4.5),), in_view=False))["occlusions"] == []
    assert _summary(_walk(hidden=((3.0, 4.5),), in_view=None))["occlusions"] == []


def test_longest_gap_counts_from_the_start():
    assert sim_metrics.longest_gap([3.0, 3.5], 0.0, 4.0) == pytest.approx(3.0)
    assert sim_metrics.longest_gap([-1.0, 0.5, 11.0], 0.0, 10.0) == pytest.approx(9.5)  # outside the walk ignored
    assert sim_metrics.longest_gap([], 2.0, 2.0) == 0.0


def test_time_where_holds_each_sample_until_the_next_for_at_most_hold():
    stamps, flags = [0.0, 1.0, 2.0, 5.0], [False, True, False, True]
    assert sim_metrics.time_where(stamps, flags, 0.0, 6.0) == pytest.approx(2.0)  # [1, 2) and [5, 6]
    assert sim_metrics.time_where(stamps, flags, 0.0, 6.0, hold_s=0.5) == pytest.approx(1.0)
    # silence counted as True: before the first sample and beyond the hold
    assert sim_metrics.time_where(stamps, flags, -1.0, 6.0, hold_s=0.5, missing=True) == pytest.approx(1.0 + (1.0 + 0.5 + 0.5 + 2.5 + 0.5))
    assert sim_metrics.time_where(stamps[::-1], flags[::-1], 0.0, 6.0) == pytest.approx(2.0)  # order does not matter
    assert sim_metrics.time_where([], [], 0.0, 3.0, missing=True) == pytest.approx(3.0)
    assert sim_metrics.time_where([1.0], [True], 3.0, 3.0) == 0.0


def test_true_intervals():
    t = [0, 1, 2, 3, 4, 5]
    assert sim_metrics.true_intervals(t, [0, 1, 1, 0, 1, 1]) == [(1.0, 3.0), (4.0, None)]
    assert sim_metrics.true_intervals(t, [0] * 6) == [] and sim_metrics.true_intervals([], []) == []


def test_occlusions_function():
    t = np.arange(0.0, 10.01, 0.1)
    visible = np.where((t >= 2.0) & (t < 3.0) | (t >= 4.0) & (t < 4.5) | (t >= 9.0), 0.2, 0.9)
    detections = [1.9, 3.3, 5.0]  # none between the second occlusion and... 5.0, none after the third
    out = sim_metrics.occlusions(t, np.ones_like(t, bool), visible, detections, 0.0, 10.0)
    assert [o["start_s"] for o in out] == pytest.approx([2.0, 4.0, 9.0])
    assert [o["duration_s"] for o in out] == pytest.approx([1.0, 0.5, 1.0])
    assert [o["reacquired_after_s"] for o in out] == [pytest.approx(0.3), pytest.approx(0.5), None]
    assert [o["observed_after_s"] for o in out] == [pytest.approx(1.0), pytest.approx(4.5), None]
    # an occlusion that ends 0.4 s before the run: not found, and watched for only 0.4 s
    late = sim_metrics.occlusions(t, np.ones_like(t, bool), np.where((t >= 8.0) & (t < 9.6), 0.2, 0.9), [], 0.0, 10.0)
    assert late == [{"start_s": pytest.approx(8.0), "duration_s": pytest.approx(1.6), "reacquired_after_s": None,
                     "observed_after_s": pytest.approx(0.4)}]
    # a detection after the next occlusion began does not re-acquire the one before
    out = sim_metrics.occlusions(t, np.ones_like(t, bool), visible, [4.2, 9.5], 0.0, 10.0)
    assert out[0]["reacquired_after_s"] is None
    half = sim_metrics.occlusions(t, np.ones_like(t, bool), np.full_like(t, 0.5), [], 0.0, 10.0)
    assert half == []  # half the print visible is not occluded (OCCLUDED_BELOW)


def test_estimate_in_world_and_nearer_another():
    truth = _truth([0.0, 10.0], person_x=[2.0, 2.0], camera_x=[0.5, 0.5], theta=math.pi / 2)
    x, y = sim_metrics.estimate_in_world(truth, [1.0, 2.0], [1.0, 2.0], [0.0, -math.pi / 2])
    np.testing.assert_allclose(x, [0.5, 2.5], atol=1e-12)  # facing north: ahead is +y, right is +x
    np.testing.assert_allclose(y, [1.0, 0.0], atol=1e-12)
    wrong = sim_metrics.nearer_another(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0]),
                                       np.zeros(3), [[(0.5, 0.0, 0.3)], [(2.0, 0.0, 0.0), (0.0, -1.5, 0.0)], []])
    assert wrong.tolist() == [True, False, False]


def test_min_distance_to_any_person():
    cams = np.array([0.0, 1.0]), np.array([0.0, 0.0])
    assert sim_metrics.min_distance(*cams, [2.0, 3.0], [0.0, 0.0], [[], [(1.0, 0.4, 0.0)]]) == pytest.approx(0.4)
    assert sim_metrics.min_distance(*cams, [2.0, 3.0], [0.0, 0.0], [[], []]) == pytest.approx(2.0)
    assert sim_metrics.min_distance([], [], [], [], []) is None


def test_searches_from_the_followers_states():
    stamps = [9.0, 10.0, 15.0, 15.1, 16.5, 18.0, 19.0, 25.0]
    states = ["following", "following", "searching", "searching", "following", "searching", "given_up", "searching"]
    since = [5.0, 5.0, 14.9, 14.9, 16.4, 18.0, 19.0, 0.0]
    out = sim_metrics.searches(stamps, states, since, 10.0, 26.0)
    assert out == [{"lost_at_s": pytest.approx(4.9), "found_after_s": pytest.approx(1.5)},
                   {"lost_at_s": pytest.approx(8.0), "found_after_s": None},  # gave up
                   {"lost_at_s": pytest.approx(15.0), "found_after_s": None}]  # still searching at the end
    assert sim_metrics.searches([], [], [], 0.0, 1.0) == []


def test_summarise_an_empty_recording():
    out = sim_metrics.summarise(Recording(), {}, 1.5, 0.0, 5.0, "timed out")
    assert out["frames"] == 0 and out["frames_with_detection"] == 0 and out["lost"] is True
    assert out["longest_loss_s"] == 5.0 and out["range_error_rms_m"] is None and out["following_error_rms_m"] is None
    assert out["robot_distance_m"] == 0.0 and out["latency_ms"]["p50"] is None


def test_latency_windows():
    stamps = np.arange(100.0, 250.0, 0.05)
    latency = np.where(stamps < 160.0, 0.1, 0.2)
    windows = sim_metrics.latency_windows(stamps, latency, 100.0, 250.0, window_s=60.0)
    assert [(w["from_s"], w["to_s"]) for w in windows] == [(0.0, 60.0), (60.0, 120.0), (120.0, 150.0)]
    assert windows[0]["p50"] == pytest.approx(100.0) and windows[1]["p95"] == pytest.approx(200.0)
    assert sum(w["commands"] for w in windows) == stamps.size


def test_the_loss_timeout_is_the_trackers():
    from services.tracker.ekf import TrackerConfig

    assert sim_metrics.LOST_AFTER_S == TrackerConfig().lost_after_s  # follow sim runs the tracker's defaults
