"""The tracker's behaviour: convergence, gaps, loss, gating, bad input."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.tracker.ekf import UNMEASURED_INITIAL_PHI_VARIANCE, Tracker, TrackerConfig
from services.tracker.models import PoseSample
from shared import config as configlib

MODELS = ("thesis", "ctrv")


def feed_straight(tracker, n=24, rate=12.0, tz=1.5, speed=0.0, t0=100.0):
    """A target ahead of a standing robot, receding at ``speed`` (m/s)."""
    rng = np.random.default_rng(0)
    for k in range(n):
        t = t0 + k / rate
        tracker.add_odometry(t, 0.0, 0.0, 0.0)
        tracker.update(PoseSample(t, rng.normal(0, 0.02), tz + speed * (t - t0) + rng.normal(0, 0.02), rng.normal(0, 0.02), 0.3))
    return t0 + (n - 1) / rate


def test_tracking_is_counted_from_a_measurements_arrival_not_its_capture():
    """A pipeline latency of 0.2 s (more than 1.5 frame intervals at 12 Hz) is no gap: a track
    fused at every frame reads ``tracking``; it reads ``predicting`` once no measurement has
    arrived for 1.5 frame intervals."""
    tracker = Tracker(TrackerConfig())
    for k in range(24):
        t = 100.0 + k / 12.0
        tracker.add_odometry(t, 0.0, 0.0, 0.0)
        assert tracker.update(PoseSample(t, 0.0, 1.5, 0.0, 0.3), arrived=t + 0.2) in ("init", "fused")
        assert tracker.estimate(t + 0.2).status == "tracking"
    arrived = 100.0 + 23 / 12.0 + 0.2
    assert tracker.estimate(arrived + 1.0 / 12.0).status == "tracking"
    assert tracker.estimate(arrived + 2.0 / 12.0).status == "predicting"
    # a measurement fused without an arrival time arrived at its capture: the old reading
    late = Tracker(TrackerConfig())
    late.update(PoseSample(100.0, 0.0, 1.5, 0.0, 0.3))
    assert late.estimate(100.2).status == "predicting"


@pytest.mark.parametrize("model", MODELS)
def test_converges_and_predicts_through_a_short_gap_then_is_lost(model):
    tracker = Tracker(TrackerConfig(model=model, lost_after_s=1.0))
    t_last = feed_straight(tracker, speed=0.5)
    est = tracker.estimate(t_last)
    assert est.status == "tracking"
    assert est.tz == pytest.approx(1.5 + 0.5 * (t_last - 100.0), abs=0.08)
    # 0.4 s without detections: still a state, predicting forward (the target recedes)
    gap = tracker.estimate(t_last + 0.4)
    assert gap.status == "predicting"
    assert gap.tz > est.tz
    assert np.all(np.isfinite(gap.covariance)) and np.trace(gap.covariance) > np.trace(est.covariance)
    assert tracker.estimate(t_last + 1.5).status == "lost"


def test_ctrv_estimates_the_targets_ground_speed():
    tracker = Tracker(TrackerConfig(model="ctrv"))
    t_last = feed_straight(tracker, n=48, speed=0.8)
    est = tracker.estimate(t_last)
    assert est.vz == pytest.approx(0.8, abs=0.15) and abs(est.vx) < 0.15 and abs(est.omega) < 0.3


def test_ctrv_compensates_the_robots_own_motion():
    """The robot drives at 1 m/s towards a standing target: odometry explains the change."""
    tracker = Tracker(TrackerConfig(model="ctrv"))
    for k in range(36):
        t = k / 12
        tracker.add_odometry(t, 1.0 * t, 0.0, 0.0, 1.0, 0.0)
        tracker.update(PoseSample(t, 0.0, 4.0 - 1.0 * t, 0.0, 0.3))
    est = tracker.estimate(35 / 12 + 0.25)  # predicted 0.25 s ahead: the robot kept driving
    assert abs(est.vz) < 0.1  # the target itself stands still
    assert est.tz == pytest.approx(4.0 - (35 / 12 + 0.25), abs=0.05)


@pytest.mark.parametrize("model", MODELS)
def test_gate_rejects_a_wild_measurement_and_resets_after_several(model):
    tracker = Tracker(TrackerConfig(model=model, max_gated=3))
    t = feed_straight(tracker)
    assert tracker.update(PoseSample(t + 0.08, 2.0, 4.0, 1.0, 0.3)) == "gated"
    assert tracker.estimate(t + 0.08).tz == pytest.approx(1.5, abs=0.1)
    assert tracker.counters.gated == 1
    # the target really is elsewhere now: after max_gated rejections the filter re-initialises
    verdicts = [tracker.update(PoseSample(t + 0.08 * (i + 2), 2.0, 4.0, 1.0, 0.3)) for i in range(2)]
    assert verdicts == ["gated", "reset"]
    assert tracker.estimate(t + 0.25).tz == pytest.approx(4.0, abs=0.05)


@pytest.mark.parametrize("model", MODELS + ("imm",))
def test_the_bearing_residual_is_the_last_detections_side_of_the_track_fused_or_not(model):
    """bearing_residual: the detection's bearing less the estimate's at its capture, for every
    detection the tracker looks at (fused, gated, refused after a loss), kept through a
    re-initialisation (the search after it needs it), cleared by reset()."""
    tracker = Tracker(TrackerConfig(model=model, max_gated=3))
    assert tracker.bearing_residual == 0.0
    t = feed_straight(tracker)  # straight ahead at 1.5 m
    prior = tracker.estimate(t + 0.08)
    assert tracker.update(PoseSample(t + 0.08, -0.15, 1.5, 0.0, 0.3)) == "fused"  # 0.15 m left: bearing +5.7 deg
    assert tracker.bearing_residual == pytest.approx(math.atan2(0.15, 1.5) - math.atan2(-prior.tx, prior.tz), abs=1e-9)
    assert tracker.bearing_residual > 0.0
    assert tracker.update(PoseSample(t + 0.16, 2.0, 4.0, 1.0, 0.3)) == "gated"  # far right
    assert tracker.bearing_residual < -0.3
    tracker.update(PoseSample(t + 0.24, 2.0, 4.0, 1.0, 0.3))
    assert tracker.update(PoseSample(t + 0.32, 2.0, 4.0, 1.0, 0.3)) == "reset"
    assert tracker.bearing_residual < -0.3  # the re-initialised track does not erase it
    tracker.reset()
    assert tracker.bearing_residual == 0.0


@pytest.mark.parametrize("model", MODELS + ("imm",))
def test_a_detection_without_a_measured_phi_moves_the_position_not_the_heading(model):
    """A passer-by hides half of the print: its detections place the target but their phi is
    30 deg off (PoseSample.phi_measured False). The position is fused as with phi measured;
    the phi they carry changes nothing (as if it were the right one), where measured it turns
    the estimate by degrees."""
    def fuse(phi_deg, measured):
        tracker = Tracker(TrackerConfig(model=model))
        t = feed_straight(tracker)
        for k in range(1, 4):
            tracker.add_odometry(t + k / 12.0, 0.0, 0.0, 0.0)
            sample = PoseSample(t + k / 12.0, 0.0, 1.6, math.radians(phi_deg), 0.3, phi_measured=measured)
            assert tracker.update(sample) == "fused"
        est = tracker.estimate(t + 3 / 12.0)
        return np.array([est.tx, est.tz]), math.degrees(est.phi)

    (hidden, hidden_phi), (right, right_phi) = fuse(30.0, False), fuse(0.0, False)
    (kept, kept_phi), (wrong, wrong_phi) = fuse(0.0, True), fuse(30.0, True)
    assert np.allclose(hidden, kept, atol=0.02) and hidden[1] > 1.55  # the position fused, toward the samples
    assert np.allclose(hidden, right) and abs(hidden_phi - right_phi) < 0.01, (hidden_phi, right_phi)
    assert abs(wrong_phi - kept_phi) > 5.0, (wrong_phi, kept_phi)


@pytest.mark.parametrize("model", ["ctrv", "imm"])
@pytest.mark.parametrize("measured_after", [True, False])
def test_a_track_started_without_a_measured_phi_takes_its_heading_from_what_follows(model, measured_after):
    """A track starts on a print half seen (its phi read 60 deg off, PoseSample.phi_measured
    False); the person then walks straight away at 1 m/s for a second, seen with their phi
    measured, or again by position only. The start's phi is a guess with a uniform heading's
    variance: the walking direction and the prediction a second on follow the walk (with the
    measured phi's variance instead the velocity still pointed 20 deg off and the prediction
    went 0.7 m sideways)."""
    tracker = Tracker(TrackerConfig(model=model))
    tracker.add_odometry(0.0, 0.0, 0.0, 0.0)
    assert tracker.update(PoseSample(0.0, 0.0, 2.0, math.radians(60.0), 0.3, phi_measured=False)) == "init"
    assert tracker.estimate(0.0).covariance[2, 2] > 1.0  # rad^2: no heading known
    for k in range(1, 13):
        t = k / 12.0
        tracker.add_odometry(t, 0.0, 0.0, 0.0)
        assert tracker.update(PoseSample(t, 0.0, 2.0 + t, 0.0, 0.3, phi_measured=measured_after)) == "fused"
    walk = tracker.estimate(1.0)
    assert abs(math.degrees(math.atan2(walk.vx, walk.vz))) < 5.0, (walk.vx, walk.vz)
    ahead = tracker.estimate(2.0)
    assert abs(ahead.tx) < 0.15 and ahead.tz == pytest.approx(4.0, abs=0.15), (ahead.tx, ahead.tz)


def test_a_track_started_on_a_measured_phi_keeps_its_variance():
    """Only a guessed phi starts wide: a measured one starts with the measurement's sigma."""
    tracker = Tracker(TrackerConfig(model="thesis"))
    tracker.update(PoseSample(0.0, 0.0, 2.0, 0.3, 0.3))
    assert tracker.estimate(0.0).covariance[2, 2] == pytest.approx(TrackerConfig().sigma()[2] ** 2)
    guessed = Tracker(TrackerConfig(model="thesis"))
    guessed.update(PoseSample(0.0, 0.0, 2.0, 0.3, 0.3, phi_measured=False))
    assert guessed.estimate(0.0).covariance[2, 2] == pytest.approx(UNMEASURED_INITIAL_PHI_VARIANCE)


