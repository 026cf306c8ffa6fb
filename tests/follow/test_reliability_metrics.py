"""The fault report's arithmetic (follow/reliability_metrics.py) on constructed timelines, and
the memory summary."""
import numpy as np
import pytest

from follow import reliability_metrics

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
    out = reliability_metrics.fault_outcome(10.0, 11.0, 20.0, T, cmd_v, cmd_w, detections, commands)
    assert out["stop_latency_s"] == pytest.approx(0.5, abs=0.011)
    assert out["stopped_by"] == "platform"  # the controller never said zero: a watchdog did
    assert out["resumed_after_s"] == pytest.approx(2.0, abs=0.011) and out["recovered"]
    assert out["moving_at_fault"] and out["longest_detection_gap_s"] == pytest.approx(1.6, abs=0.06)


def test_the_controller_stopping_it_and_no_resume():
    cmd_v, cmd_w = _timeline(stop_at=5.3)
    commands = [(t, t >= 5.25) for t in np.arange(0, 20, 0.05)] + [(1.0, True)]  # a zero long before does not count
    out = reliability_metrics.fault_outcome(5.0, 5.5, 20.0, T, cmd_v, cmd_w, np.arange(0, 20, 0.05), commands)
    assert out["stop_latency_s"] == pytest.approx(0.3, abs=0.011) and out["stopped_by"] == "controller"
    assert out["resumed_after_s"] is None and not out["recovered"]


def test_motion_without_detections_is_not_following():
    cmd_v, cmd_w = _timeline(stop_at=5.3, resume_at=7.0)
    detections = np.arange(0, 5.0, 0.05)  # blind after the fault: moving again is not following
    out = reliability_metrics.fault_outcome(5.0, 6.0, 20.0, T, cmd_v, cmd_w, detections)
    assert out["stop_latency_s"] is not None and not out["recovered"]


def test_no_stop_inside_the_window_is_null_even_if_a_later_fault_stops_it():
    cmd_v, cmd_w = _timeline(stop_at=8.5, resume_at=10.0)  # the next fault's stop, at 8.5
    out = reliability_metrics.fault_outcome(3.0, 5.0, 8.0, T, cmd_v, cmd_w, np.arange(0, 20, 0.05))
    assert out["stop_latency_s"] is None and out["stopped_by"] is None
    assert out["recovered"] and out["longest_detection_gap_s"] <= 0.06
    assert reliability_metrics.fault_outcome(3.0, 5.0, 8.0, T, *_timeline(v=0.0), [])["stop_latency_s"] == 0.0


def test_a_turn_on_the_spot_is_not_a_stop():
    cmd_v = np.zeros_like(T)
    cmd_w = np.full_like(T, 0.5)
    out = reliability_metrics.fault_outcome(2.0, 3.0, 20.0, T, cmd_v, cmd_w, np.arange(0, 20, 0.05))
    assert out["stop_latency_s"] is None


def test_memory_summary_counts_growth_of_the_final_process_after_the_start():
    samples = {"perception": [(0.0, 10, 50.0), (5.0, 10, 200.0), (10.0, 10, 210.0), (15.0, 11, 190.0),
                              (20.0, 11, 195.0), (25.0, 11, 196.0)],
               "tracker": [(0.0, 20, 80.0), (10.0, 20, 81.0), (25.0, 20, 83.5)]}
    out = reliability_metrics.memory_summary(samples, start=5.0)
    assert out["perception"] == {"rss_start_mb": 190.0, "rss_end_mb": 196.0, "growth_mb": 6.0,
                                 "growth_after_first_minute_mb": None, "rss_max_mb": 196.0, "samples": 3,
                                 "restarted": True}
    assert out["tracker"]["growth_mb"] == 2.5 and out["tracker"]["rss_start_mb"] == 81.0
    assert not out["tracker"]["restarted"]


