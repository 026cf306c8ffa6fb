"""`follow experiment montecarlo` (thesis 4.4.1.2): model pieces, the CLI, and the finding."""
import json
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from experiments import montecarlo as mc

REPO = Path(__file__).resolve().parents[2]


def test_feature_count_is_eq_4_2_1():
    assert mc.feature_count(np.array(0.0), np.array(0.0)) == pytest.approx(400.0)
    assert mc.feature_count(np.radians(15.0), 0.0) == pytest.approx(400 * math.exp(-0.5))
    assert mc.feature_count(0.0, 1.0) == pytest.approx(400 * math.exp(-0.5))
    # with 8 features needed, the yaw limit at the following distance is about 42 deg
    assert mc.feature_count(np.radians(41.5), 0.0) > 8 > mc.feature_count(np.radians(42.5), 0.0)


def test_first_order_pose_covariance_matches_least_squares_pose_from_noisy_points():
    """The Monte Carlo's noise model against the real thing: planar PnP (IPPE, then LM
    refinement) on N points uniform over the 1 m plane with 10 px noise, at one pose."""
    rng = np.random.default_rng(4)
    n, tx, tz, yaw = 120, 0.1, 1.6, math.radians(20)
    K = np.array([[1800.0, 0, 512], [0, 1800.0, 384], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0]
    t = np.array([tx, 0.0, tz])
    errors = []
    for _ in range(300):
        obj = np.column_stack([rng.uniform(-0.5, 0.5, (n, 2)), np.zeros(n)])
        cam = obj @ R.T + t
        img = cam[:, :2] / cam[:, 2:] * 1800.0 + [512, 384] + rng.normal(0, 10.0, (n, 2))
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE)
        assert ok
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, None, rvec, tvec)
        Rm = cv2.Rodrigues(rvec)[0]
        errors.append([tvec[0, 0] - tx, tvec[2, 0] - tz, math.atan2(Rm[0, 2], Rm[2, 2]) - yaw])
    measured = np.std(np.array(errors), axis=0)
    cov = mc.pose_error_covariance(np.array([tx]), np.array([tz]), np.array([yaw]), np.array([n]))[0]
    predicted = np.sqrt([cov[3, 3], cov[5, 5], cov[1, 1]])
    print("measured std tx, tz, yaw:", measured, "first-order:", predicted)
    assert np.all(predicted / measured > 0.6) and np.all(predicted / measured < 1.6)


def test_runs_split_over_processes_have_the_outcomes_of_one_process():
    """What lets the finding below use two processes: a split of the runs (each part drawing the
    noise of every run and keeping its own) changes no run's outcome, a tracker-fed law's included."""
    names, short = ("p2p", "fov"), mc.Scenario(max_time_s=8.0)  # 8 s: runs end both ways by then
    _, one = mc.run_all(24, seed=5, controllers=names, sc=short)
    _, split = mc.run_all(24, seed=5, controllers=names, sc=short, jobs=2)
    for name in names:
        assert np.array_equal(split[name].success, one[name].success), name
        assert list(split[name].cause) == list(one[name].cause), name
        assert np.array_equal(split[name].time_s, one[name].time_s), name
    assert all(0 < one[name].success.sum() < 24 for name in names)  # runs that end both ways were compared


def test_the_thesis_finding_and_ours_on_the_same_runs():
    """240 runs, not fewer: fov's 62 failures against the hybrid's 130 leave 3 runs of margin
    on the halving asserted, so a smaller sample could not tell the claim from chance.
    Only the laws asserted on below (hybrid-printed and hold, a third of the cost, are not);
    simulate() draws each controller's noise afresh from the seed, so these outcomes are the ones
    a run of every controller gives. Two processes (one Python tracker per run is fov's cost):
    the test above shows the outcomes are those of one."""
    targets, results = mc.run_all(240, seed=11, controllers=("p2p", "direction", "hybrid-prose", "fov"), jobs=2)
    rate = {name: float(out.success.mean()) for name, out in results.items()}
    print(rate)
    # figure 4.12: the hybrid (prose weighting) beats both of its components
    assert rate["hybrid-prose"] > rate["p2p"] and rate["hybrid-prose"] > rate["direction"]
    # ours at least halves the hybrid's failure rate on the same targets and noise
    assert 1 - rate["fov"] <= 0.5 * (1 - rate["hybrid-prose"])
    # and the map's shape: point-to-point loses slow, sharply turning targets
    slow_sharp = (targets.v_t < 0.5) & (np.abs(targets.omega_t) > 0.8)
    assert results["p2p"].success[slow_sharp].mean() < 0.2


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "follow", "experiment", "montecarlo", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=120, env={"FOLLOW_PROGRESS": "0", "PATH": "/usr/bin:/bin"})


def test_cli_json_and_plot(tmp_path):
    plot = tmp_path / "map.png"
    result = run_cli("--runs", "40", "--seed", "3", "--controllers", "p2p,direction,hybrid-prose", "--jobs", "2",
                     "--plot", str(plot), "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["runs"] == 40 and summary["seed"] == 3
    assert set(summary["controllers"]) == {"p2p", "direction", "hybrid-prose", "hybrid"}
    for entry in summary["controllers"].values():
        assert 0.0 <= entry["success_rate"] <= 1.0
        assert entry["failures"] == 40 - round(entry["success_rate"] * 40)
    assert summary["controllers"]["hybrid"] == summary["controllers"]["hybrid-prose"]
    assert cv2.imread(str(plot)) is not None


@pytest.mark.parametrize("args", [["--runs", "0"], ["--controllers", "zigzag"], ["--plot", "map.txt"],
                                  ["--seed", "-2"], ["--runs", "many"], ["--jobs", "0"]])
def test_cli_bad_arguments_exit_2_with_one_line(follow_cli, args):
    result = follow_cli("experiment", "montecarlo", *args)  # in this process: a refusal runs nothing
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr
