"""Drawing a detection on its frame (``follow track --out``): the template's quad, its
centroid, the inliers, the pipeline's state (source or the reason for no detection) and
the pose. Pure function over numpy images; OpenCV draws."""
from __future__ import annotations

import cv2
import numpy as np

from services.perception.pipeline import Detection

GREEN, RED, YELLOW, WHITE = (0, 220, 0), (0, 0, 255), (0, 220, 255), (255, 255, 255)


def draw_detection(image: np.ndarray, detection: Detection, label: str = "") -> np.ndarray:
    """A BGR copy of ``image`` with ``detection`` drawn on it."""
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    scale = max(0.4, out.shape[0] / 720.0)
    thick = max(1, round(2 * scale))
    if detection.detected and detection.corners is not None:
        quad = np.rint(detection.corners).astype(np.int32)
        cv2.polylines(out, [quad], True, GREEN, thick, cv2.LINE_AA)
        cv2.circle(out, tuple(quad[0]), 3 * thick, YELLOW, -1)  # the template's top-left corner
        for x, y in np.asarray(detection.extra.get("inlier_pts", np.zeros((0, 2)))):
            cv2.circle(out, (int(round(x)), int(round(y))), thick, YELLOW, -1)
        u, v = detection.centroid
        cv2.drawMarker(out, (int(round(u)), int(round(v))), RED, cv2.MARKER_CROSS, int(20 * scale), thick)
        state = f"{detection.source}: {detection.inliers}/{detection.matches} inliers, certainty {detection.certainty:.2f}"
    else:
        state = f"not detected: {detection.reason}"
    lines = [f"{label}  {state}" if label else state, f"{detection.processing_ms:.1f} ms"]
    if detection.pose is not None:
        roll, pitch, yaw = np.degrees(detection.pose.angles)
        lines.append(f"t = ({detection.pose.tx:+.3f}, {detection.pose.ty:+.3f}, {detection.pose.tz:.3f}) m  yaw {yaw:+.1f} deg")
    for i, text in enumerate(lines):
        origin = (int(10 * scale), int((28 + 26 * i) * scale))
        cv2.putText(out, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
        cv2.putText(out, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.6 * scale, GREEN if detection.detected else WHITE, thick, cv2.LINE_AA)
    return out
