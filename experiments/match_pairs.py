"""`follow match` against plain OpenCV SIFT on real still pairs with ground-truth homographies.

Issue 17's target: never worse than plain per-frame SIFT (OpenCV defaults, no feature cap) +
Lowe's ratio test 0.75 + RANSAC 3 px on a pair plain SIFT solves, and an implausible
homography reported as "not detected", never as a pose. The pairs:

- the Oxford graf sequence (Mikolajczyk et al. 2005): ``img1`` as the whole template against
  ``img2`` .. ``img6`` (20 to 60 deg of viewpoint change), ``H1toNp`` the ground truth;
- a whole real picture as the template with almost no scale change (the case that issue 17
  found accepted 1000 px off): frame 1 of pot-V25_2 against itself under a mild known
  homography, saved again as JPEG at quality 85.

Error = mean distance of the template's four corners mapped by the found and by the true
homography (px). ``solved`` = an error of at most ``SOLVED_PX`` (the recognition experiment's
tolerance). Not detected scores infinite; a detection farther off than ``SOLVED_PX`` is a
wrong detection (a pose the robot would act on), counted apart.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from experiments.planar_tracking import PlainSift
from services.perception.homography import project
from services.perception.perception_config import PerceptionConfig
from services.perception.pipeline import Perception, build_template

SOLVED_PX = 4.0
#: the known homography of the whole-picture pair (a mild perspective change)
WHOLE_PICTURE_H = np.array([[1.02, 0.03, -15.0], [-0.02, 0.99, 10.0], [1e-5, -2e-5, 1.0]])


def corner_error(H: Optional[np.ndarray], truth: np.ndarray, size: tuple[int, int]) -> float:
    """Mean distance (px) of the four corners of a ``size`` (w, h) template under ``H`` and
    under ``truth``; infinite when there is no ``H``."""
    if H is None:
        return float("inf")
    w, h = size
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    return float(np.mean(np.linalg.norm(project(H, corners) - project(truth, corners), axis=1)))


def whole_picture_pair(picture: np.ndarray) -> np.ndarray:
    """The view of the whole-picture pair: ``picture`` under WHOLE_PICTURE_H, JPEG 85 again."""
    view = cv2.warpPerspective(picture, WHOLE_PICTURE_H, picture.shape[1::-1])
    ok, data = cv2.imencode(".jpg", view, [cv2.IMWRITE_JPEG_QUALITY, 85])
    return cv2.imdecode(data, cv2.IMREAD_COLOR)


def match_homography(template: np.ndarray, image: np.ndarray, matcher: str = "sift") -> tuple[Optional[np.ndarray], str]:
    """What `follow match TEMPLATE IMAGE --matcher M` finds (the service's pipeline and
    defaults, the whole template enrolled): (H or None, the reason when not detected)."""
    perception = Perception(build_template(matcher, template, 0.4), None, PerceptionConfig(matcher=matcher))
    d = perception.process(image)
    return (d.H if d.detected else None), ("" if d.detected else d.reason)


def pairs(graf: Path, pot_frame: Path) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """(name, template, image, true homography) of every pair."""
    for path in (graf, pot_frame):
        if not path.exists():
            raise FileNotFoundError(f"missing: {path}")
    first = cv2.imread(str(graf / "img1.png"))
    out = [(f"graf 1-{n}", first, cv2.imread(str(graf / f"img{n}.png")), np.loadtxt(graf / f"H1to{n}p")) for n in range(2, 7)]
    picture = cv2.imread(str(pot_frame))
    out.append(("whole picture (pot-V25_2 frame 1)", picture, whole_picture_pair(picture), WHOLE_PICTURE_H))
    return out


def score(pair: str, match_px: float, plain_px: float, match_reason: str = "") -> dict:
    """One pair's row: whether plain SIFT solves it, whether `follow match` is never worse
    there (within 0.05 px), and whether `follow match` gave a wrong detection."""
    return {"pair": pair, "match_px": match_px, "match_reason": match_reason, "plain_px": plain_px,
            "plain_solves": plain_px <= SOLVED_PX, "match_solves": match_px <= SOLVED_PX,
            "never_worse": plain_px > SOLVED_PX or match_px <= plain_px + 0.05,
            "wrong_detection": bool(np.isfinite(match_px) and match_px > SOLVED_PX)}


def run(graf: Path, pot_frame: Path) -> dict:
    rows = []
    for name, template, image, truth in pairs(graf, pot_frame):
        size = template.shape[1], template.shape[0]
        H, reason = match_homography(template, image)
        rows.append(score(name, corner_error(H, truth, size), corner_error(PlainSift(template).homography(image), truth, size), reason))
    return {"solved_px": SOLVED_PX, "rows": rows,
            "never_worse_on_every_pair_plain_solves": all(r["never_worse"] for r in rows),
            "wrong_detections": sum(r["wrong_detection"] for r in rows)}


def _px(value: float, reason: str = "") -> str:
    if np.isfinite(value):
        return f"{value:.2f}"
    return f"not detected ({reason})" if reason else "not detected"


def markdown(report: dict) -> str:
    lines = ["| pair | `follow match` corner error px | plain SIFT px | plain solves | never worse | wrong detection |",
             "|---|---|---|---|---|---|"]
    for r in report["rows"]:
        lines.append(f"| {r['pair']} | {_px(r['match_px'], r['match_reason'])} | {_px(r['plain_px'])} | "
                     f"{'yes' if r['plain_solves'] else 'no'} | {'yes' if r['never_worse'] else '**no**'} | "
                     f"{'**yes**' if r['wrong_detection'] else 'no'} |")
    return "\n".join(lines)
