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
    assert not (tmp_path / "t.png").exists()