@pytest.mark.parametrize("model", MODELS)
def test_bad_input_is_refused_never_fused(model):
    tracker = Tracker(TrackerConfig(model=model))
    t = feed_straight(tracker)
    before = tracker.estimate(t)
    assert tracker.update(PoseSample(t + 0.1, math.nan, 1.0, 0.0)) == "refused"
    assert tracker.update(PoseSample(t + 0.1, 0.0, math.inf, 0.0)) == "refused"
    assert tracker.update(PoseSample(t + 0.1, 0.0, 1e30, 0.0)) == "refused"  # absurdly far
    assert tracker.update(PoseSample(t - 1.0, 0.0, 1.5, 0.0)) == "refused"  # time going backwards
    assert tracker.update(PoseSample(t, 0.0, 1.5, 0.0)) == "refused"  # a duplicate
    assert tracker.update(PoseSample(t + 1.0, 0.0, 1.5, 0.0), arrived=t + 0.4) == "refused"  # from the future
    assert not tracker.add_odometry(math.nan, 0, 0, 0)
    assert not tracker.add_odometry(t - 5.0, 0, 0, 0)  # odometry going backwards
    assert tracker.counters.refused == 8
    assert tracker.estimate(t).tz == pytest.approx(before.tz)
    assert tracker.estimate(math.nan).status == "lost"


