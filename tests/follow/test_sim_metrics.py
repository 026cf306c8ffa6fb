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


def _walk(start=100.0, duration=10.0, blind=(3.0, 6.0), range_m=1.5):
    """A recording of a walk east at 1 m/s with the robot holding ``range_m`` behind the person and
    an exact tracker; perception at 20 Hz detects except in ``blind`` (seconds after ``start``);
    every frame is acted on 50 ms after its capture."""
    rec = Recording()
    for k in range(int(duration * 10) + 1):
        t = start + 0.1 * k
        robot_x = t - start
        rec.truth.append(_sample(t, robot_x + CAMERA_AHEAD_M + range_m, robot_x=robot_x))
    for k in range(int(duration * 20)):
        t = start + 0.05 * k
        detected = not (blind[0] <= t - start < blind[1])
        rec.poses.append(PoseSample(t, t + 0.03, detected, 0.0, range_m, 0.0, 50 if detected else 0))
        rec.frame_times.append(t + 0.001)
        rec.states.append(StateSample(t + 0.04, t, "tracking" if detected else "predicting", -MOUNT.pan_left_m, range_m, 0.0, 0.0))
        rec.commands.append(CommandSample(t + 0.05, t, 1.0, 0.0, "track" if detected else "predict"))
    rec.rejected_by_service = {"supervisor": 1, "tracker": 2}
    rec.counters = {"perception": {"frames": 200}}
    return rec


def test_summarise_a_constructed_walk():
    rec = _walk()
    setup = {"scenario": "straight", "controller": "hybrid", "matcher": "sift", "speed_m_s": 1.0}
    out = sim_metrics.summarise(rec, setup, 1.5, 100.0, 110.0, None)
    assert {k: out[k] for k in setup} == setup
    assert out["duration_s"] == 10.0 and out["frames"] == 200
    assert out["frames_with_detection"] == 140  # 60 frames in the 3 s without detection
    assert out["longest_loss_s"] == pytest.approx(3.05) and out["lost"] is True  # over LOSS_LIMIT_S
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
    # a short gap is no loss; an aborted run is lost whatever it detected
    short = sim_metrics.summarise(_walk(blind=(3.0, 4.0)), setup, 1.5, 100.0, 110.0, None)
    assert short["lost"] is False and short["longest_loss_s"] == pytest.approx(1.05)
    aborted = sim_metrics.summarise(_walk(blind=(0.0, 0.0)), setup, 1.5, 100.0, 110.0, "perception keeps crashing")
    assert aborted["lost"] is True and aborted["aborted"] == "perception keeps crashing"


def test_summarise_an_empty_recording():
    out = sim_metrics.summarise(Recording(), {}, 1.5, 0.0, 5.0, "timed out")
    assert out["frames"] == 0 and out["frames_with_detection"] == 0 and out["lost"] is True
    assert out["longest_loss_s"] == 5.0 and out["range_error_rms_m"] is None and out["following_error_rms_m"] is None
    assert out["robot_distance_m"] == 0.0 and out["latency_ms"]["p50"] is None


# -- faults, memory, latency over time --------------------------------------------------------

T = np.round(np.arange(0.0, 20.0, 0.02), 3)  # truth at 50 Hz


def _timeline(stop_at=None, resume_at=None, v=1.0):
    cmd_v = np.full_like(T, v)
    if stop_at is not None:
        cmd_v[(T >= stop_at) & (T < (resume_at if resume_at is not None else 1e9))] = 0.0
    return cmd_v, np.zeros_like(T)


def test_a_stop_and_a_resume_after_the_fault_cleared():
    cmd_v, cmd_w = _timeline(stop_at=10.5, resume_at=12.0)
    detections = np.concatenate([np.arange(0, 10.2, 0.05), np.arange(11.8, 20, 0.05)])
    commands = [(t, False) for t in np.arange(0, 20, 0.05)]  # the controller kept driving throughout
    out = sim_metrics.fault_outcome(10.0, 11.0, 20.0, T, cmd_v, cmd_w, detections, commands)
    assert out["stop_latency_s"] == pytest.approx(0.5, abs=0.011)
    assert out["stopped_by"] == "platform"  # the controller never said zero: a watchdog did
    assert out["resumed_after_s"] == pytest.approx(2.0, abs=0.011) and out["recovered"]
    assert out["moving_at_fault"] and out["longest_detection_gap_s"] == pytest.approx(1.6, abs=0.06)


