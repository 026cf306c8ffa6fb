"""The IMM of a constant-velocity and the CTRV mode (services/tracker/imm.py, ImmModel):
the mixing against filterpy's IMMEstimator, the mode probabilities, and the prediction of a
straight walker after a spurious heading kink (seeded, no timings)."""
import math

import numpy as np
import pytest

from services.tracker import ekf, imm, models
from services.tracker.imm_model import ImmModel
from services.tracker.ekf import Tracker, TrackerConfig
from services.tracker.models import PoseSample
from tracker_streams import make_stream

RATE_HZ = 12.0
ROBOT = (0.0, 0.0, 0.0)  # a robot standing at the odometry origin: base-aligned = odometry frame


def test_transition_matrix_is_the_configured_one_per_frame_and_stationary_over_a_long_gap():
    p = (0.02, 0.04)
    Pi = imm.transition_matrix(p, 1.0 / RATE_HZ, 1.0 / RATE_HZ)
    assert Pi == pytest.approx(np.array([[0.98, 0.02], [0.04, 0.96]]), abs=1e-12)
    for dt in (0.0, 0.01, 0.5, 3.0):
        assert imm.transition_matrix(p, 1.0 / RATE_HZ, dt).sum(axis=1) == pytest.approx([1.0, 1.0])
    assert imm.transition_matrix(p, 1.0 / RATE_HZ, 0.0) == pytest.approx(np.eye(2))
    far = imm.transition_matrix(p, 1.0 / RATE_HZ, 1e3)
    assert far[0] == pytest.approx(imm.stationary(p)) and far[1] == pytest.approx(imm.stationary(p))
    assert imm.stationary(p) @ Pi == pytest.approx(imm.stationary(p))


def test_one_cycle_matches_filterpys_imm_estimator_on_linear_modes():
    """Mixing, per-mode predict and update, likelihoods, mode probabilities and the combined
    estimate as filterpy.kalman.IMMEstimator computes them (Bar-Shalom et al. 11.6)."""
    from filterpy.kalman import IMMEstimator, KalmanFilter

    rng = np.random.default_rng(3)
    H = np.eye(2, 3)
    R = np.diag([0.04, 0.09])
    Fs = [np.array([[1.0, 0, 0.1], [0, 1, 0], [0, 0, 1]]), np.array([[1.0, 0.05, 0], [0, 1, 0.1], [0, 0, 0.9]])]
    Qs = [np.eye(3) * 0.01, np.eye(3) * 0.05]
    filters = []
    for F, Q in zip(Fs, Qs):
        kf = KalmanFilter(dim_x=3, dim_z=2)
        kf.x = rng.normal(size=3) * 0.1  # headings (index 2) close together: no wrap involved
        A = rng.normal(size=(3, 3))
        kf.P = A @ A.T + np.eye(3)
        kf.F, kf.Q, kf.H, kf.R = F, Q, H, R
        filters.append(kf)
    xs, Ps = [f.x.copy() for f in filters], [f.P.copy() for f in filters]
    mu, M = np.array([0.3, 0.7]), np.array([[0.9, 0.1], [0.2, 0.8]])
    ref = IMMEstimator(filters, mu.copy(), M)
    z = np.array([0.3, -0.2])
    ref.predict()
    ref.update(z)

    c, x0, P0 = imm.mix(mu, M, xs, Ps, angle=2)
    posts, logs = [], []
    for j in range(2):
        x, P = Fs[j] @ x0[j], Fs[j] @ P0[j] @ Fs[j].T + Qs[j]
        y = z - H @ x
        logs.append(imm.log_likelihood(y, H @ P @ H.T + R))
        posts.append(models.correct(x, P, y, R, H))
    mu_post = imm.mode_probabilities(c, logs)
    x, P = imm.moment_match(mu_post, [p[0] for p in posts], [p[1] for p in posts], angle=2)
    assert mu_post == pytest.approx(ref.mu, abs=1e-9)
    assert x == pytest.approx(ref.x, abs=1e-9) and P == pytest.approx(ref.P, abs=1e-9)


