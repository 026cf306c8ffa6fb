"""The search state machine: following -> searching (look, sweep, turn in place) -> given up."""
import math

import msgspec
import numpy as np
import pytest

from services.controller.search import (TREND_SIGNIFICANCE, BearingTrend, Search, SearchConfig, bearing_rate, bearing_sigma,
                                        look_offsets)

# (the first side by the bearing's rate and the residual only: toward_axis_beyond_rad pi; the
# first-side tests below set their own)
CONFIG = SearchConfig(give_up_after_s=5.0, look_s=1.0, sweep_half_width_rad=math.radians(40),
                      pan_reach_rad=math.radians(150), turn_rate_rad_s=0.8,
                      look_step_rad=math.radians(20), toward_axis_beyond_rad=math.pi)
PAN_SPEED = math.radians(80)  # the PTU's slew speed the looks are timed by


def test_look_offsets_go_out_and_back_either_side_a_step_apart_through_the_middle_once():
    deg = math.radians
    # the way back from one side goes on to the other: the searched bearing is looked at once
    # per cycle, at its start (the camera passes it on the way)
    assert look_offsets(deg(40), deg(20)) == pytest.approx([0, deg(20), deg(40), deg(20), -deg(20), -deg(40), -deg(20)])
    # evenly spaced, at most a step apart: 30 deg in two looks of 15
    assert look_offsets(deg(30), deg(20)) == pytest.approx([0, deg(15), deg(30), deg(15), -deg(15), -deg(30), -deg(15)])
    assert look_offsets(deg(40), deg(40)) == pytest.approx([0, deg(40), -deg(40)])
    assert look_offsets(deg(5), deg(20)) == pytest.approx([0, deg(5), -deg(5)])
    assert look_offsets(0.0, deg(20)) == [0.0]


def holds(pans, dt):
    """(pan, how long it was held) of each run of equal pans, in order."""
    out = []
    for pan in pans:
        if out and abs(out[-1][0] - pan) < 1e-12:
            out[-1][1] += dt
        else:
            out.append([pan, dt])
    return out


def test_no_search_before_a_target_was_ever_followed():
    search = Search(CONFIG, PAN_SPEED)
    step = search.step("lost", None, 3.0, 0.0)
    assert (step.state, step.pan_rad, step.omega_rad_s) == ("following", None, 0.0)


def test_loss_looks_at_the_predicted_bearing_then_sweeps_then_gives_up():
    search = Search(CONFIG, PAN_SPEED)
    assert search.step("tracking", None, 0.05, 0.0).state == "following"
    first = search.step("lost", math.radians(30), 3.0, 1.0)
    assert first.state == "searching" and first.changed and first.since == 1.0
    assert first.pan_rad == pytest.approx(math.radians(30)) and first.omega_rad_s == 0.0
    assert search.step("lost", math.radians(32), 3.0, 1.9).pan_rad == pytest.approx(math.radians(32))  # still looking
    # then it steps and stares 20 deg at a time, 40 deg either side: each look held for its move
    # at 80 deg/s and look_s (1 s); it stands still in between, never sweeping through
    pans = [search.step("lost", math.radians(32), 3.0, 2.0 + k * 0.05).pan_rad for k in range(78)]
    looks = holds(pans, 0.05)
    assert [round(math.degrees(p)) for p, _ in looks] == [32, 52, 72, 52]  # (the first look ends at 2 s)
    assert all(held == pytest.approx(1.25, abs=0.06) for _, held in looks[1:3])  # 20 deg / 80 deg/s + 1 s
    assert search.step("lost", math.radians(32), 3.0, 5.9).state == "searching"
    gone = search.step("lost", math.radians(32), 3.0, 6.1)
    assert gone.state == "given_up" and gone.changed and gone.pan_rad is None and gone.omega_rad_s == 0.0
    assert search.step("lost", None, 3.0, 20.0).state == "given_up"  # stays given up ...
    back = search.step("tracking", None, 0.05, 21.0)  # ... until a (consistent) detection
    assert back.state == "following" and back.changed


