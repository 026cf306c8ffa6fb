"""The perception commands as a user runs them: JSON fields of the contract, exit 2 on bad input."""
import json

import cv2
import numpy as np
import pytest

from shared.camera import sim_camera


def last_json(stdout):
    return json.loads(stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def files(tmp_path_factory, enrolment, render):
    d = tmp_path_factory.mktemp("match")
    cv2.imwrite(str(d / "template.png"), enrolment[0])
    frame, _, _ = render(yaw_deg=25, tz=2.0, tx=0.1)
    cv2.imwrite(str(d / "frame.png"), frame)
    sim_camera().save(d / "camera.json")
    (d / "bad.json").write_text("{\"width\": 640}")
    cv2.imwrite(str(d / "flat.png"), np.full((100, 100, 3), 77, np.uint8))
    (d / "junk.png").write_bytes(b"not an image")
    return d


def test_match_json(follow, files):
    code, out, err = follow("match", str(files / "template.png"), str(files / "frame.png"), "--camera", str(files / "camera.json"), "--width-m", "0.4", "--json")
    assert code == 0, err
    result = last_json(out)
    for key in ("detected", "homography", "matches", "inliers", "certainty", "corners", "ms", "pose"):
        assert key in result
    assert result["detected"] and len(result["corners"]) == 4 and np.array(result["homography"]).shape == (3, 3)
    assert set(result["pose"]) == {"tx", "ty", "tz", "roll", "pitch", "yaw"}
    assert abs(result["pose"]["tz"] - 2.0) < 0.05 and abs(np.degrees(result["pose"]["yaw"]) - 25) < 1.5


@pytest.mark.parametrize("args,message", [
    (["match", "{d}/missing.png", "{d}/frame.png"], "not found"),
    (["match", "{d}/junk.png", "{d}/frame.png"], "not a readable image"),
    (["match", "{d}/flat.png", "{d}/frame.png"], "texture"),
    (["match", "{d}/template.png", "{d}/frame.png", "--camera", "{d}/bad.json"], "not a camera model"),
    (["match", "{d}/template.png", "{d}/frame.png", "--box", "1,2,3"], "--box"),
    (["experiment", "recognition", "--dataset", "{d}/nowhere"], "not found"),
    (["experiment", "pose-sim", "--trials", "0"], "--trials"),
    (["bench", "perception", "--frames", "2"], "--frames"),
])
def test_bad_input_exits_2_with_one_line(follow, files, args, message):
    code, out, err = follow(*[a.format(d=files) for a in args])
    assert code == 2
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_match_not_detected_is_a_result_not_an_error(follow, files):
    code, out, _ = follow("match", str(files / "template.png"), str(files / "flat.png"), "--json")
    assert code == 0
    result = last_json(out)
    assert result["detected"] is False and result["homography"] is None and result["reason"]


def test_pose_sim_json(follow):
    code, out, err = follow("experiment", "pose-sim", "--trials", "150", "--method", "best", "--json")
    assert code == 0, err
    r = last_json(out)
    assert r["method"] == "best" and r["trials"] == 150 and 0 < r["used"] <= 150
    assert set(r["rotation_deg"]) == {"roll", "pitch", "yaw"} and set(r["translation_m"]) == {"tx", "ty", "tz"}
    assert set(r["rotation_deg"]["yaw"]) == {"mean_abs", "std"}
    assert {"yaw_vs_features", "yaw_vs_certainty"} <= set(r["pearson"])


def test_recognition_json(follow, tmp_path, enrolment):
    """An Oxford-format set made here: the template, a warped view with its H1to2p, a blank img3."""
    template = enrolment[0]
    H = np.array([[0.9, 0.1, 15.0], [-0.05, 0.95, 10.0], [3e-4, 2e-4, 1.0]])
    cv2.imwrite(str(tmp_path / "img1.png"), template)
    cv2.imwrite(str(tmp_path / "img2.png"), cv2.warpPerspective(template, H, (200, 220)))
    np.savetxt(tmp_path / "H1to2p", H)
    cv2.imwrite(str(tmp_path / "img3.png"), np.full((300, 300, 3), 120, np.uint8))
    np.savetxt(tmp_path / "H1to3p", np.eye(3))
    code, out, err = follow("experiment", "recognition", "--dataset", str(tmp_path), "--matcher", "all", "--json")
    assert code == 0, err
    matchers = last_json(out)["matchers"]
    assert set(matchers) == {"sift", "asift", "orb", "klt", "ferns"}
    for name, r in matchers.items():
        assert {"pairs", "recognition_rate", "fps"} <= set(r)
        assert [p["pair"] for p in r["pairs"]] == ["1-2", "1-3"]
        assert {"pair", "detected", "corner_error_px", "inliers", "ms"} <= set(r["pairs"][0])
        assert r["pairs"][1]["detected"] is False and r["pairs"][1]["corner_error_px"] is None
    for name in ("sift", "asift", "orb"):
        assert matchers[name]["pairs"][0]["corner_error_px"] < 2.0, (name, matchers[name]["pairs"][0])


def test_bench_perception_json(follow):
    code, out, err = follow("bench", "perception", "--frames", "12", "--only", "sift_roi", "klt", "--json")
    assert code == 0, err
    r = last_json(out)
    assert r["frame_size"] == [640, 480]
    for name in ("sift_roi", "klt"):
        assert {"fps", "ms_p50", "ms_p95"} <= set(r["results"][name]) and r["results"][name]["fps"] > 0
