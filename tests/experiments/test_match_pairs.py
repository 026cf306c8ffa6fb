"""The still-pair comparison (experiments/match_pairs.py): its error and its verdicts on
hand-made cases, and the real pairs themselves."""
import math
from pathlib import Path

import numpy as np
import pytest

from experiments import match_pairs

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"


def test_corner_error_is_the_mean_corner_distance():
    shift = np.array([[1.0, 0, 3.0], [0, 1.0, 4.0], [0, 0, 1.0]])
    assert match_pairs.corner_error(shift, np.eye(3), (100, 50)) == 5.0
    assert match_pairs.corner_error(None, np.eye(3), (100, 50)) == math.inf
    # a scale about the origin moves the corners by 0, w/10, the diagonal/10, h/10
    scale = np.diag([1.1, 1.1, 1.0])
    assert match_pairs.corner_error(scale, np.eye(3), (100, 50)) == pytest.approx(np.mean([0, 10, math.hypot(10, 5), 5]))


def test_score_verdicts():
    solved_both = match_pairs.score("a", 1.0, 2.0)
    assert solved_both["plain_solves"] and solved_both["never_worse"] and not solved_both["wrong_detection"]
    worse = match_pairs.score("b", 2.2, 2.0)
    assert worse["plain_solves"] and not worse["never_worse"]
    missed = match_pairs.score("c", math.inf, 1.0, "too few inliers")
    assert not missed["never_worse"] and not missed["wrong_detection"]
    unsolved_by_plain = match_pairs.score("d", 50.0, 400.0)
    assert unsolved_by_plain["never_worse"] and unsolved_by_plain["wrong_detection"]


def test_the_pairs_are_the_five_graf_pairs_and_the_whole_picture(tmp_path):
    """The comparison itself runs in tests/perception/test_match_vs_plain.py (through the
    command) and in ``make figures``; here: the pairs it is made on, and a loud refusal when
    the data is missing."""
    pairs = match_pairs.pairs(DATA / "graf", DATA / "pot-V25_2" / "frames" / "00000001.jpg")
    assert [p[0] for p in pairs][:5] == [f"graf 1-{n}" for n in range(2, 7)]
    name, template, view, truth = pairs[5]
    assert template.shape == view.shape and np.array_equal(truth, match_pairs.WHOLE_PICTURE_H)
    with pytest.raises(FileNotFoundError):
        match_pairs.pairs(tmp_path / "graf", DATA / "pot-V25_2" / "frames" / "00000001.jpg")
