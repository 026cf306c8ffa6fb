"""`follow enrol` on a synthetic picture: a textured shirt patch on a plain background."""
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[2]
BOX = (200, 120, 240, 200)  # x, y, w, h of the textured patch


def _scene(path: Path) -> np.ndarray:
    rng = np.random.default_rng(7)
    image = np.full((480, 640, 3), 90, np.uint8)
    x, y, w, h = BOX
    patch = np.full((h, w, 3), 200, np.uint8)
    for _ in range(60):  # blobs, bars and text: corners and blobs for SIFT
        c = tuple(int(v) for v in rng.integers(0, 255, 3))
        kind = rng.integers(0, 3)
        px, py = int(rng.integers(0, w)), int(rng.integers(0, h))
        if kind == 0:
            cv2.circle(patch, (px, py), int(rng.integers(4, 18)), c, -1)
        elif kind == 1:
            cv2.rectangle(patch, (px, py), (px + int(rng.integers(5, 30)), py + int(rng.integers(5, 30))), c, -1)
        else:
            cv2.putText(patch, "FOLLOW", (px, py), cv2.FONT_HERSHEY_SIMPLEX, 0.6, c, 2)
    image[y:y + h, x:x + w] = patch
    cv2.imwrite(str(path), image)
    return image


def _enrol(*args):
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    return subprocess.run([sys.executable, "-m", "follow", "enrol", *args], env=env, capture_output=True, text=True, timeout=120)