def test_a_bearing_beyond_the_ptus_reach_turns_the_platform_in_place_toward_it():
    search = Search(CONFIG, PAN_SPEED)
    search.step("tracking", None, 0.05, 0.0)
    step = search.step("lost", math.radians(-170), 3.0, 0.5)
    assert step.pan_rad == pytest.approx(math.radians(-150)) and step.omega_rad_s == pytest.approx(-0.8)
    # the platform turned: the (odometry-compensated) bearing is within reach now
    step = search.step("lost", math.radians(-120), 3.0, 1.2)
    assert step.omega_rad_s == 0.0 and step.pan_rad == pytest.approx(math.radians(-120))


def test_re_detection_ends_the_search_and_blind_or_stale_change_nothing():
    search = Search(CONFIG, PAN_SPEED)
    search.step("tracking", None, 0.05, 0.0)
    search.step("lost", 0.5, 3.0, 1.0)
    assert search.step("blind", None, 0.5, 2.0).state == "searching"
    assert search.step(None, None, None, 3.0).state == "searching"  # stale
    assert search.step("lost", None, 3.0, 3.5).bearing_rad == 0.5  # the last prediction is kept
    assert search.step("tracking", None, 0.05, 4.0).state == "following"


def test_a_coasting_track_counts_as_followed_and_ends_a_search():
    search = Search(CONFIG, PAN_SPEED)
    search.step("predicting", None, 0.1, 0.0)  # the loop ticked only between fusions
    assert search.step("lost", 0.3, 3.0, 1.0).state == "searching"
    assert search.step("predicting", None, 0.1, 2.0).state == "following"  # re-initialised after the loss


def test_a_track_that_only_coasts_for_search_after_s_is_searched_while_the_tracker_predicts():
    search = Search(SearchConfig(search_after_s=1.0, look_s=0.3))
    search.step("tracking", None, 0.05, 0.0)
    assert search.step("predicting", 0.4, 0.9, 0.9).state == "following"  # a short gap: follow the prediction
    step = search.step("predicting", 0.4, 1.1, 1.1)
    assert step.state == "searching" and step.changed and step.pan_rad == pytest.approx(0.4)
    assert search.step("predicting", 0.5, 1.5, 1.5).state == "searching"  # the same coasting track
    assert search.step("lost", 0.6, 3.0, 2.0).state == "searching"  # the tracker's own timeout changes nothing
    assert search.step("tracking", None, 0.05, 2.5).state == "following"  # a fused detection ends it
    assert search.step("predicting", None, 0.5, 3.0).state == "following"  # 0.5 s since it: no new search


def test_how_long_the_track_coasted_is_the_trackers_own_clock():
    search = Search(SearchConfig(search_after_s=1.0))
    # A loaded machine: every state says predicting (fused more than 1.5 frame intervals after
    # the capture), but the tracker fuses all the time: no search, however long.
    for k in range(100):
        assert search.step("predicting", 0.1, 0.2, k * 0.05).state == "following"
    # The tracker was killed (stale states) and restarted: its fresh track says predicting at
    # once; the controller's memory of the track before the restart starts nothing.
    assert search.step(None, None, None, 5.5).state == "following"
    assert search.step("predicting", 0.1, 0.15, 7.0).state == "following"
    assert search.step("predicting", 0.1, 1.05, 7.9).state == "searching"  # now it coasts for real
    # a fused measurement ends a search however its state is labelled
    assert search.step("predicting", 0.1, 0.2, 8.2).state == "following"
    assert search.step("predicting", 0.1, -1.0, 8.3).state == "searching"  # never fused: no live track


