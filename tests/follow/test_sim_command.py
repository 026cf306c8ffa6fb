"""`follow sim`'s sentences for a person (follow/commands/sim.py human_summary) and its plot
(follow/sim_plot.py) on hand-made summaries and recordings."""
from types import SimpleNamespace

from follow.commands.sim import human_summary
from follow.sim_plot import other_paths, plot_run
from follow.sim_records import PoseSample, Recording, StateSample, TruthSample

SUMMARY = {"scenario": "straight", "speed_m_s": 1.0, "duration_s": 30.0, "controller": "hybrid", "matcher": "sift",
           "world": {"name": "realistic"}, "lost": False, "longest_loss_s": 0.31, "tracker_lost_s": 0.0, "frames": 600,
           "frames_with_detection": 580, "following_error_rms_m": 0.44, "range_error_rms_m": 0.013,
           "bearing_error_rms_deg": 0.9, "orientation_error_rms_deg": 3.1, "wrong_target_s": 0.0, "min_distance_m": 0.92,
           "occlusions": [{"start_s": 4.0, "duration_s": 1.2, "reacquired_after_s": 0.3},
                          {"start_s": 28.0, "duration_s": 2.0, "reacquired_after_s": None}],
           "searches": [{"lost_at_s": 28.5, "found_after_s": None}], "perception_fps": 19.6,
           "latency_ms": {"p50": 48.0, "p95": 83.0, "max": 120.0}}


def test_human_summary_says_followed_errors_occlusions_and_speed():
    text = human_summary(SUMMARY)
    assert text.splitlines()[0] == ("Followed the person: straight at 1 m/s for 30.0 s (hybrid controller, sift matcher, "
                                    "realistic world).")
    assert "Longest time without a detection 0.3 s; the tracker never said lost; 580 of 600 frames detected." in text
    assert "Following error 0.44 m rms" in text and "0.013 m in range, 0.9 deg in bearing" in text
    assert "Occlusions: 2 (1.2 s at 4.0 s, re-acquired after 0.3 s; 2.0 s at 28.0 s, never re-acquired)." in text
    assert "Searched from 28.5 s: gave up or not found." in text
    assert "Perception 19.6 fps; capture to command 48 ms median, 83 ms p95." in text


def test_human_summary_of_a_lost_aborted_run_without_figures():
    lost = {**SUMMARY, "lost": True, "tracker_lost_s": 2.5, "range_error_rms_m": None, "occlusions": [], "searches": [],
            "latency_ms": {"p50": None, "p95": None, "max": None}, "aborted": "perception keeps crashing"}
    text = human_summary(lost)
    assert text.startswith("LOST the person:") and "the tracker said lost for 2.5 s" in text
    assert "n/a in range" in text and "Occlusions: none." in text and text.endswith("ABORTED: perception keeps crashing")


def _truth(t, people):
    return TruthSample(t, t, 2.0 + t, 0.0, 0.0, t, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, people, True, 1.0)


def test_the_plot_draws_the_other_people_and_the_occlusions(tmp_path):
    rec = Recording()
    for k in range(50):
        t = 0.1 * k
        rec.truth.append(_truth(t, ((t, 1.0, 0.0), (5.0 - t, -1.0, 3.1)) if k < 40 else ((t, 1.0, 0.0),)))
        rec.poses.append(PoseSample(t, t + 0.03, k % 7 != 0, 0.0, 1.5, 0.0, 40))
        rec.states.append(StateSample(t + 0.04, t, "tracking", 0.0, 1.5, 0.0, 0.0))
    paths = other_paths(rec.truth)
    assert [p.shape for p in paths] == [(50, 2), (40, 2)]
    assert paths[1][0].tolist() == [5.0, -1.0]
    opts = SimpleNamespace(scenario="straight", speed_m_s=1.0, controller="hybrid", matcher="sift", desired_range_m=1.5)
    path = tmp_path / "run.png"
    plot_run(opts, rec, 0.0, {**SUMMARY, "occlusions": [{"start_s": 1.0, "duration_s": 0.5, "reacquired_after_s": 0.1}]}, path)
    assert path.stat().st_size > 10_000
