"""Stress benchmark: the default pipeline against plain per-frame OpenCV SIFT on degraded
versions of a real clip with ground truth (experiments/degradations.py: blur, scale,
perspective, occlusion, light, compression, dropped frames), scored as POT scores trackers
(experiments/planar_tracking.py: precision at 5 px, median alignment error).

The template is rectified from the clean frame 1 (enrolled once, in good light); each
degraded clip runs every frame in order through a fresh ``Perception`` with the service's
defaults; the stateless baseline runs on the scored frames only (its scores do not depend
on the others). Run: ``follow bench stress --markdown`` (the README table).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np

from experiments.degradations import DEGRADATIONS, Clip
from experiments.planar_tracking import evaluate, load_sequence, template_of


def load_clip(folder: str | Path) -> tuple[Clip, np.ndarray]:
    """The POT sequence in ``folder`` as a clip (scored: clean annotations after frame 1) and its template."""
    sequence = load_sequence(folder)
    frames = [cv2.imread(str(p)) for p in sequence.frames]
    scored = sequence.clean.copy()
    scored[0] = False
    return Clip(frames, sequence.corners.copy(), scored), template_of(sequence)


def run(folder: str | Path, names: Iterable[str] | None = None, on_frame: Callable[[], None] | None = None) -> dict:
    """One row per degradation: the default pipeline and the baseline, each scored."""
    from services.perception.perception_config import PerceptionConfig

    default = PerceptionConfig().matcher
    clip, template = load_clip(folder)
    rows = []
    for name in names or DEGRADATIONS:
        degraded = DEGRADATIONS[name](clip)
        pipeline, plain = evaluate(degraded.frames, degraded.corners, degraded.scored, template, (default,), True,
                                   on_frame, baseline_scored_only=True)
        rows.append({"degradation": name, "frames": len(degraded.frames), "scored": int(degraded.scored.sum()),
                     "frame_px": [int(degraded.frames[0].shape[1]), int(degraded.frames[0].shape[0])],
                     "pipeline": pipeline, "plain": plain})
    return {"dataset": Path(folder).name, "matcher": default, "rows": rows}


def frames_of(folder: str | Path, names: Iterable[str] | None = None) -> int:
    """Frames ``run`` will process (for a progress bar): each degradation applied to a tiny
    stand-in clip of the sequence's length."""
    n = len(load_sequence(folder).frames)
    square = np.array([[8.0, 8.0], [24.0, 8.0], [24.0, 24.0], [8.0, 24.0]])
    dummy = Clip([np.zeros((32, 32, 3), np.uint8)] * n, np.tile(square, (n, 1, 1)), np.ones(n, bool))
    return sum(len(DEGRADATIONS[name](dummy).frames) for name in names or DEGRADATIONS)


def _cell(r: dict) -> str:
    median = r["median_error_px"]
    return f"{100 * r['precision']:.0f} % | {median:.2f}" if math.isfinite(median) else f"{100 * r['precision']:.0f} % | inf"


def markdown(report: dict) -> str:
    """The README table of a report."""
    m = report["matcher"]
    rows = [f"| degradation | scored frames | default ({m}) within 5 px | median px | plain SIFT within 5 px | median px | default ms/frame |",
            "|---|---|---|---|---|---|---|"]
    for row in report["rows"]:
        rows.append(f"| {row['degradation']} | {row['scored']} | {_cell(row['pipeline'])} | {_cell(row['plain'])} | {row['pipeline']['ms']:.0f} |")
    return "\n".join(rows)