def test_a_search_holds_the_bearing_while_nothing_looks_at_the_frames():
    search = Search(SearchConfig(give_up_after_s=10.0, look_s=1.0, sweep_half_width_rad=math.radians(40),
                                 look_step_rad=math.radians(20)), PAN_SPEED)
    search.step("tracking", 0.2, 0.05, 0.0)  # the last known bearing: a tracked one
    assert search.step("lost", None, 3.0, 0.1).pan_rad == pytest.approx(0.2)  # perception died: searching there
    # blind (no pose message) and stale (no tracker): the PTU holds the bearing, it does not sweep
    for k in range(40):
        status = "blind" if k < 20 else None
        step = search.step(status, None, None, 0.2 + 0.1 * k)
        assert step.state == "searching" and step.pan_rad == pytest.approx(0.2) and step.since == 0.1
    # poses again after 4.1 s (the restarted service): the look at the bearing starts over, then the sweep
    assert search.step("lost", None, 6.0, 4.2).pan_rad == pytest.approx(0.2)
    assert search.step("lost", None, 6.0, 5.1).pan_rad == pytest.approx(0.2)  # within look_s of 4.1
    # the next look: toward the robot's axis (the bearing, 11 deg, is beyond toward_axis_beyond_rad)
    assert search.step("lost", None, 6.0, 5.35).pan_rad == pytest.approx(0.2 - math.radians(20), abs=1e-6)
    assert search.step("lost", None, 6.0, 10.0).state == "searching"
    assert search.step("lost", None, 6.0, 10.2).state == "given_up"  # give_up_after_s counts from the loss


def test_config_validation():
    with pytest.raises(ValueError):
        SearchConfig(give_up_after_s=0.0).validate()
    with pytest.raises(ValueError):
        SearchConfig(look_step_rad=0.0).validate()
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(ValueError):
            SearchConfig(min_sweep_half_width_rad=bad).validate()
    with pytest.raises(ValueError):
        Search(SearchConfig(), math.nan)  # the PTU's speed times the looks


def test_the_search_drives_on_toward_the_prediction_only_in_its_first_pursue_s():
    search = Search(SearchConfig(pursue_s=2.0, give_up_after_s=10.0))
    search.step("tracking", None, 0.05, 0.0)
    assert not search.step("tracking", None, 0.05, 0.5).pursue  # following: the loop follows anyway
    steps = {t: search.step("lost", 0.2, 3.0, t) for t in (1.0, 2.0, 3.0, 3.1, 8.0)}
    assert [steps[t].pursue for t in (1.0, 2.0, 3.0, 3.1, 8.0)] == [True, True, True, False, False]
    assert not Search(SearchConfig(pursue_s=0.0)).step("lost", 0.2, 3.0, 1.0).pursue
    with pytest.raises(ValueError):
        SearchConfig(pursue_s=-1.0).validate()


def test_the_search_drives_on_toward_a_prediction_beyond_pursue_beyond_m_until_it_gives_up():
    search = Search(SearchConfig(pursue_beyond_m=2.5, give_up_after_s=10.0))
    search.step("tracking", None, 0.05, 0.0)
    assert not search.step("lost", 0.2, 3.0, 1.0, predicted_range_m=2.0).pursue  # near: stand and look
    assert search.step("lost", 0.2, 3.0, 2.0, predicted_range_m=3.0).pursue  # walking out of recognition range
    assert not search.step("lost", 0.2, 3.0, 3.0).pursue  # no range known: stand
    assert not search.step("lost", 0.2, 3.0, 12.0, predicted_range_m=3.0).pursue  # given up: stands
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError):
            SearchConfig(pursue_beyond_m=bad).validate()


def test_bearing_sigma_to_first_order():
    # 0.2 m lateral standard deviation at 2 m ahead: 0.1 rad; 0.3 m along tz for a target at 90 deg: 0.15 rad
    assert bearing_sigma(0.0, 2.0, [0.04, 0, 0, 0, 0.09, 0, 0, 0, 0]) == pytest.approx(0.1)
    assert bearing_sigma(-2.0, 0.0, [0.04, 0, 0, 0, 0.09, 0, 0, 0, 0]) == pytest.approx(0.15)
    # a range-only uncertainty does not move the bearing
    assert bearing_sigma(0.0, 2.0, [0, 0, 0, 0, 1.0, 0, 0, 0, 0]) == pytest.approx(0.0)
    assert bearing_sigma(0.0, 0.0, [1.0] * 9) is None


