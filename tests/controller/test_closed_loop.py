"""The controller's logic in a kinematic closed loop over the sim's scenarios (kinematic_loop.py:
idealised detector, no rendering): escape is found again, approach keeps the safe distance,
hold holds the distance where the thesis's hybrid trails. Figures printed with -s."""
import pytest

from kinematic_loop import run


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_escape_is_found_again_after_every_sidestep(seed):
    """Every sidestep out of view is found again. Within 3 s (#14's target) when the search's
    first side is right: the last detection's side of the prediction (the tracker's bearing
    residual; a sidestep outruns the track), else the bearing's trend. Session 16, with the
    residual first: 7 of the 8 searches over seeds 0-3 within 2.15 s of leaving the view,
    seed 1's first after 3.55 s; with the trend first (session 12) 5 of 8 within 3 s, the
    others 3.55-3.65 s (a sidestep the camera blurs from its first step leaves no trend)."""
    result = run("escape", 1.0, seed, "hold")
    print("escape hold", result)
    assert len(result.searches) >= 2, "the sidesteps must take the person out of view (else this tests nothing)"
    assert all(s["found_after_s"] is not None and s["out_of_view_for_s"] <= 5.0 for s in result.searches)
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
