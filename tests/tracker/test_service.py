"""The tracker node's blind decision: silence from perception (no pose message at all) is a
broken chain, undetected poses are an occlusion."""
import math

import pytest

from services.tracker.ekf import TrackerConfig
from services.tracker.service import TrackerNode
from shared import config as configlib
from shared.messages import Header, PoseMeasurement


def pose(seq, t, detected=True):
    return PoseMeasurement(Header(seq, t, t - 0.05), detected=detected, tx=0.0, ty=0.0, tz=1.5, yaw=0.0,
                           weight=0.8 if detected else 0.0)


def feed(node, seq, t, detected=True):
    """A pose arriving at t (wall and monotonic clocks kept equal here)."""
    ended = node.heard(t)
    return ended, node.on_pose(pose(seq, t, detected), t)


def test_silence_is_blind_at_once_an_occlusion_is_not():
    node = TrackerNode(TrackerConfig(silent_after_s=0.25, lost_after_s=1.0))
    assert not node.check_blind(100.0)  # nothing heard yet: nothing to miss
    t = 10.0
    for k in range(10):
        feed(node, k, t)
        t += 0.05
    assert node.state(t).status == "tracking"
    # occlusion: perception keeps answering "not detected" -> coast, then lost after 1 s
    statuses = []
    for k in range(30):
        _, out = feed(node, 100 + k, t, detected=False)
        assert out is None  # nothing fused
        assert not node.check_blind(t + 0.01)
        statuses.append(node.state(t + 0.01).status)
        t += 0.05
    assert statuses[5] == "predicting" and statuses[-1] == "lost" and "blind" not in statuses
    assert node.counters.get("pose_silence_stops", 0) == 0
    # back in sight, then perception falls silent: blind once the silence passes 0.25 s
    for k in range(10):
        feed(node, 200 + k, t)
        t += 0.05
    last = t - 0.05
    assert node.blind_deadline() == pytest.approx(last + 0.25)
    assert not node.check_blind(last + 0.24)
    assert node.state(last + 0.24).status in ("tracking", "predicting")
    assert node.check_blind(last + 0.26)
    assert not node.check_blind(last + 0.4)  # one episode, counted once
    assert node.counters["pose_silence_stops"] == 1 and node.blind_deadline() is None
    blind = node.state(last + 0.3)
    assert blind.status == "blind" and blind.tz == pytest.approx(1.5, abs=0.3)  # the coasting estimate
    # any pose message, even "not detected", ends it
    ended, _ = feed(node, 300, last + 0.9, detected=False)
    assert ended == pytest.approx(0.9)
    assert not node.blind and node.state(last + 0.9).status == "predicting"
    assert node.counters["pose_gap_max_ms"] == 900


def test_silent_after_s_is_configurable_and_checked():
    cfg = configlib.section(TrackerConfig, {"silent_after_s": 0.4}, "tracker")
    assert cfg.silent_after_s == 0.4 and TrackerConfig().silent_after_s == 0.3
    for bad in (0.0, -1.0, 2.5):  # 2.5 s: beyond lost_after_s, it could never act first
        with pytest.raises(configlib.ConfigError):
            configlib.section(TrackerConfig, {"silent_after_s": bad}, "tracker")


def test_a_pose_whose_yaw_was_not_measured_is_fused_without_it():
    """PoseMeasurement.yaw_measured False (perception placed the target but could not measure
    its yaw), as it comes over the bus: the tracker fuses the position and leaves phi."""
    node = TrackerNode(TrackerConfig())
    for k in range(12):
        feed(node, k, 100.0 + k / 12.0)
    before = node.tracker.estimate(100.0 + 11 / 12.0)
    t = 100.0 + 12 / 12.0
    turned = PoseMeasurement(Header(12, t, t - 0.05), detected=True, tx=0.0, ty=0.0, tz=1.6, yaw=0.6, weight=0.8,
                             yaw_measured=False)
    received = PoseMeasurement.decode(turned.encode())
    assert received.yaw_measured is False and PoseMeasurement.decode(pose(13, t).encode()).yaw_measured is True
    assert node.on_pose(received, t) is not None
    after = node.tracker.estimate(t - 0.05)
    assert after.tz > before.tz + 0.02 and abs(after.phi - before.phi) < 0.01


def test_a_pose_behind_the_camera_is_refused_one_behind_the_base_is_fused():
    """Behind the camera is the camera frame's test (the schema refuses such a message on the
    bus; the node again, for one handed over in-process); a person in front of a camera panned
    past 90 deg lies behind the base and is tracked."""
    node = TrackerNode(TrackerConfig())
    for k in range(12):
        feed(node, k, 100.0 + k / 12.0)
    t = 101.0
    behind_camera = PoseMeasurement(Header(12, t, t - 0.05), detected=False, tx=0.0, ty=0.0, tz=-1.5, yaw=0.0)
    behind_camera.detected = True  # (built past the schema's check, as a message handed over in-process is)
    with pytest.raises(Exception):
        behind_camera.validate()
    assert node.on_pose(behind_camera, t) is None and node.counters["samples_refused"] == 1
    panned = TrackerNode(TrackerConfig())
    for k in range(12):  # the camera turned 120 deg left: the person ahead of it is behind the base
        t = 200.0 + k / 12.0
        msg = PoseMeasurement(Header(k, t, t - 0.05), detected=True, tx=0.0, ty=0.0, tz=1.5, yaw=0.0, weight=0.8,
                              frame_pan_rad=2.0944)
        assert panned.on_pose(msg, t) is not None
    est = panned.tracker.estimate(t - 0.05)
    assert est.tz == pytest.approx(1.5 * math.cos(2.0944), abs=0.05) and est.tz < 0
    assert panned.counters.get("samples_refused", 0) == 0