def test_the_controller_stopping_it_and_no_resume():
    cmd_v, cmd_w = _timeline(stop_at=5.3)
    commands = [(t, t >= 5.25) for t in np.arange(0, 20, 0.05)] + [(1.0, True)]  # a zero long before does not count
    out = sim_metrics.fault_outcome(5.0, 5.5, 20.0, T, cmd_v, cmd_w, np.arange(0, 20, 0.05), commands)
    assert out["stop_latency_s"] == pytest.approx(0.3, abs=0.011) and out["stopped_by"] == "controller"
    assert out["resumed_after_s"] is None and not out["recovered"]


def test_motion_without_detections_is_not_following():
    cmd_v, cmd_w = _timeline(stop_at=5.3, resume_at=7.0)
    detections = np.arange(0, 5.0, 0.05)  # blind after the fault: moving again is not following
    out = sim_metrics.fault_outcome(5.0, 6.0, 20.0, T, cmd_v, cmd_w, detections)
    assert out["stop_latency_s"] is not None and not out["recovered"]


def test_no_stop_inside_the_window_is_null_even_if_a_later_fault_stops_it():
    cmd_v, cmd_w = _timeline(stop_at=8.5, resume_at=10.0)  # the next fault's stop, at 8.5
    out = sim_metrics.fault_outcome(3.0, 5.0, 8.0, T, cmd_v, cmd_w, np.arange(0, 20, 0.05))
    assert out["stop_latency_s"] is None and out["stopped_by"] is None
    assert out["recovered"] and out["longest_detection_gap_s"] <= 0.06
    assert sim_metrics.fault_outcome(3.0, 5.0, 8.0, T, *_timeline(v=0.0), [])["stop_latency_s"] == 0.0


def test_a_turn_on_the_spot_is_not_a_stop():
    cmd_v = np.zeros_like(T)
    cmd_w = np.full_like(T, 0.5)
    out = sim_metrics.fault_outcome(2.0, 3.0, 20.0, T, cmd_v, cmd_w, np.arange(0, 20, 0.05))
    assert out["stop_latency_s"] is None


def test_memory_summary_counts_growth_of_the_final_process_after_the_start():
    samples = {"perception": [(0.0, 10, 50.0), (5.0, 10, 200.0), (10.0, 10, 210.0), (15.0, 11, 190.0),
                              (20.0, 11, 195.0), (25.0, 11, 196.0)],
               "tracker": [(0.0, 20, 80.0), (10.0, 20, 81.0), (25.0, 20, 83.5)]}
    out = sim_metrics.memory_summary(samples, start=5.0)
    assert out["perception"] == {"rss_start_mb": 190.0, "rss_end_mb": 196.0, "growth_mb": 6.0, "rss_max_mb": 196.0,
                                 "samples": 3, "restarted": True}
    assert out["tracker"]["growth_mb"] == 2.5 and out["tracker"]["rss_start_mb"] == 81.0
    assert not out["tracker"]["restarted"]


def test_latency_windows():
    stamps = np.arange(100.0, 250.0, 0.05)
    latency = np.where(stamps < 160.0, 0.1, 0.2)
    windows = sim_metrics.latency_windows(stamps, latency, 100.0, 250.0, window_s=60.0)
    assert [(w["from_s"], w["to_s"]) for w in windows] == [(0.0, 60.0), (60.0, 120.0), (120.0, 150.0)]
    assert windows[0]["p50"] == pytest.approx(100.0) and windows[1]["p95"] == pytest.approx(200.0)
    assert sum(w["commands"] for w in windows) == stamps.size