def test_the_sweep_opens_only_as_far_as_the_prediction_is_uncertain_beyond_the_view():
    config = SearchConfig(look_s=0.2, sweep_half_width_rad=math.radians(45),
                          view_half_width_rad=math.radians(20), sweep_sigmas=2.0)
    search = Search(config)
    search.step("tracking", None, 0.05, 0.0)
    # a fresh prediction (2 sigma = 10 deg, inside the view): after the look at it the looks go
    # min_sweep_half_width_rad (11.5 deg) either side, which keeps it in perception's centre window
    pans = [search.step("lost", 0.3, 3.0, 1.0 + k * 0.05, math.radians(5)).pan_rad for k in range(40)]
    assert pans[:4] == pytest.approx([0.3] * 4)
    assert max(pans) == pytest.approx(0.3 + math.radians(11.5)) and min(pans) == pytest.approx(0.3 - math.radians(11.5))
    # with no such floor the PTU holds the predicted bearing
    search = Search(msgspec.structs.replace(config, min_sweep_half_width_rad=0.0))
    search.step("tracking", None, 0.05, 0.0)
    pans = [search.step("lost", 0.3, 3.0, 1.0 + k * 0.05, math.radians(5)).pan_rad for k in range(40)]
    assert pans == pytest.approx([0.3] * 40)
    # the uncertainty grows to 2 sigma = 50 deg: the looks cover the 30 deg beyond the view, either side
    pans = [search.step("lost", 0.3, 3.0, 3.0 + k * 0.05, math.radians(25)).pan_rad for k in range(100)]
    assert max(pans) == pytest.approx(0.3 + math.radians(30), abs=1e-9)
    assert min(pans) == pytest.approx(0.3 - math.radians(30), abs=1e-9)
    assert all(held >= 0.2 for _, held in holds(pans, 0.05)[:-1])  # each look holds still
    # very uncertain: never wider than sweep_half_width_rad
    search = Search(config)
    search.step("tracking", None, 0.05, 0.0)
    pans = [search.step("lost", 0.3, 3.0, 1.0 + k * 0.05, math.radians(80)).pan_rad for k in range(100)]
    assert max(pans) == pytest.approx(0.3 + math.radians(45), abs=1e-9)


def test_bearing_rate_and_the_sweep_goes_first_the_way_the_person_was_moving():
    # 2 m ahead, walking right at 1 m/s: the bearing (positive left) falls at 0.5 rad/s
    assert bearing_rate(0.0, 2.0, 1.0, 0.0) == pytest.approx(-0.5)
    assert bearing_rate(0.0, 2.0, 0.0, 1.0) == pytest.approx(0.0)  # straight away: no bearing change
    assert bearing_rate(0.0, 0.0, 1.0, 1.0) == 0.0
    config = SearchConfig(look_s=0.2, sweep_half_width_rad=math.radians(60), view_half_width_rad=0.0,
                          look_step_rad=math.radians(20))
    for rate, side in ((-0.5, -1), (0.5, 1), (0.0, 1)):
        search = Search(config)
        search.step("tracking", None, 0.05, 0.0)
        pans = [search.step("lost", 0.0, 3.0, 1.0 + k * 0.05, None, rate).pan_rad for k in range(12)]
        assert side * pans[-1] == pytest.approx(math.radians(20))  # the first look after the bearing: on that side


