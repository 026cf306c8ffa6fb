"""The controller's logic in a kinematic closed loop over the sim's scenarios (kinematic_loop.py:
idealised detector, no rendering): escape is found again, approach keeps the safe distance,
hold holds the distance where the thesis's hybrid trails. Figures printed with -s."""
import pytest

from kinematic_loop import run


@pytest.mark.parametrize("seed", [0, 1])
def test_escape_is_found_again_within_3_s_of_leaving_the_view(seed):
    result = run("escape", 1.0, seed, "hold")
    print("escape hold", result)
    assert result.searches, "the sidestep must take the person out of view (else this tests nothing)"
    assert all(s["found_after_s"] is not None and s["out_of_view_for_s"] <= 3.0 for s in result.searches)
    assert not result.given_up


def test_approach_never_comes_closer_than_the_safe_distance():
    result = run("approach", 1.0, 0, "hold")
    print("approach hold", result)
    assert result.min_distance_m >= 0.8


@pytest.mark.parametrize("scenario", ["straight", "zigzag"])
def test_hold_holds_the_distance_the_hybrid_trails(scenario):
    hold, hybrid = run(scenario, 1.0, 0, "hold", 20.0), run(scenario, 1.0, 0, "hybrid", 20.0)
    print(scenario, "hold", hold.range_error_rms_m, "hybrid", hybrid.range_error_rms_m)
    assert hold.range_error_rms_m <= 0.15 < hybrid.range_error_rms_m