def minutes(levels_by_minute: list[list[float]], pid: int = 1) -> list[tuple[float, int, float]]:
    """(wall time, pid, MB) samples every 5 s, minute k's twelve samples cycling through levels_by_minute[k]."""
    return [(60.0 * k + 5.0 * i, pid, levels[i % len(levels)]) for k, levels in enumerate(levels_by_minute) for i in range(12)]


def test_growth_after_first_minute_ignores_single_samples_and_counts_a_step():
    swing = [150.0, 158.0, 149.0, 162.0]  # what a trimmed process's samples do: no trend
    assert reliability_metrics.growth_after_first_minute(minutes([[200.0]] + [swing] * 5)) == 0.0
    # one high sample at the end and one low at the second minute's start: no growth either
    rows = minutes([[200.0]] + [swing] * 5)
    rows[12], rows[-1] = (rows[12][0], 1, 140.0), (rows[-1][0], 1, 170.0)
    assert reliability_metrics.growth_after_first_minute(rows) == 0.0
    # a 12 MB step in the fourth minute stays: it counts whole, the first minute's level does not
    stepped = minutes([[100.0], [150.0], [150.0], [162.0], [162.0]])
    assert reliability_metrics.growth_after_first_minute(stepped) == 12.0
    # a spike in the second minute does not hide a later step
    spiky = minutes([[100.0], [150.0, 150.0, 190.0], [150.0], [153.0]])
    assert reliability_metrics.growth_after_first_minute(spiky) == 3.0
    # under three minutes the windows would overlap: no figure
    assert reliability_metrics.growth_after_first_minute(minutes([[100.0], [150.0], [150.0]])[:-1]) is None
    assert reliability_metrics.growth_after_first_minute([]) is None


def test_memory_summary_gives_the_growth_after_the_first_minute_of_the_final_process():
    samples = {"capture": minutes([[300.0]] * 2, pid=5) + [(r[0] + 120.0, 6, r[2]) for r in minutes([[90.0], [100.0], [100.0], [104.0]], 6)]}
    out = reliability_metrics.memory_summary(samples, start=0.0)["capture"]
    assert out["restarted"] and out["growth_after_first_minute_mb"] == 4.0  # from the restarted process's own first minute


def test_cpu_summary_counts_the_interval_only_and_a_restarted_process_from_its_start():
    samples = {"perception": [(0.0, 10, 1.0), (5.0, 10, 3.0), (10.0, 10, 5.0), (12.0, 11, 0.5), (20.0, 11, 4.5),
                              (25.0, 11, 9.0)],
               "tracker": [(0.0, 20, 0.2), (5.0, 20, 0.4), (20.0, 20, 1.4)],
               "late": [(30.0, 30, 1.0)]}
    out = reliability_metrics.cpu_summary(samples, start=5.0, end=20.0, frames=300, processed={"perception": 150})
    # perception: 5.0 - 3.0 of the first process, then 4.5 of the second from its start; the sample at 25 s is after the end
    assert out["perception"] == {"cpu_s": 6.5, "cores": round(6.5 / 15, 3), "ms_per_frame": round(6500 / 300, 1),
                                 "restarted": True, "ms_per_processed_frame": round(6500 / 150, 1)}
    assert out["tracker"] == {"cpu_s": 1.0, "cores": round(1.0 / 15, 3), "ms_per_frame": round(1000 / 300, 1), "restarted": False}
    assert "late" not in out  # not running in the interval
    assert out["total"]["cpu_s"] == 7.5 and out["total"]["ms_per_frame"] == 25.0


def test_cpu_summary_without_frames_or_time_gives_no_rates():
    out = reliability_metrics.cpu_summary({"capture": [(1.0, 5, 2.0), (1.0, 5, 2.5)]}, 1.0, 1.0, 0, {"capture": 0})
    assert out["capture"]["cpu_s"] == 0.0  # the last sample at the start is the baseline
    assert out["capture"]["cores"] is None and out["capture"]["ms_per_frame"] is None
    assert out["capture"]["ms_per_processed_frame"] is None
