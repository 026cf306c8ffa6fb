"""Planar tracking on a real clip with ground-truth corners (POT-210 format), scored as the
POT benchmark scores trackers (Liang, Wu & Ling 2018).

Dataset folder: ``frames/*.jpg`` (frame f is the f-th file in name order, 1-based),
``*_gt_points.txt`` (one line per frame of the full sequence, ``x1 y1 ... x4 y4``: the
target's corners top-left, top-right, bottom-right, bottom-left; all zeros = not annotated)
and ``*_flag.txt`` (one value per frame, 0 = a clean annotation).

The template is rectified from frame 1's annotated corners (template.rectify_quad) and
every frame runs in order: through the pipeline (``Perception.process``, as the service and
``follow track`` run it) per matcher, and through the baseline, plain per-frame OpenCV:
SIFT with its default settings (no feature cap) on the whole frame, Lowe's ratio test at
0.75 and RANSAC at 3 px (cv2.findHomography), no state between frames.

Scored frames: annotated and clean, frame 1 excluded (the template was cut from it).
Alignment error = root mean square of the four corner distances (px); a frame with no
detection scores an infinite error. ``precision`` = share of scored frames with an error
of at most 5 px; ``median_error_px`` over all scored frames (infinite when half or more
failed). ``ms`` = processing time per frame (every frame), ``fps`` = 1000 / mean ms.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np

from services.perception.homography import project
from services.perception.template import as_gray, rectify_quad

THRESHOLD_PX = 5.0


class DatasetError(ValueError):
    """A folder that is not a POT-format sequence."""


@dataclass
class Sequence:
    frames: list[Path]
    corners: np.ndarray  # (N, 4, 2) ground truth per frame file, NaN where not annotated
    clean: np.ndarray    # (N,) bool: annotated and flagged clean


def load_sequence(folder: str | Path) -> Sequence:
    """The POT sequence in ``folder``, or DatasetError."""
    d = Path(folder)
    frames = sorted(p for p in (d / "frames").glob("*") if p.suffix.lower() in (".jpg", ".jpeg", ".png")) if d.is_dir() else []
    points = sorted(d.glob("*_gt_points.txt")) if d.is_dir() else []
    flags = sorted(d.glob("*_flag.txt")) if d.is_dir() else []
    if not frames or not points or not flags:
        raise DatasetError(f"{d}: not a POT sequence (needs frames/, *_gt_points.txt, *_flag.txt)")
    try:
        gt = np.loadtxt(points[0], ndmin=2).reshape(-1, 4, 2)[: len(frames)]
        flag = np.loadtxt(flags[0], ndmin=1)[: len(frames)]
    except ValueError as error:
        raise DatasetError(f"{d}: unreadable ground truth: {error}") from None
    if len(gt) < len(frames) or len(flag) < len(frames):
        raise DatasetError(f"{d}: ground truth for {min(len(gt), len(flag))} frames, {len(frames)} frames")
    annotated = np.any(gt != 0, axis=(1, 2))
    gt = np.where(annotated[:, None, None], gt, np.nan)
    return Sequence(frames, gt, annotated & (flag == 0))


def alignment_error(corners: Optional[np.ndarray], truth: np.ndarray) -> float:
    """POT's alignment error: RMS of the four corner distances (px); inf without corners."""
    if corners is None:
        return math.inf
    d = np.asarray(corners, dtype=float).reshape(4, 2) - np.asarray(truth, dtype=float).reshape(4, 2)
    value = float(np.sqrt(np.mean(np.sum(d * d, axis=1))))
    return value if math.isfinite(value) else math.inf


def precision(errors, threshold_px: float = THRESHOLD_PX) -> float:
    """Share of frames with an alignment error of at most ``threshold_px`` (failures count as misses)."""
    e = np.asarray(list(errors), dtype=float)
    return float(np.mean(e <= threshold_px)) if e.size else 0.0


def median_error(errors) -> float:
    """Median alignment error, failures (inf) included: inf when half or more frames failed."""
    e = np.sort(np.asarray(list(errors), dtype=float))
    return float(np.median(e)) if e.size else math.inf


def template_of(sequence: Sequence) -> np.ndarray:
    """The template (BGR) rectified from frame 1's annotated corners."""
    if not np.all(np.isfinite(sequence.corners[0])):
        raise DatasetError("frame 1 is not annotated: no template")
    return rectify_quad(cv2.imread(str(sequence.frames[0])), sequence.corners[0])


