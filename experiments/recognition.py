"""Matchers on an Oxford-format dataset (thesis 3.2, table 3.1; `follow experiment recognition`).

DIR holds ``img1.*`` (the template, enrolled whole) and ``imgN.*`` with the ground-truth
homographies ``H1toNp``. For every matcher and pair: match, robust homography (MAGSAC++),
optional photometric refinement (``--refine ecc``, default), and the mean distance between
the template's four corners mapped by the estimate and by the ground truth
(``corner_error_px``; ``feature_corner_error_px`` is the same before refinement).
``detected`` is the pipeline's own verdict (a plausible homography
with at least 8 inliers); a pair counts as *recognised* when detected with a corner error
under ``--tolerance-px`` (default 4 px), and ``recognition_rate`` is the recognised fraction.

``klt`` here is cold optical flow from the template to the image (the template plays the
previous frame): tracking alone, without the descriptor re-initialisation the live
pipeline gives it, which is what the thesis's KLT row measures.
``ms`` is matching + homography (+ refinement) per pair, enrolment/training excluded;
``fps`` = 1000 / mean ms.
"""
from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np

from services.perception.homography import check_homography, estimate_homography, project, refine_homography_ecc
from services.perception.matchers import DEFAULT_WARPS, MATCHERS, KltTracker, make_matcher
from services.perception.template import TemplateError, as_gray, enrol, read_image

IMAGE_SUFFIXES = (".png", ".ppm", ".pgm", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class DatasetError(ValueError):
    """The dataset folder is missing, incomplete or holds a malformed file (one-line reason)."""


def load_dataset(directory: str | Path) -> tuple[np.ndarray, list[tuple[int, np.ndarray, np.ndarray]]]:
    """(template BGR, [(N, image BGR, H1toN)]) or DatasetError."""
    d = Path(directory)
    if not d.is_dir():
        raise DatasetError(f"dataset directory not found: {d}")
    images = {}
    for p in sorted(d.iterdir()):
        m = re.fullmatch(r"img(\d+)", p.stem)
        if m and p.suffix.lower() in IMAGE_SUFFIXES:
            images[int(m.group(1))] = p
    if 1 not in images:
        raise DatasetError(f"{d}: no img1.* template")
    pairs = []
    for n, path in sorted(images.items()):
        if n == 1:
            continue
        h_path = d / f"H1to{n}p"
        if not h_path.is_file():
            continue
        try:
            H = np.loadtxt(h_path).reshape(3, 3)
        except ValueError as error:
            raise DatasetError(f"{h_path}: not a 3x3 homography: {error}") from None
        try:
            pairs.append((n, read_image(path), H))
        except TemplateError as error:
            raise DatasetError(str(error)) from None
    if not pairs:
        raise DatasetError(f"{d}: no imgN.* with H1toNp ground truth")
    try:
        return read_image(images[1]), pairs
    except TemplateError as error:
        raise DatasetError(str(error)) from None


def evaluate(name: str, template_bgr: np.ndarray, pairs, refine: str = "ecc", tolerance_px: float = 4.0) -> dict:
    template = enrol(template_bgr, width_m=1.0, warps=DEFAULT_WARPS[name] if name != "sift" else "none")
    matcher = None if name == "klt" else make_matcher(name, max_features=4000)
    if matcher is not None:
        matcher.prepare(template)
    rows, times = [], []
    for n, image_bgr, H_true in pairs:
        gray = as_gray(image_bgr)
        start = time.perf_counter()
        if matcher is None:
            tracker = KltTracker(max_tracks=1000, levels=4)
            tracker.start_from_template(template)
            corr = tracker.track(gray) if gray.shape == template.image.shape else None
        else:
            corr = matcher.match(template, gray)
        fit = estimate_homography(corr.template_pts, corr.image_pts, "magsac", 3.0) if corr is not None and len(corr) else None
        H = None
        if fit is not None and check_homography(fit.H, template.size) is None:
            H = refine_homography_ecc(template.image, gray, fit.H) if refine == "ecc" else fit.H
        ms = (time.perf_counter() - start) * 1000.0
        times.append(ms)

        def corner_error(estimate):
            return float(np.mean(np.linalg.norm(project(estimate, template.corners) - project(H_true, template.corners), axis=1)))

        error = corner_error(H) if H is not None else None
        rows.append({
            "pair": f"1-{n}",
            "detected": H is not None,
            "corner_error_px": error,
            "feature_corner_error_px": corner_error(fit.H) if H is not None else None,  # before refinement
            "recognised": error is not None and error <= tolerance_px,
            "inliers": fit.n_inliers if fit is not None else 0,
            "matches": len(corr) if corr is not None else 0,
            "ms": ms,
        })
    return {
        "pairs": rows,
        "recognition_rate": sum(r["recognised"] for r in rows) / len(rows),
        "fps": 1000.0 / float(np.mean(times)),
        "warps": template.warps,
    }