def test_enrol_crops_counts_features_and_writes_the_sidecar(tmp_path):
    scene = _scene(tmp_path / "shirt.png")
    out = tmp_path / "template.png"
    proc = _enrol("--image", str(tmp_path / "shirt.png"), "--box", *map(str, BOX), "--width-m", "0.3",
                  "--distance-m", "1.5", "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    x, y, w, h = BOX
    saved = cv2.imread(str(out))
    assert np.array_equal(saved, scene[y:y + h, x:x + w])  # the region, losslessly
    sidecar = json.loads((tmp_path / "template.json").read_text())
    assert sidecar["box"] == list(BOX) and sidecar["size_px"] == [w, h]
    assert sidecar["width_m"] == 0.3 and abs(sidecar["height_m"] - 0.3 * h / w) < 1e-12
    assert sidecar["distance_m"] == 1.5 and sidecar["matcher"] == "sift"
    assert sidecar["features"] == result["features"] >= 30
    # The perception service's own loader takes the file as its template.
    from services.perception.matchers import make_matcher
    from services.perception.pipeline import build_template
    from services.perception.template import read_image

    template = build_template("sift", read_image(out), sidecar["width_m"], None, "none")
    assert make_matcher("sift").prepare(template) == sidecar["features"]


def test_enrol_refuses_textureless_regions_and_bad_boxes(tmp_path, follow_cli):
    _scene(tmp_path / "shirt.png")
    plain = follow_cli("enrol", "--image", str(tmp_path / "shirt.png"), "--box", "0", "0", "150", "100", "--width-m", "0.3",
                   "--out", str(tmp_path / "t.png"))
    assert plain.returncode == 2 and len(plain.stderr.strip().splitlines()) == 1
    assert "cannot enrol" in plain.stderr or "features" in plain.stderr
    outside = follow_cli("enrol", "--image", str(tmp_path / "shirt.png"), "--box", "600", "400", "100", "100", "--width-m", "0.3",
                     "--out", str(tmp_path / "t.png"))
    assert outside.returncode == 2 and "not inside" in outside.stderr
    missing = follow_cli("enrol", "--image", str(tmp_path / "nope.png"), "--width-m", "0.3", "--out", str(tmp_path / "t.png"))
    assert missing.returncode == 2 and "not found" in missing.stderr
    for timeout in ("0", "-1", "nan"):
        bad = follow_cli("enrol", "--from-bus", "--timeout", timeout, "--width-m", "0.3", "--out", str(tmp_path / "t.png"))
        assert bad.returncode == 2 and bad.stderr.strip().endswith("--timeout must be a positive number of seconds"), bad.stderr
    assert not (tmp_path / "t.png").exists()


def test_enrol_box_takes_both_forms_and_the_snippet_names_the_camera(tmp_path):
    _scene(tmp_path / "shirt.png")
    x, y, w, h = BOX
    sidecars = []
    for i, box in enumerate(([str(v) for v in BOX], [f"{x},{y},{w},{h}"])):
        proc = _enrol("--image", str(tmp_path / "shirt.png"), "--box", *box, "--width-m", "0.3",
                      "--out", str(tmp_path / f"t{i}.png"), "--camera", "calib/cam.json")
        assert proc.returncode == 0, proc.stderr
        assert 'camera = "calib/cam.json"' in proc.stderr and 'template = ' in proc.stderr
        sidecars.append(json.loads((tmp_path / f"t{i}.json").read_text()))
    assert sidecars[0]["box"] == sidecars[1]["box"] == list(BOX)
    bad = _enrol("--image", str(tmp_path / "shirt.png"), "--box", "1,2,3", "--width-m", "0.3", "--out", str(tmp_path / "b.png"))
    assert bad.returncode == 2 and "4 numbers" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_enrol_quad_rectifies_a_print_seen_at_an_angle(tmp_path):
    scene = _scene(tmp_path / "flat.png")
    x, y, w, h = BOX
    flat_corners = np.float32([[x - 0.5, y - 0.5], [x + w - 0.5, y - 0.5], [x + w - 0.5, y + h - 0.5], [x - 0.5, y + h - 0.5]])
    seen = np.float32([[180, 140], [470, 100], [450, 360], [200, 330]])  # the patch at an angle
    H = cv2.getPerspectiveTransform(flat_corners, seen)
    cv2.imwrite(str(tmp_path / "angled.png"), cv2.warpPerspective(scene, H, (640, 480), flags=cv2.INTER_CUBIC, borderValue=(90, 90, 90)))
    quad = ",".join(f"{v:g}" for v in seen.ravel())
    proc = _enrol("--image", str(tmp_path / "angled.png"), "--quad", quad, "--width-m", "0.3", "--out", str(tmp_path / "t.png"), "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["quad"] == seen.tolist() and "camera = " in result["config"]
    template = cv2.imread(str(tmp_path / "t.png"), cv2.IMREAD_GRAYSCALE)
    truth = cv2.cvtColor(scene[y:y + h, x:x + w], cv2.COLOR_BGR2GRAY)
    assert abs(template.shape[1] - w) < 0.25 * w and abs(template.shape[0] - h) < 0.25 * h
    same = cv2.resize(template, (w, h), interpolation=cv2.INTER_AREA).astype(float)
    assert np.corrcoef(same.ravel(), truth.ravel().astype(float))[0, 1] > 0.85  # the patch, squared up again
    concave = _enrol("--image", str(tmp_path / "angled.png"), "--quad", "10,10,100,10,10,100,100,100", "--width-m", "0.3",
                     "--out", str(tmp_path / "c.png"))
    assert concave.returncode == 2 and "convex" in concave.stderr


def test_a_lowered_min_features_is_the_only_floor_at_enrolment(tmp_path):
    """--min-features is the floor enrol applies (no hidden one below it); under the perception
    service's own documented floor it warns."""
    image = np.full((120, 160, 3), 100, np.uint8)
    cv2.circle(image, (80, 60), 30, (200, 200, 200), -1)
    cv2.rectangle(image, (20, 20), (50, 40), (30, 30, 30), -1)
    cv2.imwrite(str(tmp_path / "sparse.png"), cv2.GaussianBlur(image, (0, 0), 2))
    refused = _enrol("--image", str(tmp_path / "sparse.png"), "--width-m", "0.3", "--out", str(tmp_path / "t.png"), "--json")
    assert refused.returncode == 2 and "--min-features 30" in refused.stderr
    accepted = _enrol("--image", str(tmp_path / "sparse.png"), "--width-m", "0.3", "--out", str(tmp_path / "t.png"), "--json",
                      "--min-features", "1")
    assert accepted.returncode == 0, accepted.stderr
    features = json.loads(accepted.stdout.strip().splitlines()[-1])["features"]
    assert 1 <= features < 30
    assert ("warning" in accepted.stderr) == (features < 12)


def test_enrol_width_from_distance_takes_the_width_the_picture_shows(tmp_path):
    _scene(tmp_path / "shirt.png")
    from shared.camera import sim_camera

    camera = sim_camera()  # 640x480, fx 525
    camera.save(tmp_path / "cam.json")
    out = tmp_path / "template.png"
    common = ["--image", str(tmp_path / "shirt.png"), "--box", *map(str, BOX), "--width-m", "0.3", "--out", str(out)]
    proc = _enrol(*common, "--distance-m", "1.5", "--camera", str(tmp_path / "cam.json"), "--width-from-distance", "--json")
    assert proc.returncode == 0, proc.stderr
    sidecar = json.loads((tmp_path / "template.json").read_text())
    assert abs(sidecar["width_m"] - 1.5 * BOX[2] / 525.0) < 1e-9  # d w / fx: 0.686 m
    assert sidecar["width_tape_m"] == 0.3 and sidecar["width_from_distance"] is True
    assert "the tape says 0.300 m" in proc.stderr  # over 5 % apart: said
    assert f"template_width_m = {sidecar['width_m']:.4f}" in json.loads(proc.stdout.strip().splitlines()[-1])["config"]
    # the calibration at another resolution of the same aspect is scaled; a missing one, a quad or
    # no distance are refused in one line
    camera.scaled(1280, 960).save(tmp_path / "cam2x.json")
    proc = _enrol(*common, "--distance-m", "1.5", "--camera", str(tmp_path / "cam2x.json"), "--width-from-distance", "--json")
    assert proc.returncode == 0 and abs(json.loads((tmp_path / "template.json").read_text())["width_m"] - 1.5 * BOX[2] / 525.0) < 1e-9
    for extra in (["--distance-m", "1.5", "--camera", str(tmp_path / "none.json")], ["--camera", str(tmp_path / "cam.json")]):
        proc = _enrol(*common, *extra, "--width-from-distance")
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "--width-from-distance" in proc.stderr
    quad = ["--image", str(tmp_path / "shirt.png"), "--quad", "200,120,440,120,440,320,200,320", "--width-m", "0.3",
            "--distance-m", "1.5", "--camera", str(tmp_path / "cam.json"), "--width-from-distance", "--out", str(out)]
    proc = _enrol(*quad)
    assert proc.returncode == 2 and "--quad" in proc.stderr
