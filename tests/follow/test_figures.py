"""``make figures`` (follow/figures.py): the README blocks it owns, the cells it writes."""
import pytest

from follow import figures

RUN = {"lost": False, "longest_loss_s": 0.12, "following_error_rms_m": 0.444, "range_error_rms_m": 0.0081,
       "perception_fps": 19.7, "latency_ms": {"p50": 48.2, "p95": 83.4, "max": 120.0}}


def test_every_table_has_its_block_in_the_readme():
    text = (figures.REPO / "README.md").read_text()
    for name in figures.FIGURES:
        figures.replace_block(text, name, "x")  # raises when the markers are missing


def test_replace_block_swaps_only_the_named_block():
    text = "a\n<!-- figures:one -->\nold\n<!-- /figures:one -->\nb\n<!-- figures:two -->\nkeep\n<!-- /figures:two -->\n"
    out = figures.replace_block(text, "one", "| new |")
    assert out == "a\n<!-- figures:one -->\n| new |\n<!-- /figures:one -->\nb\n<!-- figures:two -->\nkeep\n<!-- /figures:two -->\n"
    with pytest.raises(ValueError, match="three"):
        figures.replace_block(text, "three", "x")


def test_cells_say_followed_or_lost_and_the_figures():
    assert figures.sim_cell(RUN) == "followed; gap 0.1 s; follow 0.44 m; est 0.008 m; 20 fps; p95 83 ms"
    assert figures.seed_cell({**RUN, "lost": True}) == "**lost**; est 0.008 m; 19.7 fps; 48 / 83 ms"
    missing = {**RUN, "range_error_rms_m": None, "latency_ms": {"p50": None, "p95": None, "max": None}}
    assert figures.sim_cell(missing) == "followed; gap 0.1 s; follow 0.44 m; est - m; 20 fps; p95 - ms"
    assert figures.sim_cell({"failed": "exit 2: boom"}) == "run failed (exit 2: boom)"


def test_markdown_table_and_provenance():
    assert figures.markdown_table(["a", "b"], [["1", "2"]]) == "| a | b |\n|---|---|\n| 1 | 2 |"
    line = figures.provenance("follow sim")
    assert line.startswith("_Made by `make figures` at commit ") and "`follow sim`" in line


def test_controller_design_loop_text():
    loop = {"closed_loop_poles": [[0.9, -0.04], [0.9, 0.04]], "damping": 0.92, "phase_margin_deg": 81.25,
            "bandwidth_rad_s": 2.975}
    assert figures._loop_text(loop) == "poles 0.9000 +- 0.0400i; damping 0.920; PM 81.25 deg; BW 2.975 rad/s"
    assert figures._loop_text({"closed_loop_poles": [[0.8, 0.0]], "damping": 1.0}) == "poles 0.8000"


def test_world_cell_marks_every_missed_target_and_only_those():
    good = {**RUN, "speed_m_s": 1.0, "longest_loss_s": 1.8, "wrong_target_s": 0.0, "range_error_rms_m": 0.08,
            "perception_fps": 16.0, "latency_ms": {"p50": 60.0, "p95": 95.0, "max": 99.0}, "following_error_rms_m": 0.12,
            "min_distance_m": 0.9, "occlusions": [{"start_s": 5.0, "duration_s": 1.2, "reacquired_after_s": 0.4, "observed_after_s": 9.0},
                                                  {"start_s": 29.0, "duration_s": 0.7, "reacquired_after_s": None, "observed_after_s": 0.3}],
            "searches": [{"lost_at_s": 9.0, "found_after_s": 2.5}], "following_error_unobstructed_rms_m": 0.05}
    assert figures.world_cell(good) == ("gap 1.8 s / occl 1.2 s; wrong 0.0 s; est 0.080 m; reacq 0.4 s; 16 fps; "
                                        "p95 95 ms; follow 0.12 m (0.05 m unobstructed); nearest 0.90 m; found in 2.5 s")
    bad = {**good, "longest_loss_s": 2.5, "wrong_target_s": 0.3, "range_error_rms_m": 0.12, "perception_fps": 14.0,
           "latency_ms": {"p50": 90.0, "p95": 130.0, "max": 140.0}, "following_error_rms_m": 0.2, "min_distance_m": 0.7,
           "occlusions": [{"start_s": 5.0, "duration_s": 1.2, "reacquired_after_s": None, "observed_after_s": 9.0}],
           "searches": [{"lost_at_s": 9.0, "found_after_s": None}]}
    cell = figures.world_cell(bad)
    assert cell.count("**") == 2 * 9 and "**reacq never**" in cell and "**search: never found**" in cell
    # the following target is looser above 1 m/s
    assert "**follow" not in figures.world_cell({**good, "speed_m_s": 1.5, "following_error_rms_m": 0.2})
