"""`follow sim` end to end: six real OS processes over real Zenoh, the real drivers on ptys."""
import json
import os
import subprocess
import sys

import pytest

from follow.sim_metrics import LOST_AFTER_S

pytestmark = pytest.mark.e2e


def _sim(*args, timeout=240):
    env = {**os.environ, "FOLLOW_PROGRESS": "0"}
    # The ideal world: these runs check the pipeline, not how it copes with a hard world.
    result = subprocess.run([sys.executable, "-m", "follow", "sim", "--json", "--world", "ideal", *args], capture_output=True, text=True,
                            timeout=timeout, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_short_run_follows_the_target(tmp_path):
    plot = tmp_path / "run.png"
    recording = tmp_path / "run.mcap"
    # the ideal world: this checks the pipeline end to end; the realistic world has its own targets (#19)
    summary = _sim("--world", "ideal", "--scenario", "straight", "--speed", "1.0", "--duration", "10", "--plot", str(plot),
                   "--record", str(recording))
    # Every service is its own OS process, none of them this one.
    pids = summary["processes"]
    assert set(pids) == {"sim", "hardware", "capture", "perception", "tracker", "controller"}
    assert len(set(pids.values())) == 6 and os.getpid() not in pids.values()
    # The target is followed: never lost (no gap over the tracker's loss timeout, the tracker never
    # said lost), the robot walked with it. How many frames a loaded machine processes is not asserted.
    assert summary["lost"] is False and summary["tracker_lost_s"] == 0.0 and summary["longest_loss_s"] <= LOST_AFTER_S
    assert 0 < summary["frames_with_detection"] <= summary["frames"]
    assert summary["wrong_target_s"] == 0.0 and summary["min_distance_m"] > 0.5
    assert summary["robot_distance_m"] >= 0.6 * summary["target_distance_m"] > 5.0
    assert summary["range_error_rms_m"] < 0.3
    assert summary["rejected_messages"] == 0
    assert plot.stat().st_size > 10_000
    for key in ("scenario", "controller", "matcher", "speed_m_s", "duration_s", "frames", "frames_with_detection",
                "longest_loss_s", "lost", "range_error_rms_m", "bearing_error_rms_deg", "orientation_error_rms_deg",
                "perception_fps", "latency_ms", "robot_distance_m", "target_distance_m", "processes", "rejected_messages",
                "tracker_lost_s", "wrong_target_s", "occlusions", "searches", "min_distance_m", "following_error_rms_m",
                "world"):
        assert key in summary, key
    assert set(summary["latency_ms"]) >= {"p50", "p95", "max"}
    assert summary["world"]["name"] == "ideal" and summary["occlusions"] == [] and summary["searches"] == []
    # Per-service memory from /proc (sampled every 5 s by the supervisor) and latency over time.
    assert set(summary["memory"]) == set(pids) | {"supervisor"}
    for name, mem in summary["memory"].items():
        assert mem["rss_start_mb"] > 5.0 and abs(mem["growth_mb"] - (mem["rss_end_mb"] - mem["rss_start_mb"])) <= 0.11, name
        assert len(summary["memory_series"][name]) >= 2, name
    assert summary["latency_windows_ms"][0]["commands"] > 0
    # Per-service CPU over the walk from /proc (sampled at its start and end): each process used some,
    # perception's per processed frame at least its per captured frame (it processes no more frames than there are)
    cpu = summary["cpu"]
    assert set(cpu) == set(pids) | {"supervisor", "total"}
    assert all(cpu[name]["cpu_s"] > 0 and not cpu[name]["restarted"] for name in set(pids) | {"supervisor"})
    assert cpu["total"]["cpu_s"] == pytest.approx(sum(cpu[name]["cpu_s"] for name in set(pids) | {"supervisor"}), abs=0.05)
    assert cpu["perception"]["ms_per_processed_frame"] >= cpu["perception"]["ms_per_frame"] > 0
    assert "faults" not in summary and summary["restarts"] == dict.fromkeys(pids, 0)

    # The recording replays into a subset of the services: perception and tracker on recorded frames.
    assert summary["recording"]["messages"] > summary["frames"]
    result = subprocess.run([sys.executable, "-m", "follow", "replay", str(recording), "--only", "perception,tracker",
                             "--rate-unlimited", "--json"], capture_output=True, text=True, timeout=180,
                            env={**os.environ, "FOLLOW_PROGRESS": "0"})
    assert result.returncode == 0, result.stderr[-3000:]
    replay = json.loads(result.stdout.strip().splitlines()[-1])
    assert replay["frames"] >= summary["frames"] * 0.9
    assert replay["poses"] > 0 and replay["detections"] > 0 and replay["states"] > 0