@pytest.mark.parametrize("model", MODELS)
def test_a_person_behind_the_base_is_tracked(model):
    """The samples are in the base-aligned frame: a person seen with the PTU turned past 90 deg
    (a corner turned while the robot drove on) lies behind the base, tz < 0, in front of the
    camera. Refusing them as "behind the camera" (before session 17) lost 7 of 253 recorded
    realistic runs for good, the person detected 4-41 times in plain view and never fused."""
    tracker = Tracker(TrackerConfig(model=model, back_facing_max_rad=0.0))
    rng = np.random.default_rng(1)
    verdicts = []
    for k in range(36):  # 2 m behind and to the right, walking away at 0.6 m/s
        t = 100.0 + k / 12.0
        tracker.add_odometry(t, 0.0, 0.0, 0.0)
        sample = PoseSample(t, 0.8 + rng.normal(0, 0.02), -2.0 - 0.6 * (t - 100.0) + rng.normal(0, 0.02), 0.0, 0.3,
                            phi_measured=False)
        verdicts.append(tracker.update(sample))
    assert verdicts[0] == "init" and set(verdicts[1:]) == {"fused"} and tracker.counters.refused == 0
    est = tracker.estimate(t)
    assert est.status == "tracking" and est.tz == pytest.approx(-2.0 - 0.6 * (t - 100.0), abs=0.1)
    assert est.tx == pytest.approx(0.8, abs=0.1)