class PlainSift:
    """The baseline: per-frame OpenCV SIFT (defaults), ratio test 0.75, RANSAC 3 px."""

    name = "plain_sift"

    def __init__(self, template_bgr: np.ndarray):
        self.sift = cv2.SIFT_create()
        gray = as_gray(template_bgr)
        self.keypoints, self.descriptors = self.sift.detectAndCompute(gray, None)
        self.corners = np.array([[-0.5, -0.5], [gray.shape[1] - 0.5, -0.5], [gray.shape[1] - 0.5, gray.shape[0] - 0.5], [-0.5, gray.shape[0] - 0.5]])
        self.matcher = cv2.BFMatcher(cv2.NORM_L2)

    def homography(self, image: np.ndarray) -> Optional[np.ndarray]:
        keypoints, descriptors = self.sift.detectAndCompute(as_gray(image), None)
        if descriptors is None or len(keypoints) < 2:
            return None
        good = [m for m, n in (p for p in self.matcher.knnMatch(self.descriptors, descriptors, k=2) if len(p) == 2) if m.distance < 0.75 * n.distance]
        if len(good) < 4:
            return None
        src = np.float32([self.keypoints[m.queryIdx].pt for m in good])
        dst = np.float32([keypoints[m.trainIdx].pt for m in good])
        H, _ = cv2.findHomography(src, dst, cv2.RANSAC, 3.0)
        return H

    def corners_in(self, image: np.ndarray) -> tuple[Optional[np.ndarray], float]:
        start = time.perf_counter()
        H = self.homography(image)
        ms = (time.perf_counter() - start) * 1000.0
        return (project(H, self.corners) if H is not None else None), ms


def score(name: str, errors: list[float], times_ms: list[float], detected: int, frames: int) -> dict:
    mean_ms = float(np.mean(times_ms)) if times_ms else math.nan
    return {"method": name, "frames": frames, "detected": detected, "scored": len(errors),
            "precision": precision(errors), "median_error_px": median_error(errors),
            "max_error_px": float(np.max(errors)) if errors else math.inf,
            "ms": mean_ms, "fps": 1000.0 / mean_ms if mean_ms > 0 else 0.0, "errors_px": [round(e, 3) if math.isfinite(e) else None for e in errors]}


def run(folder: str | Path, matchers=("sift", "klt"), baseline: bool = True, step: int = 1,
        on_frame: Callable[[], None] | None = None) -> dict:
    """Pipeline (per matcher) and baseline over the sequence. ``step`` > 1 takes every step-th
    frame (the pipeline then sees larger motions between frames; tests use it to stay fast)."""
    sequence = load_sequence(folder)
    template = template_of(sequence)
    indices = list(range(0, len(sequence.frames), step))
    images = [cv2.imread(str(sequence.frames[i])) for i in indices]
    scored = np.array([bool(sequence.clean[i]) and i > 0 for i in indices])
    results = evaluate(images, sequence.corners[indices], scored, template, matchers, baseline, on_frame)
    return {"dataset": Path(folder).name, "template_px": [int(template.shape[1]), int(template.shape[0])],
            "step": step, "results": results}


def evaluate(images: list[np.ndarray], truth: np.ndarray, scored: np.ndarray, template: np.ndarray,
             matchers=("sift", "klt"), baseline: bool = True, on_frame: Callable[[], None] | None = None,
             baseline_scored_only: bool = False) -> list[dict]:
    """Every frame in order through a fresh ``Perception`` per matcher (the service's defaults)
    and the baseline, scored on the frames ``scored`` marks against ``truth`` (N, 4, 2): one
    ``score`` dict per method, the baseline last. ``baseline_scored_only``: run the stateless
    baseline on the scored frames alone (its scores are the same; its time per frame is then
    over those frames)."""
    from services.perception.perception_config import PerceptionConfig
    from services.perception.pipeline import Perception, build_template

    methods = {m: Perception(build_template(m, template, 1.0), None, PerceptionConfig(matcher=m)) for m in matchers}
    plain = PlainSift(template) if baseline else None
    names = list(methods) + ([plain.name] if plain else [])
    errors, times, detected = ({n: [] for n in names} for _ in range(3))
    # Interleaved frame by frame, so that a change of the machine's load hits every method alike.
    for k, image in enumerate(images):
        outcomes = {}
        for name, perception in methods.items():
            d = perception.process(image, timestamp=float(k))
            outcomes[name] = (d.corners if d.detected else None, d.processing_ms)
        if plain and (scored[k] or not baseline_scored_only):
            outcomes[plain.name] = plain.corners_in(image)
        for name, (corners, ms) in outcomes.items():
            times[name].append(ms)
            detected[name].append(corners is not None)
            if scored[k]:
                errors[name].append(alignment_error(corners, truth[k]))
        if on_frame:
            on_frame()
    results = [score(n, errors[n], times[n], sum(detected[n]), len(times[n])) for n in names]
    if plain:
        for r in results:
            r["speed_vs_plain"] = results[-1]["ms"] / r["ms"] if r["ms"] > 0 else 0.0
    return results


def markdown(report: dict) -> str:
    """The README table of a report."""
    rows = ["| method | precision (<= 5 px) | median px | max px | ms/frame | speed vs plain |", "|---|---|---|---|---|---|"]
    for r in report["results"]:
        rows.append(f"| {r['method']} | {100 * r['precision']:.0f} % ({r['scored']} frames) | {r['median_error_px']:.2f} | "
                    f"{r['max_error_px']:.2f} | {r['ms']:.0f} | {r.get('speed_vs_plain', 1.0):.2f}x |")
    return "\n".join(rows)