def test_bearing_trend_is_the_slope_of_the_last_detections_bearings():
    trend = BearingTrend(window_s=0.5)
    assert trend.rate(0.0) is None
    trend.add(0.0, 0.1)
    assert trend.rate(0.0) is None  # one detection: no trend
    for k in range(1, 8):  # leaving the view to the left at 0.4 rad/s
        trend.add(0.1 * k, 0.1 + 0.04 * k)
    assert trend.rate(0.75) == pytest.approx(0.4)
    assert trend.rate(0.7 + 1.6) is None  # the newest is older than 3 windows: an old track's
    trend.add(0.7, 5.0)  # not newer than the last: ignored
    trend.add(0.8, math.nan)
    assert trend.rate(0.8) == pytest.approx(0.4)
    trend.add(2.0, -0.3)  # a second later: only this one within the window
    assert trend.rate(2.0) is None
    two = BearingTrend(window_s=0.5)
    two.add(0.0, 0.0)
    two.add(0.1, 0.05)
    assert two.rate(0.1) is None  # two points: a slope without a residual to judge it by


def test_a_bearing_trend_within_its_noise_gives_no_side():
    """The sway and the detections' noise make a slope of a few detections: its sign counts
    only when the slope is beyond TREND_SIGNIFICANCE standard errors (the search takes the
    tracker's side otherwise)."""
    rng = np.random.default_rng(0)
    noise = [float(x) for x in rng.normal(0.0, 0.02, 6)]  # 1.1 deg of scatter, no motion
    still = BearingTrend(window_s=0.5)
    leaving = BearingTrend(window_s=0.5)
    for k, e in enumerate(noise):
        still.add(0.08 * k, 0.1 + e)
        leaving.add(0.08 * k, 0.1 + 0.8 * 0.08 * k + e)  # leaving to the left at 0.8 rad/s
    t = np.arange(6) * 0.08
    slope, intercept = np.polyfit(t, 0.1 + np.asarray(noise), 1)
    residual = 0.1 + np.asarray(noise) - (slope * t + intercept)
    se = math.sqrt(float(residual @ residual) / 4 / float(np.sum((t - t.mean()) ** 2)))
    assert abs(slope) <= TREND_SIGNIFICANCE * se  # (this seed's scatter is not a trend ...)
    assert still.rate(0.45) is None  # ... and gives no side
    assert leaving.rate(0.45) == pytest.approx(0.8 + slope)  # a real one does, noise and all


def test_the_first_side_is_the_bearings_rate_when_the_search_starts():
    """The search looks at the prediction, then first on the side the bearing was moving to when
    the search began (the measured trend then: it may be gone by the end of that look, and an
    unknown rate later does not change the side)."""
    config = SearchConfig(search_after_s=1.0, look_s=0.3, sweep_half_width_rad=math.radians(40),
                          look_step_rad=math.radians(40), view_half_width_rad=0.0)
    for rate, side in ((-0.8, -1.0), (0.8, 1.0)):
        search = Search(config, PAN_SPEED)
        search.step("tracking", 0.1, 0.05, 0.0)
        first = search.step("predicting", 0.1, 1.1, 1.1, None, rate)
        assert first.state == "searching" and first.pan_rad == pytest.approx(0.1)  # the prediction first
        pans = [search.step("predicting", 0.1, 1.1 + 0.05 * k, 1.1 + 0.05 * k, None, 0.0).pan_rad for k in range(1, 60)]
        looks = holds([first.pan_rad] + pans, 0.05)
        assert [round(math.degrees(p)) for p, _ in looks[:4]] == [round(math.degrees(0.1 + side * a)) for a in
                                                                  (0.0, math.radians(40), -math.radians(40), 0.0)]
        assert looks[1][1] == pytest.approx(math.radians(40) / PAN_SPEED + 0.3, abs=0.06)  # its move and look_s


