"""Frames and motion models of the tracker; the two models compared on simulated streams
(figures printed with -s; docs/tracking-control.md quotes them)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.tracker import ekf, models
from services.tracker.ekf import Tracker, TrackerConfig
from tracker_streams import errors, make_stream, run_tracker

angles = st.floats(-3.0, 3.0)


def test_camera_to_base_without_pan_is_the_identity_on_tx_tz_phi():
    assert models.camera_to_base(0.2, 0.1, 1.5, 0.3, 0.0, 0.0) == pytest.approx((0.2, 1.5, 0.3))


def test_pan_left_moves_a_centred_target_to_the_left_and_adds_to_phi():
    # camera panned 90 deg left sees the target 2 m ahead of it: it is 2 m to the robot's left
    tx, tz, phi = models.camera_to_base(0.0, 0.0, 2.0, 0.1, math.pi / 2, 0.0)
    assert tx == pytest.approx(-2.0) and tz == pytest.approx(0.0, abs=1e-12)
    # phi_base = robot heading - target heading = yaw_camera - pan
    assert phi == pytest.approx(0.1 - math.pi / 2)


def test_tilt_removes_the_vertical_part_of_the_range():
    # camera tilted up 30 deg; target on the optical axis 2 m away: 2 cos 30 forward
    tx, tz, phi = models.camera_to_base(0.0, 0.0, 2.0, 0.0, 0.0, math.radians(30))
    assert tz == pytest.approx(2 * math.cos(math.radians(30))) and tx == pytest.approx(0.0)
    assert phi == pytest.approx(0.0)


@given(st.floats(-3, 3), st.floats(0.2, 5), angles, st.floats(-10, 10), st.floats(-10, 10), angles)
def test_base_and_odometry_frames_round_trip(tx, tz, phi, xr, yr, th):
    z, jac = models.base_to_odom(np.array([tx, tz, phi]), (xr, yr, th))
    back, jac_back = models.odom_to_base(z, (xr, yr, th))
    assert back[:2] == pytest.approx([tx, tz], abs=1e-9)
    assert models.wrap(back[2] - phi) == pytest.approx(0.0, abs=1e-9)
    assert jac_back @ jac == pytest.approx(np.eye(3), abs=1e-9)


@settings(max_examples=50)
@given(st.floats(-5, 5), st.floats(-5, 5), angles, st.floats(0, 2), st.floats(-1.6, 1.6), st.floats(0.01, 0.5))
def test_ctrv_jacobian_matches_finite_differences(px, py, psi, v, om, dt):
    x = np.array([px, py, psi, v, om])
    _, F = models.ctrv_predict(x, dt)
    eps = 1e-6
    numeric = np.zeros((5, 5))
    for j in range(5):
        d = np.zeros(5)
        d[j] = eps
        a, _ = models.ctrv_predict(x + d, dt)
        b, _ = models.ctrv_predict(x - d, dt)
        diff = a - b
        diff[2] = models.wrap(diff[2])
        numeric[:, j] = diff / (2 * eps)
    assert F == pytest.approx(numeric, abs=2e-4)


def test_ctrv_prediction_drives_a_circle():
    x = np.array([0.0, 0.0, 0.0, 1.0, 1.0])  # 1 m/s, 1 rad/s: a 1 m radius circle about (0, 1)
    for _ in range(100):
        x, _ = models.ctrv_predict(x, math.pi / 100)  # half a turn
    assert x[:3] == pytest.approx([0.0, 2.0, -math.pi], abs=1e-9) or x[:3] == pytest.approx([0.0, 2.0, math.pi], abs=1e-9)


def test_ctrv_model_predict_is_F_P_F_T_plus_Q_per_step():
    m = models.CtrvModel(np.array([0.2, 2.0, 0.1]), np.array([0.01, 0.01, 0.004]), (1.0, 0.5, 0.3),
                         nominal_rate_hz=10.0)
    m.x[3:] = (1.0, 0.5, 0.2)
    x, P = m.predict(0.1)  # one step at 10 Hz
    expected_x, F5 = models.ctrv_predict(m.x[:5], 0.1)
    decay = math.exp(-0.1 / m.torso_offset_time)
    assert x[:5] == pytest.approx(expected_x) and x[5] == pytest.approx(0.2 * decay)  # the torso's offset relaxes
    F = m.F(m.x, 0.1)
    assert F[:5, :5] == pytest.approx(F5) and F[5, 5] == pytest.approx(decay)
    assert P == pytest.approx(F @ m.P @ F.T + m.Q(m.x, 0.1))
    # delta's process noise keeps its stationary variance: sigma^2 (1 - a^2) per step
    assert m.Q(m.x, 0.1)[5, 5] == pytest.approx(m.torso_offset_sigma**2 * (1 - decay**2))
    m.x[5] = 0.0
    # the output is back in the base frame at the same robot pose: the measurement comes back
    out = m.output(m.x, m.P, (1.0, 0.5, 0.3))
    assert out.pose == pytest.approx([0.2, 2.0, 0.1])


@pytest.mark.parametrize("sigma_yaw_accel, tolerance", [(2.0, (3.0, 0.15, 0.15)), (0.5, (5.0, 0.2, 0.35))])
def test_ctrv_walking_direction_follows_the_track_when_the_torso_faces_elsewhere(sigma_yaw_accel, tolerance):
    # (pinned, only the agile turn rate keeps the velocity wrong too: at 0.5 it follows the track)
    """A sidestep: the person walks away at 1 m/s for 2 s, then also steps left at 1 m/s for
    1 s, still facing straight away. With the torso's offset delta the body heading (phi) stays
    the measured one and the velocity turns to the track's (-1, 1); with the walking direction
    pinned to the body's (delta's sigma 0, the model before) both are wrong. The default turn
    acceleration (0.5 rad/s^2, ekf.TrackerConfig) turns the velocity slower than 2.0 (the default
    before session 14): (-1.16, 0.70) a second into the sidestep against (-0.99, 1.00)."""
    robot = (0.0, 0.0, 0.0)
    sigma2 = np.array([0.02, 0.02, math.radians(4.0)]) ** 2
    phi_deg, vx_m_s, vz_m_s = tolerance

    def walk(**options):
        m = models.CtrvModel(np.array([0.0, 2.0, 0.0]), sigma2, robot, nominal_rate_hz=10.0,
                             sigma_yaw_accel_rad_s2=sigma_yaw_accel, **options)
        for k in range(1, 31):  # base-aligned: tx to the right, tz away
            t = 0.1 * k
            z, R = m.measurement(np.array([-max(0.0, t - 2.0), 2.0 + t, 0.0]), np.diag(sigma2), robot)
            x, P = m.predict(0.1)
            m.correct(x, P, models.residual(z, x, m.H), R, 0.1)
        return m.output(m.x, m.P, robot)

    out = walk()
    assert out.pose[2] == pytest.approx(0.0, abs=math.radians(phi_deg))  # still facing away
    assert (out.vx, out.vz) == (pytest.approx(-1.0, abs=vx_m_s), pytest.approx(1.0, abs=vz_m_s))
    pinned = walk(torso_offset_sigma_rad=0.0)
    assert abs(pinned.pose[2]) > math.radians(15)
    if sigma_yaw_accel >= 2.0:
        assert abs(pinned.vx + 1.0) > 0.3


def test_correct_wraps_the_heading_and_shrinks_the_covariance():
    H = np.eye(3)
    x = np.array([0.0, 1.0, math.pi - 0.01])
    z = np.array([0.0, 1.0, -math.pi + 0.01])  # 0.02 rad away, across +-pi
    y = models.residual(z, x, H)
    assert y[2] == pytest.approx(0.02)
    post, P = models.correct(x, np.eye(3) * 0.1, y, np.eye(3) * 0.1, H)
    assert -math.pi <= post[2] < math.pi and models.wrap(post[2] - math.pi) == pytest.approx(0.0, abs=1e-9)
    assert P == pytest.approx(np.eye(3) * 0.05)


def test_correct_is_filterpys_update():
    from filterpy.kalman import update

    rng = np.random.default_rng(7)
    for n, m in ((3, 3), (5, 3), (6, 3)):
        A = rng.normal(size=(n, n))
        P = A @ A.T + n * np.eye(n)
        B = rng.normal(size=(m, m))
        R = B @ B.T + np.eye(m)
        H = np.eye(m, n) + 0.1 * rng.normal(size=(m, n))
        x = rng.normal(size=n)
        y = rng.normal(size=m) * 0.1
        x_post, P_post = models.correct(x, P, y, R, H)
        x_ref, P_ref = update(x, P, H @ x + y, R, H)
        x_ref = np.asarray(x_ref, dtype=float).reshape(-1)
        x_ref[2] = models.wrap(x_ref[2])
        assert x_post == pytest.approx(x_ref, abs=1e-12) and P_post == pytest.approx(P_ref, abs=1e-12)


def test_every_model_is_registered_under_its_config_name():
    assert set(ekf.MODEL_CLASSES) == {"thesis", "ctrv", "imm"}
    assert all(cls.name == name for name, cls in ekf.MODEL_CLASSES.items())


DELAY_S = 0.08  # processing delay: a measurement is available this long after its capture
SEEDS = (0, 1, 2, 3)


def held_measurement(stream):
    """Baseline: the latest raw measurement available, no filter (NaN before the first)."""
    t = np.array([s.t for s in stream.samples]) + DELAY_S
    z = np.array([(s.tx, s.tz, s.phi) for s in stream.samples])
    last = np.searchsorted(t, stream.truth_t, side="right") - 1
    out = np.where((last >= 0)[:, None], z[np.maximum(last, 0)], np.nan)
    return out


def test_ctrv_model_is_measurably_better_than_the_thesis_model():
    """On tracker_streams' walker, whose turn rate jumps by up to 2 rad/s every 1-4 s, the ctrv
    filter is given that stream's agility (``sigma_yaw_accel_rad_s2`` 2.0, the default before
    session 14). The default, 0.5, is chosen for the realistic world's people (a swaying torso,
    turns that last; docs/tracking-control.md, "The turn rate's random walk"): on this stream it
    lags the jumps, its phi 8.1 deg rms against the raw measurement's 6.2. The stream's walker
    turns every way in front of the robot and is measured facing it too, which the detector never
    gives: the back-facing bound (``back_facing_max_rad``) is off for the ctrv here."""
    table = {"held": [], "thesis": [], "ctrv": []}
    gap_table = {"thesis": [], "ctrv": []}
    for seed in SEEDS:
        stream = make_stream(seed)
        table["held"].append(errors(held_measurement(stream), stream))
        for model in ("thesis", "ctrv"):
            est, statuses = run_tracker(Tracker(TrackerConfig(model=model, sigma_yaw_accel_rad_s2=2.0,
                                                              back_facing_max_rad=0.0)), stream, delay_s=DELAY_S)
            assert "predicting" in statuses  # the gaps were coasted through, not dropped
            table[model].append(errors(est, stream))
            gap_table[model].append(errors(est, stream, stream.gap))

    def mean(rows, key):
        return float(np.mean([r[key] for r in rows]))

    for name, rows in table.items():
        print(f"{name:7s} position {mean(rows, 'position_rms_m'):.3f} m  phi {mean(rows, 'phi_rms_deg'):.2f} deg")
    for name, rows in gap_table.items():
        print(f"{name:7s} in gaps: position {mean(rows, 'position_rms_m'):.3f} m  phi {mean(rows, 'phi_rms_deg'):.2f} deg")
    # the better model: at least 30 % lower error overall and in the gaps, on every axis
    for key in ("position_rms_m", "phi_rms_deg"):
        assert mean(table["ctrv"], key) < 0.7 * mean(table["thesis"], key)
        assert mean(gap_table["ctrv"], key) < 0.7 * mean(gap_table["thesis"], key)
    # and it filters: better than holding the raw measurement
    for key in ("position_rms_m", "phi_rms_deg"):
        assert mean(table["ctrv"], key) < mean(table["held"], key)


def test_the_coasted_pose_is_the_prediction_until_the_loss_and_its_turn_fades_after():
    """A person walking a circle (1 m/s, 0.5 rad/s), then unseen: up to ``turn_for_s`` the
    coasted state is the model's own prediction (no jump of the searched bearing when the
    track turns lost); after it the turn rate fades with ``lost_turn_time_s`` (2 s), so the
    heading turns by omega tau (1 - e^(-r/tau)) more; with 0 it goes straight on."""
    def circling(**options):
        model = models.CtrvModel(np.array([0.0, 2.0, 0.0]), np.array([0.01, 0.01, 0.01]), (0.0, 0.0, 0.0), **options)
        model.x = np.array([2.0, 0.0, math.pi / 2, 1.0, 0.5, 0.0])
        return model
    model = circling()
    predicted, P_predicted = model.predict(2.0)
    at_loss, P_at_loss = model.coast(2.0, 0.5, turn_for_s=2.0)
    pose = [0, 1, 2, 3, 5]  # all but the turn rate, which the coast sets to zero
    np.testing.assert_allclose(at_loss[pose], predicted[pose])
    np.testing.assert_allclose(P_at_loss, P_predicted)
    later, P_later = model.coast(6.0, 0.5, turn_for_s=2.0)
    psi = predicted[2]
    assert later[2] == pytest.approx(psi + 0.5 * 2.0 * (1 - math.exp(-2.0))) and later[4] == 0.0
    # the position: the same fading turn integrated finely
    x, y, h = predicted[0], predicted[1], 1e-4
    for k in range(int(4.0 / h)):
        heading = psi + 1.0 * (1 - math.exp(-(k + 0.5) * h / 2.0))
        x, y = x + math.cos(heading) * h, y + math.sin(heading) * h
    np.testing.assert_allclose(later[:2], [x, y], atol=5e-3)
    assert P_later[0, 0] > P_at_loss[0, 0] + 4.0  # at least the walk's (0.5 m/s x 4 s)^2
    straight_model = circling(lost_turn_time_s=0.0)
    straight, _ = straight_model.coast(3.0, 0.5, turn_for_s=2.0)
    np.testing.assert_allclose(straight[:3], [predicted[0] + math.cos(psi), predicted[1] + math.sin(psi), psi], atol=1e-9)
    # without turn_for_s: from the posterior, the fading turn from there
    first, _ = model.coast(1.0, 0.5)
    assert first[2] == pytest.approx(math.pi / 2 + 0.5 * 2.0 * (1 - math.exp(-0.5)))


def test_a_relaxing_turn_rate_turns_the_heading_by_omega_tau_and_settles_to_its_stationary_spread():
    """``turn_rate_time_s`` (tau): omega(s) = omega e^(-s / tau) between measurements, the heading
    turning by omega tau (1 - e^(-dt / tau)) in all, exactly at any step size; with no
    measurement the turn rate's variance settles where each step's decay b^2 balances its
    noise: sigma^2 h^2 / (1 - b^2) (h the step, the white turn acceleration's discrete form)."""
    for rate in (5.0, 12.0, 50.0):
        m = models.CtrvModel(np.array([0.0, 2.0, 0.0]), np.array([0.01, 0.01, 0.004]), (0.0, 0.0, 0.0),
                             nominal_rate_hz=rate, turn_rate_time_s=0.5)
        psi0 = m.x[2]
        m.x[3:5] = (1.0, 0.6)
        x, _ = m.predict(1.0)
        assert x[4] == pytest.approx(0.6 * math.exp(-2.0), rel=1e-9)
        assert models.wrap(x[2] - psi0) == pytest.approx(0.6 * 0.5 * (1.0 - math.exp(-2.0)), abs=1e-9)
    m = models.CtrvModel(np.array([0.0, 2.0, 0.0]), np.array([0.01, 0.01, 0.004]), (0.0, 0.0, 0.0),
                         nominal_rate_hz=12.0, sigma_yaw_accel_rad_s2=2.0, turn_rate_time_s=0.5)
    _, P = m.predict(10.0)
    h, b = 1.0 / 12.0, math.exp(-1.0 / 6.0)
    assert P[4, 4] == pytest.approx(2.0**2 * h**2 / (1.0 - b**2), rel=1e-6)
    # without it (0, the default) the turn rate holds, its variance growing without bound
    m = models.CtrvModel(np.array([0.0, 2.0, 0.0]), np.array([0.01, 0.01, 0.004]), (0.0, 0.0, 0.0), nominal_rate_hz=12.0)
    m.x[4] = 0.6
    x, P = m.predict(10.0)
    assert x[4] == 0.6 and P[4, 4] > 1.0


@settings(max_examples=50)
@given(st.floats(0, 2), st.floats(-1.6, 1.6), st.floats(0.01, 0.3), st.floats(0.1, 3.0))
def test_the_relaxing_turn_rate_jacobian_matches_finite_differences(v, om, dt, tau):
    m = models.CtrvModel(np.array([0.3, 2.0, 0.2]), np.array([0.01, 0.01, 0.004]), (0.0, 0.0, 0.0), turn_rate_time_s=tau)
    x = np.array([0.3, 2.0, 0.2, v, om, 0.1])
    F = m.F(x, dt)
    numeric = np.zeros((6, 6))
    for j in range(6):
        d = np.zeros(6)
        d[j] = 1e-6
        diff = m._step(x + d, dt)[0] - m._step(x - d, dt)[0]
        diff[2] = models.wrap(diff[2])
        numeric[:, j] = diff / 2e-6
    assert F == pytest.approx(numeric, abs=2e-4)


def test_a_body_heading_facing_the_camera_is_projected_back_to_the_back_facing_bound():
    """A detected back faces away from the camera: a posterior whose body heading (psi + delta)
    lies 150 deg off the line of sight is brought to the 75 deg bound, the correlated states
    moved with it (estimate projection); one within the bound is left alone."""
    from services.tracker.models import CtrvModel

    model = CtrvModel(np.array([0.0, 2.0, 0.0]), np.array([0.01, 0.01, 0.01]), (0.0, 0.0, 0.0))
    model.x[2], model.x[5] = math.radians(150.0), 0.0  # the person 2 m ahead, "walking at the robot"
    model.P[2, 3] = model.P[3, 2] = 0.05  # heading and speed correlated
    speed = model.x[3]
    assert model.bound_body_heading((0.0, 0.0), math.radians(75.0))
    assert math.degrees(models.wrap(model.x[2] + model.x[5])) == pytest.approx(75.0)
    assert model.x[3] != speed  # the correlated speed moved with it
    before = model.x.copy()
    assert not model.bound_body_heading((0.0, 0.0), math.radians(75.0))  # on the bound: left alone
    assert np.array_equal(model.x, before)
