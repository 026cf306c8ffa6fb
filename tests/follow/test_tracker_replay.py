"""follow/tracker_replay.py and `follow experiment tracker-replay`: hand-made walks written to a
real MCAP file, and hand-made estimates with known errors."""
import math

import numpy as np
import pytest

from follow.cli import main
from follow.sim_records import TruthSample
from follow.tracker_replay import Replayed, ReplayError, errors, read_inputs, replay, score, true_turn_rate
from follow.sim_metrics import truth_series
from services.tracker.ekf import TrackerConfig
from shared.geometry import camera_pose
from shared.keys import keys
from shared.messages import Header, Odometry, PoseMeasurement, SimTruth
from shared.recording import Recorder

CAMERA = camera_pose(0.0, 0.0, 0.0, 0.0, 0.0)[:3, 3]  # a robot standing at the origin, PTU centred


def walker(t: float) -> tuple[float, float]:
    """The person: 3 m ahead of the camera, walking away along +x at 1 m/s."""
    return CAMERA[0] + 3.0 + t, CAMERA[1]


def write_walk(path, hidden=(3.0, 4.0), end=5.0, people=((50.0, 50.0, 0.0),), truth=True, junk=0) -> None:
    """A 12 Hz perception stream of ``walker`` (not detected during ``hidden``), odometry at 10 Hz
    and the truth at 20 Hz, each arriving 50 ms after its stamp; ``junk`` malformed payloads on
    the pose topic among them."""
    k = keys("replaytest")
    rec = Recorder(path, "replaytest")
    events = []
    for i, t in enumerate(np.arange(0.0, end, 1 / 12)):
        x, y = walker(t)
        seen = not hidden[0] <= t < hidden[1]
        # camera frame: z forward, x right (the person is straight ahead: tx 0)
        events.append((t, k.pose, PoseMeasurement(Header(i, t + 0.04, t), detected=seen, tx=-(y - CAMERA[1]) if seen else 0.0,
                                                  tz=x - CAMERA[0] if seen else 0.0, yaw=0.0, yaw_measured=seen, inliers=40 if seen else 0)))
    for i, t in enumerate(np.arange(0.0, end, 0.1)):
        events.append((t, k.odom, Odometry(Header(i, t, t))))
    if truth:
        for i, t in enumerate(np.arange(0.0, end, 0.05)):
            x, y = walker(t)
            events.append((t, k.truth, SimTruth(Header(i, t, t), t_s=t, person_x_m=x, person_y_m=y,
                                                people=[list(p) for p in people], person_speed_m_s=1.0)))
    for t, key, msg in sorted(events, key=lambda e: e[0]):
        rec.write(key, msg.encode(), int(round((t + 0.05) * 1e9)))
        if junk and key == k.pose and t > 1.0:
            rec.write(key, b"\x93\x01\xffnot a pose", int(round((t + 0.06) * 1e9)))
            junk -= 1
    rec.close()


def test_a_straight_walk_read_from_mcap_is_tracked_and_predicted_through_its_gap(tmp_path):
    path = tmp_path / "walk.mcap"
    write_walk(path)
    inputs = read_inputs(path)
    assert sum(isinstance(m, PoseMeasurement) for _, m in inputs.arrivals) == 60
    assert len(inputs.truth) == 100
    replayed = replay(inputs, TrackerConfig())
    result = score([errors(replayed, inputs.truth)], TrackerConfig().lost_after_s, [replayed.counters])
    bins = result["position_error_m"]
    assert bins["0-0.2"]["n"] > 50 and bins["0-0.2"]["median"] < 0.03
    # the 1 s gap: predicted on at the walker's speed, so still near them
    assert bins["0.2-0.6"]["n"] >= 7 and bins["0.2-0.6"]["p90"] < 0.15
    assert bins["0.6-1.2"]["n"] >= 7 and bins["0.6-1.2"]["p90"] < 0.25
    assert bins["2-3"]["n"] == 0  # the gap lasted 1 s
    assert result["bearing_error_deg"]["0-0.2"]["median"] < 1.0 and result["bearing_error_deg"]["0.6-1.2"]["p90"] < 5.0
    assert result["wrong_in_gap_share"] == 0.0  # the only other person is 50 m away
    assert result["turn_rate_error_rad_s"]["n"] > 20 and result["turn_rate_error_rad_s"]["rms"] < 0.2
    assert result["counters"]["samples_fused"] > 40


def test_malformed_recorded_payloads_are_counted_and_skipped(tmp_path, capsys):
    path = tmp_path / "walk.mcap"
    write_walk(path, junk=3)
    inputs = read_inputs(path)
    assert inputs.refused == 3 and sum(isinstance(m, PoseMeasurement) for _, m in inputs.arrivals) == 60
    assert main(["experiment", "tracker-replay", str(path)]) == 0
    assert "3 recorded payloads did not decode" in capsys.readouterr().out