def test_the_first_side_is_the_last_detections_side_of_the_prediction_before_the_trend():
    """The tracker's bearing residual (the last detection less the estimate) decides the first
    side when there is one, against the trend; without one (0) the trend decides as before."""
    config = SearchConfig(search_after_s=1.0, look_s=0.3, sweep_half_width_rad=math.radians(40),
                          look_step_rad=math.radians(40), view_half_width_rad=0.0)
    for residual, rate, side in ((-0.05, 0.8, -1.0), (0.05, -0.8, 1.0), (0.0, -0.8, -1.0), (0.0, 0.8, 1.0)):
        search = Search(config, PAN_SPEED)
        search.step("tracking", 0.1, 0.05, 0.0)
        first = search.step("predicting", 0.1, 1.1, 1.1, None, rate, None, residual)
        assert first.state == "searching" and first.pan_rad == pytest.approx(0.1)  # the prediction first
        pans = [search.step("predicting", 0.1, 1.1 + 0.05 * k, 1.1 + 0.05 * k, None, 0.0, None, 0.0).pan_rad
                for k in range(1, 60)]
        looks = holds([first.pan_rad] + pans, 0.05)
        assert [round(math.degrees(p)) for p, _ in looks[:4]] == [round(math.degrees(0.1 + side * a)) for a in
                                                                  (0.0, math.radians(40), -math.radians(40), 0.0)]


def test_a_look_that_widens_on_the_way_holds_look_s_after_the_ptu_got_there():
    """The looks open out as the coasted prediction's uncertainty grows: a look that widens while
    the PTU slews to it still holds look_s once the PTU (at pan_speed) reached its final angle,
    rather than ending on the time its first, narrower move took."""
    config = SearchConfig(look_s=0.3, sweep_half_width_rad=math.radians(40), look_step_rad=math.radians(40),
                          view_half_width_rad=0.0, sweep_sigmas=1.0)
    search = Search(config, PAN_SPEED)
    search.step("tracking", 0.0, 0.05, 0.0)
    dt, pans = 0.01, []
    for k in range(200):  # sigma grows 10 -> 40 deg over the first 0.75 s, at 40 deg/s (the PTU: 80)
        t = 1.0 + k * dt
        sigma = math.radians(min(10.0 + 40.0 * (t - 1.0), 40.0))
        pans.append(search.step("lost", 0.0, 3.0, t, sigma, 0.5).pan_rad)
    looks = holds(pans, dt)
    assert looks[0][0] == 0.0 and looks[0][1] == pytest.approx(0.3, abs=0.02)  # the prediction
    widening = [p for p in pans if p > 0]
    assert max(widening) == pytest.approx(math.radians(40))
    # the side look: from when it began (1.3 s) until the PTU, slewing at 80 deg/s toward an angle
    # that grew to 40 deg, got there (0.5 s), and look_s more
    side = sum(dt for p in pans if p > 0)
    assert side == pytest.approx(0.5 + 0.3, abs=0.03)


def test_the_first_side_is_toward_the_robots_axis_when_the_prediction_lies_off_it():
    """A prediction more than toward_axis_beyond_rad off the robot's forward axis: the first side
    looks back toward the axis (the robot turns to keep the person ahead: a prediction run off to
    one side has mostly run past them), whatever the residual and the trend say; within it, the
    residual decides, as before."""
    config = SearchConfig(search_after_s=1.0, look_s=0.3, sweep_half_width_rad=math.radians(40),
                          look_step_rad=math.radians(40), view_half_width_rad=0.0,
                          toward_axis_beyond_rad=math.radians(10))
    for bearing, residual, side in ((0.6, 0.05, -1.0), (-0.6, -0.05, 1.0), (0.3, 0.0, -1.0), (0.1, 0.05, 1.0),
                                    (-0.1, -0.05, -1.0)):
        search = Search(config, PAN_SPEED)
        search.step("tracking", bearing, 0.05, 0.0)
        first = search.step("predicting", bearing, 1.1, 1.1, None, 0.8 * math.copysign(1.0, residual or bearing), None, residual)
        assert first.state == "searching" and first.pan_rad == pytest.approx(bearing)  # the prediction first
        pans = [search.step("predicting", bearing, 1.1 + 0.05 * k, 1.1 + 0.05 * k, None, 0.0, None, 0.0).pan_rad
                for k in range(1, 30)]
        looks = holds([first.pan_rad] + pans, 0.05)
        assert looks[1][0] == pytest.approx(bearing + side * math.radians(40)), (bearing, residual)
    with pytest.raises(ValueError):
        SearchConfig(toward_axis_beyond_rad=-0.1).validate()