@pytest.mark.parametrize("model", MODELS)
def test_measurements_are_fused_when_odometry_stops_coming(model):
    """The hardware service dead or the link unplugged: no odometry for seconds, the robot
    stopped (its guardian, the firmware watchdog); the person is still seen and tracked."""
    tracker = Tracker(TrackerConfig(model=model))
    t = feed_straight(tracker, speed=0.0)  # odometry with every sample, the robot standing
    verdicts = [tracker.update(PoseSample(t + 0.1 * k, 0.0, 1.5 + 0.05 * k, 0.0, 0.3), arrived=t + 0.1 * k + 0.05)
                for k in range(1, 31)]  # 3 s without odometry
    assert set(verdicts) == {"fused"}
    est = tracker.estimate(t + 3.0)
    assert est.status == "tracking" and est.tz == pytest.approx(3.0, abs=0.1)


@pytest.mark.parametrize("model", MODELS)
def test_a_huge_gap_reinitialises_instead_of_extrapolating(model):
    tracker = Tracker(TrackerConfig(model=model, lost_after_s=1.0))
    t = feed_straight(tracker, speed=0.5)
    tracker.add_odometry(t + 3600.0, 0.0, 0.0, 0.0)
    assert tracker.update(PoseSample(t + 3600.0, 0.3, 2.0, 0.1, 0.3)) == "init"
    est = tracker.estimate(t + 3600.0)
    assert (est.tx, est.tz, est.phi) == pytest.approx((0.3, 2.0, 0.1))


def test_config_section_is_strict():
    cfg = configlib.section(TrackerConfig, {"model": "thesis", "lost_after_s": 2}, "tracker")
    assert cfg.model == "thesis" and cfg.lost_after_s == 2.0
    for bad in ({"model": "kalman9000"}, {"lost_after_s": -1}, {"gate_probability": 1.5}, {"nonsense": 1},
                {"turn_rate_time_s": -0.5}):
        with pytest.raises(configlib.ConfigError):
            configlib.section(TrackerConfig, bad, "tracker")


finite = st.floats(allow_nan=True, allow_infinity=True, width=32)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(MODELS),
       st.lists(st.tuples(st.floats(-1.0, 5.0), finite, finite, finite, st.floats(0, 1)), min_size=1, max_size=30))
