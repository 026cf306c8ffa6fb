"""`follow match` is never worse than plain OpenCV SIFT + ratio test + RANSAC on a pair plain SIFT
solves: the graf pairs (real photographs, ground-truth homographies) and a whole real picture as
the template with almost no scale change (the case of issue 17), with `--box` in both forms."""
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from experiments.match_pairs import WHOLE_PICTURE_H, corner_error
from experiments.planar_tracking import PlainSift

REPO = Path(__file__).resolve().parents[2]
GRAF = REPO.parent / "shared" / "data" / "graf"
POT_FRAME = REPO.parent / "shared" / "data" / "pot-V25_2" / "frames" / "00000001.jpg"
SOLVED_PX = 4.0  # the recognition experiment's tolerance


@pytest.fixture
def follow_match(follow_cli):
    """``follow match ... --json`` in this process (it opens no Zenoh session): its JSON."""
    def run(template, image, *extra):
        proc = follow_cli("match", str(template), str(image), "--json", *extra)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout.strip().splitlines()[-1])
    return run


def compare(follow_match, template_path, image_path, truth, *extra):
    template = cv2.imread(str(template_path))
    size = template.shape[1], template.shape[0]
    plain = PlainSift(template).homography(cv2.imread(str(image_path)))
    plain_error = corner_error(plain, truth, size)
    ours = follow_match(template_path, image_path, *extra)
    assert ours["detected"], ours["reason"]
    return corner_error(np.array(ours["homography"]), truth, size), plain_error


@pytest.mark.parametrize("n", [2, 3, 4])
def test_graf_pairs(follow_match, n):
    assert GRAF.is_dir(), f"the graf pairs are missing: {GRAF}"
    ours, plain = compare(follow_match, GRAF / "img1.png", GRAF / f"img{n}.png", np.loadtxt(GRAF / f"H1to{n}p"))
    if plain < SOLVED_PX:
        assert ours <= plain + 0.05, (ours, plain)
    assert ours < SOLVED_PX, (ours, plain)


@pytest.fixture(scope="module")
def whole_picture_pair(tmp_path_factory):
    """A real 1280x720 picture, and the same picture under a mild known homography, JPEG again."""
    assert POT_FRAME.is_file(), f"the real clip is missing: {POT_FRAME}"
    d = tmp_path_factory.mktemp("whole")
    picture = cv2.imread(str(POT_FRAME))
    truth = WHOLE_PICTURE_H
    cv2.imwrite(str(d / "template.png"), picture)
    cv2.imwrite(str(d / "view.jpg"), cv2.warpPerspective(picture, truth, picture.shape[1::-1]), [cv2.IMWRITE_JPEG_QUALITY, 85])
    return d, truth


def test_a_whole_picture_as_the_template_with_almost_no_scale_change(follow_match, whole_picture_pair):
    d, truth = whole_picture_pair
    ours, plain = compare(follow_match, d / "template.png", d / "view.jpg", truth)
    assert plain < 1.0 and ours <= plain + 0.05, (ours, plain)


@pytest.mark.parametrize("box", [["300,100,500,400"], ["300", "100", "500", "400"]])
def test_match_box_takes_both_forms(follow_match, whole_picture_pair, box):
    d, truth = whole_picture_pair
    result = follow_match(d / "template.png", d / "view.jpg", "--box", *box)
    assert result["detected"], result["reason"]
    shift = np.array([[1.0, 0, 300], [0, 1.0, 100], [0, 0, 1.0]])  # the box's pixels in the picture
    assert corner_error(np.array(result["homography"]), truth @ shift, (500, 400)) < 1.0