def test_the_other_topics_and_robot_names_are_ignored_and_no_truth_is_refused(tmp_path):
    path = tmp_path / "walk.mcap"
    write_walk(path, truth=False)
    inputs = read_inputs(path)
    assert inputs.truth == [] and len(inputs.arrivals) == 110
    with pytest.raises(ReplayError, match="truth"):
        errors(replay(inputs, TrackerConfig()), inputs.truth)


def truth_rows(times, position, people=()):
    return [TruthSample(t, t, *position(t), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, tuple(people)) for t in times]


def test_errors_place_a_hand_made_estimate_and_find_its_error_and_the_nearer_person():
    times = np.arange(0.0, 2.0, 0.05)
    truth = truth_rows(times, lambda t: (CAMERA[0] + 3.0 + t, CAMERA[1]), people=((CAMERA[0] + 5.0, CAMERA[1], 0.0),))
    # three estimates, straight ahead: at the person; 1 m beyond them (0.7 s into a gap, a
    # passer-by standing just there); 0.5 m short while tracking, turning at 0.5 rad/s
    # a fourth 90 deg to the left at the person's range (a quarter circle's chord off)
    t = np.array([0.5, 1.0, 1.5, 1.6])
    true_range = 3.0 + t
    replayed = Replayed(t, np.array(["tracking", "predicting", "tracking", "lost"]), np.array([0.1, 0.7, 0.05, 3.5]),
                        true_range + np.array([0.0, 1.0, -0.5, 0.0]), np.array([0.0, 0.0, 0.0, math.pi / 2]),
                        np.array([0.0, 0.0, 0.5, 0.0]), {})
    e = errors(replayed, truth)
    assert e["position"] == pytest.approx([0.0, 1.0, 0.5, math.sqrt(2) * 4.6], abs=1e-9)
    assert e["bearing"] == pytest.approx([0.0, 0.0, 0.0, 90.0], abs=1e-9)
    e = {k: v[:3] for k, v in e.items()}
    # at 1.0 s the person is at 4 m, the estimate at 5 m: on the passer-by
    assert e["wrong"].tolist() == [False, True, False]
    result = score([e], lost_after_s=2.0, counters=[{"samples_fused": 3}, {"samples_fused": 2}])
    assert result["position_error_m"]["0-0.2"] == {"n": 2, "median": 0.25, "p90": 0.45}
    assert result["position_error_m"]["0.6-1.2"] == {"n": 1, "median": 1.0, "p90": 1.0}
    assert result["position_error_m"]["3-5"] == {"n": 0}
    assert result["wrong_in_gap_share"] == 1.0
    assert result["turn_rate_error_rad_s"] == {"rms": pytest.approx(math.sqrt(0.125), abs=1e-3), "mean": 0.25, "n": 2}
    assert result["counters"] == {"samples_fused": 5}


def test_the_true_turn_rate_of_a_circle_and_of_a_standing_person():
    times = np.arange(0.0, 20.0, 0.05)
    circle = truth_series(truth_rows(times, lambda t: (2.0 * math.cos(t / 2.0), 2.0 * math.sin(t / 2.0))))
    speed, omega = true_turn_rate(circle, np.array([5.0, 10.0]))
    # the chord of 1 s of a 2 m circle: 4 sin(0.25) = 0.99 m
    assert speed == pytest.approx([0.99, 0.99], abs=0.005) and omega == pytest.approx([0.5, 0.5], abs=0.01)
    standing = truth_series(truth_rows(times, lambda t: (1.0, 2.0)))
    speed, _ = true_turn_rate(standing, np.array([5.0]))
    assert speed[0] == 0.0


def test_the_command_prints_its_scores_and_refuses_what_it_cannot_replay(tmp_path, capsys):
    path = tmp_path / "walk.mcap"
    write_walk(path)
    assert main(["experiment", "tracker-replay", str(path), "--set", "tracker.sigma_yaw_accel_rad_s2=0.5"]) == 0
    out = capsys.readouterr().out
    assert "1 runs" in out and "0.6-1.2 s" in out and "sigma_yaw_accel_rad_s2=0.5" in out
    assert main(["experiment", "tracker-replay", str(path), "--set", "controller.law=fov"]) == 2
    assert "only tracker" in capsys.readouterr().err
    assert main(["experiment", "tracker-replay", str(path), "--set", "tracker.lost_after_s=-1"]) == 2
    assert "lost_after_s" in capsys.readouterr().err
    bare = tmp_path / "bare.mcap"
    write_walk(bare, truth=False)
    assert main(["experiment", "tracker-replay", str(bare)]) == 2
    assert "truth" in capsys.readouterr().err
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file")
    assert main(["experiment", "tracker-replay", str(tmp_path / "junk.mcap")]) == 2
    assert "junk.mcap" in capsys.readouterr().err