def test_arbitrary_streams_never_crash_and_estimates_stay_finite(model, rows):
    tracker = Tracker(TrackerConfig(model=model))
    t = 0.0
    for dt, tx, tz, phi, w in rows:
        t += dt  # may go backwards
        tracker.add_odometry(t, 0.0, 0.0, 0.0)
        tracker.update(PoseSample(t, tx, tz, phi, w))
        est = tracker.estimate(t + 0.05)
        assert est.status in ("tracking", "predicting", "lost")
        if est.status != "lost":
            assert all(math.isfinite(v) for v in (est.tx, est.tz, est.phi, est.vx, est.vz, est.omega))
            assert np.all(np.isfinite(est.covariance))


def test_mahalanobis_gate_on_hand_made_residuals():
    from services.tracker.ekf import gate_threshold, mahalanobis_gate

    S = np.diag([0.04, 0.04, 0.01])  # sigmas 0.2 m, 0.2 m, 0.1 rad
    threshold = gate_threshold(0.999)
    assert threshold == pytest.approx(16.266, abs=1e-3)  # chi-square, 3 dof
    assert mahalanobis_gate(np.array([0.2, 0.2, 0.1]), S, threshold)  # d^2 = 3
    assert not mahalanobis_gate(np.array([0.8, 0.0, 0.1]), S, threshold)  # d^2 = 17
    assert mahalanobis_gate(np.array([0.8, 0.0, 0.0]), S, threshold)  # d^2 = 16: on the inside


def test_the_gate_quantile_is_scipys_chi_square_quantile():
    from scipy.special import chdtri

    from services.tracker.ekf import chi2_survival, gate_threshold

    for dof in (1, 2, 3, 4, 5, 6):
        for p in (0.5, 0.9, 0.99, 0.999, 0.999999):
            assert gate_threshold(p, dof) == pytest.approx(chdtri(dof, 1.0 - p), rel=1e-9)
    assert gate_threshold(0.99, 2) == pytest.approx(-2.0 * math.log(0.01))  # 2 dof: closed form
    assert chi2_survival(0.0, 3) == 1.0 and chi2_survival(-1.0, 2) == 1.0
    with pytest.raises(ValueError):
        gate_threshold(1.0)


def lose_a_walking_target(model="ctrv"):
    """A target 1.5 m ahead walking away at 0.5 m/s, tracked 2 s, then unseen."""
    tracker = Tracker(TrackerConfig(model=model, lost_after_s=1.0, reacquire_within_s=10.0))
    t_last = feed_straight(tracker, speed=0.5)
    for k in range(1, 40):
        tracker.add_odometry(t_last + k * 0.1, 0.0, 0.0, 0.0)
    return tracker, t_last


def test_a_lost_estimate_carries_the_coasted_pose_until_the_reacquire_window_ends():
    tracker, t_last = lose_a_walking_target()
    lost = tracker.estimate(t_last + 2.0)
    assert lost.status == "lost" and lost.coasted
    expected_tz = 1.5 + 0.5 * (t_last - 100.0) + 0.5 * 2.0  # walked on, straight
    assert lost.tz == pytest.approx(expected_tz, abs=0.25) and abs(lost.tx) < 0.2
    assert np.trace(lost.covariance) > np.trace(tracker.estimate(t_last).covariance)
    gone = tracker.estimate(t_last + 11.0)
    assert gone.status == "lost" and not gone.coasted and (gone.tx, gone.tz) == (0.0, 0.0)


@pytest.mark.parametrize("model", MODELS)
def test_after_a_loss_a_look_alike_elsewhere_is_refused_and_the_target_where_predicted_accepted(model):
    tracker, t_last = lose_a_walking_target(model)
    predicted = tracker.estimate(t_last + 2.0)
    # 2 s after the loss the gate's radius is about 3 m (3 sigma, walk_sigma 0.5 m/s per s):
    # someone in the same shirt 4.5 m to the right, or 3.8 m off to the left and short of it,
    # is not who we lost
    assert tracker.update(PoseSample(t_last + 2.0, predicted.tx + 4.5, predicted.tz, 0.0, 0.3)) == "elsewhere"
    assert tracker.update(PoseSample(t_last + 2.1, predicted.tx - 3.5, predicted.tz - 1.5, 0.0, 0.3)) == "elsewhere"
    assert tracker.counters.elsewhere == 2 and tracker.estimate(t_last + 2.1).status == "lost"
    # the target, near where it should be by now
    assert tracker.update(PoseSample(t_last + 2.2, predicted.tx + 0.3, predicted.tz + 0.1, 0.0, 0.3)) == "init"
    assert tracker.estimate(t_last + 2.2).status == "tracking"


