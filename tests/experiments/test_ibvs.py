"""Section 3.1.1 IBVS simulations: the interaction matrix, strapdown integration, and the
behaviour of the three thesis cases (plus the ideal gain with the delay)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from experiments import ibvs
from follow.cli import main


@pytest.fixture(scope="module")
def runs():
    # The ideal case settles in < 0.1 s; 1 s keeps its 1 ms-step loop (a matrix exponential
    # per step) short. The delayed cases hold each command for a frame and run the full 5 s.
    return {case.name: ibvs.simulate(case, duration_s=1.0 if case.name == "ideal" else 5.0) for case in ibvs.CASES}


def test_strapdown_matches_a_closed_form_helix():
    # Constant body twist: forward speed V along body x, yaw rate w about body z, climb Vz.
    # Closed form: R(t) = Rz(w t), p(t) = (V/w sin wt, V/w (1 - cos wt), Vz t).
    V, Vz, w, dt, steps = 0.7, 0.1, 1.3, 0.05, 100
    pose = np.eye(4)
    for _ in range(steps):
        pose = ibvs.integrate_twist(pose, np.array([V, 0.0, Vz, 0.0, 0.0, w]), dt)
    t = steps * dt
    expected_p = [V / w * math.sin(w * t), V / w * (1 - math.cos(w * t)), Vz * t]
    assert pose[:3, 3] == pytest.approx(expected_p, abs=1e-10)
    assert pose[:3, :3] == pytest.approx(Rotation.from_euler("z", w * t).as_matrix(), abs=1e-10)
    assert pose[:3, :3] @ pose[:3, :3].T == pytest.approx(np.eye(3), abs=1e-12)  # no dilation


def test_strapdown_rotates_body_frame_velocity_into_the_world():
    # eq. E.1.1: a body-frame velocity v_c moves the camera by C v_c in the world.
    C = Rotation.from_euler("YXZ", [30, -20, 45], degrees=True).as_matrix()
    pose = np.eye(4)
    pose[:3, :3] = C
    moved = ibvs.integrate_twist(pose, np.array([0.2, -0.1, 0.5, 0, 0, 0]), 2.0)
    assert moved[:3, 3] == pytest.approx(C @ np.array([0.4, -0.2, 1.0]), abs=1e-12)


def test_interaction_matrix_predicts_feature_motion():
    # eq. 3.1.2 against a finite difference of the projection under a small camera motion.
    rng = np.random.default_rng(3)
    pose = ibvs.DESIRED_POSE_W
    s0, depths = ibvs.project(pose, ibvs.TARGET_POINTS_W)
    L = ibvs.interaction_matrix(s0, depths)
    for _ in range(5):
        twist = rng.normal(size=6) * [0.1, 0.1, 0.1, 0.2, 0.2, 0.2]
        h = 1e-6
        s1, _ = ibvs.project(ibvs.integrate_twist(pose, twist, h), ibvs.TARGET_POINTS_W)
        assert ((s1 - s0) / h).ravel() == pytest.approx(L @ twist, rel=1e-4, abs=1e-3)


def test_ideal_case_converges_fast(runs):
    s = runs["ideal"].summary()
    assert not s["diverged"]
    assert s["final_feature_error_px"] < 1e-6
    assert s["final_position_error_m"] < 1e-6 and s["final_rotation_error_deg"] < 1e-4
    # gamma = 50: error time constant 20 ms, 2 % band after about 4 time constants
    assert s["settling_time_s"] < 0.15


def test_delay_case_converges_more_slowly(runs):
    ideal, delay = runs["ideal"].summary(), runs["delay"].summary()
    assert not delay["diverged"] and delay["final_feature_error_px"] < 1e-3
    # gamma 2.5 with one 80 ms frame of delay: sampled poles z^2 - z + 0.2 -> 0.724 per frame
    # (time constant 0.25 s), so the 2 % band is reached after roughly a second.
    assert 0.7 < delay["settling_time_s"] < 2.0
    assert delay["settling_time_s"] > 5 * ideal["settling_time_s"]


def test_ideal_gain_with_the_delay_diverges(runs):
    # gamma T = 50 * 0.08 = 4 > 1: the reason the thesis dropped the gain to 2.5.
    s = runs["delay_gain50"].summary()
    assert s["diverged"] and s["final_feature_error_px"] is None and s["settling_time_s"] is None


def test_constant_depth_makes_the_delay_case_worse(runs):
    delay, constant = runs["delay"].summary(), runs["delay_constant_depth"].summary()
    assert not constant["diverged"]
    assert constant["settling_time_s"] > 1.5 * delay["settling_time_s"]
    assert constant["final_feature_error_px"] > 100 * delay["final_feature_error_px"]
    assert constant["camera_path_length_m"] > 1.2 * delay["camera_path_length_m"]


def test_cli_json_and_plot(tmp_path, capsys):
    # one run for both outputs; half a second is the ideal case settled and the others under way
    target = tmp_path / "ibvs.png"
    assert main(["experiment", "ibvs", "--duration", "0.5", "--json", "--plot", str(target)]) == 0
    data = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"ideal", "delay", "delay_constant_depth"} <= set(data["cases"])
    for name, case in data["cases"].items():
        assert {"final_feature_error_px", "settling_time_s", "camera_path_length_m"} <= set(case), name
        assert isinstance(case["camera_path_length_m"], float)
    assert isinstance(data["cases"]["ideal"]["final_feature_error_px"], float)
    assert target.stat().st_size > 10_000 and target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv", [["--duration", "-1"], ["--duration", "nan"], ["--plot", "/nonexistent/dir/x.png", "--duration", "0.2"]])
def test_cli_bad_arguments_exit_2_with_one_line(argv, capsys):
    assert main(["experiment", "ibvs", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]