def test_mixing_wraps_the_heading():
    xs = [np.array([0.0, 0.0, math.radians(179.0)]), np.array([0.0, 0.0, math.radians(-179.0)])]
    Ps = [np.eye(3) * 0.01] * 2
    x, P = imm.moment_match(np.array([0.5, 0.5]), xs, Ps, angle=2)
    assert abs(models.wrap(x[2] - math.pi)) < 1e-9  # 180 deg, not 0
    assert P[2, 2] == pytest.approx(0.01 + math.radians(1.0) ** 2)  # the spread is 1 deg, not 179


def test_a_measurement_far_from_both_modes_does_not_underflow():
    mu = imm.mode_probabilities(np.array([0.5, 0.5]), [-5000.0, -5003.0])
    assert mu == pytest.approx([1 / (1 + math.exp(-3)), math.exp(-3) / (1 + math.exp(-3))])
    assert imm.mode_probabilities(np.array([0.4, 0.6]), [-math.inf, -math.inf]) == pytest.approx([0.4, 0.6])


def walk(model: str, samples, **options) -> Tracker:
    """The tracker after ``samples``; the CT mode as agile as the IMM was designed with
    (``sigma_yaw_accel_rad_s2`` 2.0: at the ctrv default 0.5 the two modes explain a straight
    walker alike and its weights do not separate), for ``ctrv`` too, the comparison's."""
    options.setdefault("sigma_yaw_accel_rad_s2", 2.0)
    tracker = Tracker(TrackerConfig(model=model, **options))
    for k in range(int((samples[-1].t + 5.0) * 20)):
        tracker.add_odometry(k / 20.0, *ROBOT)
    for sample in samples:
        tracker.update(sample)
    return tracker


def straight_samples(seed: int, duration_s: float = 4.0, speed: float = 1.0):
    """A person walking away from the robot along the odometry x axis (base-aligned: tz grows,
    phi = 0), measured at 12 Hz with 3 cm and 3 deg of noise."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(int(duration_s * RATE_HZ)):
        t = k / RATE_HZ
        noise = rng.normal(0.0, (0.03, 0.03, math.radians(3.0)))
        out.append(PoseSample(t, noise[0], 2.0 + speed * t + noise[1], noise[2], 0.3))
    return out


def circle_samples(seed: int, duration_s: float = 6.0, speed: float = 1.0, omega: float = 0.6):
    """A person walking a circle (radius speed / omega) in front of the robot, 12 Hz, 3 cm, 3 deg."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(int(duration_s * RATE_HZ)):
        t = k / RATE_HZ
        psi = omega * t
        px = 3.0 + speed / omega * math.sin(psi)
        py = speed / omega * (1.0 - math.cos(psi))
        noise = rng.normal(0.0, (0.03, 0.03, math.radians(3.0)))
        # base-aligned at the robot (0, 0, 0): tx = -py, tz = px, phi = -psi
        out.append(PoseSample(t, -py + noise[0], px + noise[1], models.wrap(-psi + noise[2]), 0.3))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_mode_probabilities_are_probabilities_on_a_turning_stream(seed):
    stream = make_stream(seed, duration_s=15.0)
    tracker = Tracker(TrackerConfig(model="imm"))
    for o in stream.odometry:
        tracker.add_odometry(*o)
    seen = 0
    for sample in stream.samples:
        tracker.update(sample)
        mu = tracker.model.mu
        assert mu.sum() == pytest.approx(1.0, abs=1e-12) and ((0.0 <= mu) & (mu <= 1.0)).all()
        assert np.isfinite(tracker.model.x).all() and np.all(np.linalg.eigvalsh(tracker.model.P) > -1e-9)
        assert tracker.model.modes[ImmModel.CV][0][ImmModel.OMEGA] == 0.0  # pinned
        seen += 1
    assert seen > 100


def test_a_straight_walker_gives_the_cv_mode_most_weight():
    for seed in (0, 1, 2):
        mu = walk("imm", straight_samples(seed)).model.mu
        assert mu[ImmModel.CV] > 0.8, mu