def test_after_the_reacquire_window_any_detection_starts_a_new_track():
    tracker, t_last = lose_a_walking_target()
    tracker.add_odometry(t_last + 12.0, 0.0, 0.0, 0.0)
    assert tracker.update(PoseSample(t_last + 12.0, 3.0, 2.0, 0.0, 0.3)) == "init"


@pytest.mark.parametrize("carry", (True, False))
def test_a_reset_on_the_same_person_keeps_the_old_tracks_speed(carry):
    """A walker receding at 0.8 m/s sidesteps 1.5 m to the left (heading unchanged) faster than
    the gate follows: after ``max_gated`` gated detections the track re-initialises there,
    walking on along the measured heading at the old speed (``carry_speed``), or standing."""
    tracker = Tracker(TrackerConfig(model="ctrv", max_gated=3, carry_speed=carry))
    t = feed_straight(tracker, n=48, speed=0.8)
    tz = 1.5 + 0.8 * (t - 100.0)
    verdicts = []
    for i in range(1, 4):
        tracker.add_odometry(t + i / 12.0, 0.0, 0.0, 0.0)
        verdicts.append(tracker.update(PoseSample(t + i / 12.0, -1.5, tz + 0.8 * i / 12.0, 0.0, 0.3)))
    assert verdicts == ["gated", "gated", "reset"]
    later = tracker.estimate(t + 0.25 + 1.0)  # a second after the reset
    if carry:
        assert later.vz == pytest.approx(0.8, abs=0.15) and abs(later.vx) < 0.1
        assert later.tz == pytest.approx(tz + 0.8 * 1.25, abs=0.15) and later.tx == pytest.approx(-1.5, abs=0.1)
    else:
        assert (later.vx, later.vz) == (0.0, 0.0) and later.tz == pytest.approx(tz + 0.8 * 0.25, abs=0.05)


def test_a_re_detection_after_a_loss_keeps_the_old_tracks_speed_and_a_new_track_stands():
    """A re-detection that passed the re-acquisition gate is the same person: the track starts
    at the old speed; after the re-acquisition window it may be anyone: it starts standing."""
    tracker, t_last = lose_a_walking_target()
    predicted = tracker.estimate(t_last + 2.5)
    tracker.add_odometry(t_last + 2.5, 0.0, 0.0, 0.0)
    assert tracker.update(PoseSample(t_last + 2.5, predicted.tx, predicted.tz, 0.0, 0.3)) == "init"
    assert tracker.estimate(t_last + 2.5).vz == pytest.approx(0.5, abs=0.15)
    tracker, t_last = lose_a_walking_target()
    tracker.add_odometry(t_last + 12.0, 0.0, 0.0, 0.0)
    assert tracker.update(PoseSample(t_last + 12.0, 0.5, 2.0, 0.0, 0.3)) == "init"
    assert (tracker.estimate(t_last + 12.0).vx, tracker.estimate(t_last + 12.0).vz) == (0.0, 0.0)
    # a re-detection whose yaw perception could not measure (half seen): no heading to walk along
    tracker, t_last = lose_a_walking_target()
    predicted = tracker.estimate(t_last + 2.5)
    tracker.add_odometry(t_last + 2.5, 0.0, 0.0, 0.0)
    unmeasured = PoseSample(t_last + 2.5, predicted.tx, predicted.tz, 0.6, 0.3, phi_measured=False)
    assert tracker.update(unmeasured) == "init"
    assert (tracker.estimate(t_last + 2.5).vx, tracker.estimate(t_last + 2.5).vz) == (0.0, 0.0)