def test_a_steadily_turning_walker_gives_the_ct_mode_most_weight():
    # the circle turns the person's front to the standing robot (psi to 206 deg), measured all
    # the way: a view the detector never gives, so the back-facing bound is off here
    for seed in (0, 1, 2):
        mu = walk("imm", circle_samples(seed), back_facing_max_rad=0.0).model.mu
        assert mu[ImmModel.CT] > 0.8, mu


def test_a_straight_walker_after_a_spurious_heading_kink_is_predicted_straighter_than_by_ctrv():
    """The realistic world's failure (an occluded or curved back read far off, then the
    person hidden): a straight walker at 1 m/s, four measurements reading the heading 15, 30,
    40, 40 deg off and 8 cm to the side, then nothing for 2 s. ctrv takes the kink for a
    turn and its prediction curls away; the IMM's CV mode keeps most of the weight."""
    for seed in (0, 1, 2):
        samples = straight_samples(seed)
        t_end = samples[-1].t
        for i, off in enumerate((15.0, 30.0, 40.0, 40.0)):
            t = t_end + (i + 1) / RATE_HZ
            samples.append(PoseSample(t, -0.02 * (i + 1), 2.0 + t, -math.radians(off), 0.3))
        t_last = samples[-1].t
        errors = {}
        for model in ("ctrv", "imm"):
            est = walk(model, samples).estimate(t_last + 2.0)
            assert est.status == "predicting"
            truth = np.array([0.0, 2.0 + t_last + 2.0])
            errors[model] = float(np.hypot(est.tx - truth[0], est.tz - truth[1]))
        assert errors["imm"] < 0.5 * errors["ctrv"], errors


@pytest.mark.parametrize("field", ["imm_cv_switch_probability", "imm_ct_switch_probability"])
@pytest.mark.parametrize("value", [0.0, 1.0, -0.1, 1.5, float("nan")])
def test_bad_mode_transition_probabilities_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        TrackerConfig(model="imm", **{field: value}).validate()


@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf")])
def test_a_bad_lateral_acceleration_is_refused(value):
    with pytest.raises(ValueError, match="imm_cv_lateral_sigma_accel_m_s2"):
        TrackerConfig(model="imm", imm_cv_lateral_sigma_accel_m_s2=value).validate()


def test_the_cv_modes_lateral_acceleration_turns_its_velocity_and_leaves_omega_pinned():
    sigma2 = np.array([0.03, 0.03, math.radians(3.0)]) ** 2
    stiff = ImmModel(np.array([0.0, 2.0, 0.0]), sigma2, ROBOT, imm_cv_lateral_sigma_accel_m_s2=0.0)
    loose = ImmModel(np.array([0.0, 2.0, 0.0]), sigma2, ROBOT, imm_cv_lateral_sigma_accel_m_s2=1.0)
    cv = ImmModel.CV
    for m in (stiff, loose):
        m.modes[cv][0][3] = 1.0  # walking at 1 m/s
    x_stiff, P_stiff = stiff._mode_predict(cv, *stiff.modes[cv], 1.0)
    x_loose, P_loose = loose._mode_predict(cv, *loose.modes[cv], 1.0)
    assert x_loose == pytest.approx(x_stiff)  # the same mean: straight on
    # 12 steps of (dt sigma_n / v)^2 on the heading
    assert P_loose[2, 2] - P_stiff[2, 2] == pytest.approx(12 * (1.0 / 12) ** 2, rel=1e-9)
    assert P_loose[4, 4] == 0.0 and not P_loose[4].any()


def test_switch_probabilities_summing_to_1_or_more_are_refused():
    with pytest.raises(ValueError, match="below 1"):
        TrackerConfig(model="imm", imm_cv_switch_probability=0.6, imm_ct_switch_probability=0.4).validate()


def test_imm_is_a_registered_model_and_its_default_config_validates():
    TrackerConfig(model="imm").validate()
    assert ekf.MODEL_CLASSES["imm"] is ImmModel
    with pytest.raises(ValueError, match="imm"):  # the error lists the choices
        TrackerConfig(model="imn").validate()
