"""The per-frame perception pipeline (thesis 3.7, figure 3.34): undistort, search the ROI,
match, robust homography, pose, certainty, next ROI. State across frames lives in
:class:`Perception` (ROI, KLT tracks, the previous rotation for pose disambiguation).

Windowing (3.2.5): after a detection the next search covers the detected box grown by
``roi_grow`` (2/3) of its width and height (a third on each side), downsampled when it
holds more than ``roi_max_pixels``. After a loss, search.py's plan: each search costs about
one window (the last-seen place, the whole frame downsampled, a full-resolution quarter in
turn), so a loss never stalls the frame rate.

Yaw (``Detection.yaw_measured``): only a full homography of this frame's points measures it (an
affine or similarity change of the last frame's, support.py, keeps that one's perspective; tracks
the template did not confirm follow an occluder's edge unless they cover ``yaw_track_coverage``);
the others place the target, fused as position only (docs/perception.md, session 12).

Certainty (4.2) = inliers / ideal feature count, clipped to [0, 1]; the weight of the
tracker's R_k (3.5) is w = 1 - n_i / n_t (n_i inliers, n_t matches).
PTU errors (3.6): pan = -atan((u - cx) / fx), tilt = -atan((v - cy) / fy) for the
reprojected template centroid (u, v): positive left / up, REP-103 like the PTU.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from services.perception.alignment import align_to_template, template_levels
from services.perception.camera import UndistortedFrame, Undistorter
from services.perception.homography import check_homography, estimate_homography, project, refine_homography_ecc
from services.perception.matchers import DEFAULT_WARPS, KltTracker, grid_coverage, make_matcher
from services.perception.matchers.base import Correspondences, require_features
from services.perception.plausibility import implausible, inlier_floor
from services.perception.perception_config import PerceptionConfig
from services.perception.pose import Pose, PoseError, pose_from_homography, yaw_sigma
from services.perception.search import bounding_box, grow_box, search_region
from services.perception.support import supported_model
from services.perception.template import Template, TemplateError, as_gray
from shared.camera import CameraFileError, CameraModel


@dataclass
class Detection:
    detected: bool
    reason: str = ""
    H: np.ndarray | None = None
    pose: Pose | None = None
    inliers: int = 0
    matches: int = 0
    certainty: float = 0.0
    weight: float = 1.0
    roi: tuple[int, int, int, int] = (0, 0, 0, 0)
    centroid: tuple[float, float] = (0.0, 0.0)
    corners: np.ndarray | None = None
    pan_error_rad: float = 0.0
    tilt_error_rad: float = 0.0
    processing_ms: float = 0.0
    matcher: str = ""
    yaw_measured: bool = False  # False: the target placed, its yaw not measured (module docstring)
    yaw_sigma_rad: float = math.inf  # the yaw's first-order standard deviation (pose.yaw_sigma)
    source: str = ""  # which path produced it: "klt", "aligned" (the template from the last H) or a search.py region kind ("roi", "window", "centre", "coarse", "tile", "full")
    timestamp: float = 0.0
    extra: dict = field(default_factory=dict)


def check_frame(image) -> np.ndarray:
    """The frame as uint8 gray, or TemplateError for empty/non-finite/odd arrays."""
    if not isinstance(image, np.ndarray):
        raise TemplateError(f"frame is a {type(image).__name__}, not an image")
    gray = as_gray(image)
    if min(gray.shape) < 16:
        raise TemplateError(f"frame of {gray.shape[1]}x{gray.shape[0]} px is too small")
    return gray


class Perception:
    """Stateful pipeline over frames of one camera for one enrolled template."""

    def __init__(self, template: Template, camera: CameraModel | None = None, config: PerceptionConfig | None = None):
        self.config = config or PerceptionConfig()
        self.config.validate()
        self.template = template
        self.matcher = make_matcher(self.config.matcher, self.config.max_features)
        base_count = self.matcher.prepare(template)
        require_features(base_count, self.config.matcher, self.config.min_template_features)
        self.template_features = base_count
        self.ideal_features = self.config.ideal_features or max(base_count, 1)
        self.min_inliers = inlier_floor(base_count, self.config.min_inliers, self.config.min_inlier_fraction)
        self.undistort = Undistorter(camera) if camera is not None else None
        self.klt = KltTracker(self.config.klt_max_tracks) if self.config.matcher == "klt" else None
        self.levels = template_levels(template.image) if self.config.refine == "lk" else []
        self.roi: tuple[int, int, int, int] | None = None
        self.prior_R: np.ndarray | None = None
        self.previous_quad: np.ndarray | None = None  # the last frame's detection, for the jump checks
        #: the last detection's homography (the prior of a change fitted to a few points, support.py)
        self.previous_H: np.ndarray | None = None
        #: after a loss (search.py): the last detection before it, the searches since, and
        #: whether any frame was searched yet
        self.lost_quad: np.ndarray | None = None
        self.lost_H: np.ndarray | None = None
        self.attempt = 0
        self.searched = False
        self.unanchored = 0  # consecutive KLT detections the template alignment did not confirm
        #: the frame being processed and the one before (the KLT tracks' previous image), each
        #: undistorted box by box as the steps read it (camera.py); None without a lens to undo
        self._frame: UndistortedFrame | None = None
        self._previous_frame: UndistortedFrame | None = None

    def reset(self) -> None:
        """Forget the target: the next search is an acquisition of the whole frame."""
        self.roi, self.prior_R, self.previous_quad, self.lost_quad, self.attempt, self.searched = None, None, None, None, 0, False
        self.previous_H, self.lost_H = None, None
        if self.klt:
            self.klt.reset()

    def _miss(self) -> None:
        """A frame without the target: remember where it was last seen for the search plan."""
        if self.previous_quad is not None:  # the first miss after a detection
            self.lost_quad, self.lost_H, self.attempt = self.previous_quad, self.previous_H, 0
        else:
            self.attempt += 1
        self.roi, self.prior_R, self.previous_quad, self.previous_H, self.searched = None, None, None, None, True
        if self.klt:
            self.klt.reset()

    # -- one frame ---------------------------------------------------------------------
    def process(self, image: np.ndarray, timestamp: float | None = None) -> Detection:
        start = time.perf_counter()
        stamp = time.time() if timestamp is None else timestamp
        try:
            gray = check_frame(image)
        except TemplateError as error:
            return self._finish(Detection(False, f"bad frame: {error}"), start, stamp)
        camera, frame = None, None
        if self.undistort is not None:
            try:
                frame, camera = self.undistort.frame(gray)
            except CameraFileError as error:
                return self._finish(Detection(False, f"camera: {error}"), start, stamp)
            gray = frame.image
        self._previous_frame, self._frame = self._frame, frame
        height, width = gray.shape
        detection = None
        if self.klt is not None and self.klt.active:
            self._readable_for_tracks(gray)
            detection = self._try_klt(gray, camera)
        if detection is None and self.klt is not None and self.previous_H is not None and self.levels:
            detection = self._try_alignment(gray, camera)
        if detection is None:
            detection = self._search(gray, camera, width, height)
        if detection.detected:
            self.roi = grow_box(bounding_box(detection.corners), self.config.roi_grow, width, height)
            if self.roi[2] < 16 or self.roi[3] < 16 or not self.config.use_roi:
                self.roi = None
            if self.klt is not None and detection.source != "klt":
                self._seed(gray, detection.H)
                self.unanchored = 0
            if detection.pose is not None:
                self.prior_R = detection.pose.R
            self.previous_quad, self.previous_H = detection.corners, detection.H
            self.lost_quad, self.lost_H, self.attempt, self.searched = None, None, 0, True
        else:
            self._miss()
        return self._finish(detection, start, stamp)

    def _finish(self, detection: Detection, start: float, stamp: float) -> Detection:
        detection.processing_ms = (time.perf_counter() - start) * 1000.0
        detection.matcher = self.config.matcher
        detection.timestamp = stamp
        return detection

    def _search(self, gray: np.ndarray, camera, width: int, height: int) -> Detection:
        cfg = self.config
        tw, th = self.template.size
        region = search_region(self.attempt, width, height, self.template.size, self.roi, self.previous_quad, self.lost_quad,
                               roi_max_pixels=cfg.roi_max_pixels, search_max_pixels=cfg.search_max_pixels,
                               lost_grow=cfg.lost_grow, acquire=not self.searched or not cfg.use_roi)
        x, y, w, h = region.box
        scale = region.scale
        if self._frame is not None:
            self._frame.ensure((x, y, x + w, y + h))
        crop = gray[y:y + h, x:x + w]
        if scale < 1.0:
            crop = cv2.resize(crop, (max(1, round(w * scale)), max(1, round(h * scale))), interpolation=cv2.INTER_AREA)
        # The target shows about as many features as the template at the template's scale, fewer when smaller.
        target_features = self.template_features * min(1.0, scale * scale * region.target_area / (tw * th))
        budget = feature_budget(target_features, w * h, region.target_area, cfg.max_features)
        corr = self.matcher.match(self.template, crop, budget).mapped(scale, (x, y))
        return self._estimate(corr, camera, region.box, region.kind, gray)

    def _try_klt(self, gray: np.ndarray, camera) -> Detection | None:
        """Track; None (fall back to the descriptor matcher) when the tracks are no longer trustworthy."""
        corr = self.klt.track(gray)
        if len(corr) < self.config.klt_min_tracks:
            return None
        height, width = gray.shape
        detection = self._estimate(corr, camera, (0, 0, width, height), "klt", gray)
        if not detection.detected or detection.inliers < self.config.klt_min_tracks:
            return None
        # A low inlier ratio says the tracks are failing, unless the template itself confirms
        # the fit from the surviving ones: part of the target hidden (the hidden part's tracks
        # slide onto the occluder and are outliers), the rest still tracked.
        if detection.inliers / max(1, detection.matches) < self.config.klt_min_inlier_ratio and not detection.extra["aligned"]:
            return None
        # Tracks follow the last frame, not the template: a few frames the template does not
        # confirm are bridged, more would drift (light, blur); the descriptors re-anchor then.
        self.unanchored = 0 if detection.extra["anchored"] else self.unanchored + 1
        if self.unanchored > self.config.klt_max_unanchored:
            return None
        self.klt.keep(detection.extra.pop("inlier_mask"))
        if self.config.refine == "lk":  # tracks re-anchored on the template-aligned H: no drift
            self.klt.points = project(detection.H, self.klt.template_pts).astype(np.float32)
        fraction = self.config.klt_reseed_fraction
        if len(self.klt.points) < fraction * self.klt.seeded or self.klt.coverage(self.template.size) < fraction * self.klt.seeded_coverage:
            self._seed(gray, detection.H)
        return detection

    # -- what each step reads of a frame undistorted box by box (camera.py) ---------------
    def _readable_for_tracks(self, gray: np.ndarray) -> None:
        """The KLT tracks' crop (klt.crop), in this frame and in the previous one (the tracks'
        previous image is always the frame processed last: seeded or tracked there)."""
        if self._frame is None:
            return
        box = self.klt.crop(gray.shape)
        self._frame.ensure(box)
        if self._previous_frame is not None and self.klt.prev is self._previous_frame.image:
            self._previous_frame.ensure(box)

    def _prepare_warp(self, M: np.ndarray, size: tuple[int, int]) -> None:
        if self._frame is not None:
            self._frame.ensure_warp(M, size)

    def _seed(self, gray: np.ndarray, H: np.ndarray) -> None:
        """klt.seed on this frame: its corner detector reads the projected template (eroded by 3 px)
        and 3 px around for its eigenvalues' window and local maxima: the box of the template's
        corners grown by 4 px covers it."""
        if self._frame is not None:
            self._frame.ensure_points(project(H, self.template.corners), 4)
        self.klt.seed(self.template, gray, H)

    def _try_alignment(self, gray: np.ndarray, camera) -> Detection | None:
        """The template aligned from the last frame's homography (alignment.py), or None (search);
        the klt matcher's step between its tracks and the descriptors. Frame-to-frame tracks die where the view changes between frames faster than the target
        moves (a motion blur whose direction changes with every shake); the template, matched
        at a coarser level when the view is blurred, still aligns, and a few milliseconds'
        alignment anchored to the template replaces a search that finds few features in a
        blurred window."""
        aligned = align_to_template(self.levels, gray, self.previous_H, prepare=self._prepare_warp)
        if aligned is None:
            return None
        corr = Correspondences(aligned.template_pts, aligned.image_pts, aligned.tracked)
        height, width = gray.shape
        detection = self._estimate(corr, camera, (0, 0, width, height), "aligned", gray)
        return detection if detection.detected else None

    def _refine(self, H: np.ndarray, gray: np.ndarray) -> np.ndarray:
        """ECC refinement of H on the target's bounding box (grown by a few pixels)."""
        height, width = gray.shape
        quad = project(H, self.template.corners)
        x0, y0 = (max(0, int(np.floor(v)) - 4) for v in quad.min(axis=0))
        x1, y1 = min(width, int(np.ceil(quad[:, 0].max())) + 4), min(height, int(np.ceil(quad[:, 1].max())) + 4)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return H
        shift = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1.0]])
        if self._frame is not None:
            self._frame.ensure((x0, y0, x1, y1))
        refined = refine_homography_ecc(self.template.image, gray[y0:y1, x0:x1], shift @ H, self.config.ecc_iterations)
        return np.linalg.inv(shift) @ refined

    def _estimate(self, corr: Correspondences, camera, roi, source: str, gray: np.ndarray) -> Detection:
        cfg = self.config
        base = dict(matches=len(corr), roi=tuple(int(v) for v in roi), source=source)
        floor = self.min_inliers
        fit = estimate_homography(corr.template_pts, corr.image_pts, cfg.homography, cfg.threshold_px, min_inliers=floor) if len(corr) >= floor else None
        if fit is None:
            return Detection(False, f"no homography with {floor} inliers from {len(corr)} matches", **base)
        reason = check_homography(fit.H, self.template.size)
        if reason:
            return Detection(False, reason, inliers=fit.n_inliers, **base)
        H = fit.H
        template_pts, image_pts = corr.template_pts[fit.inliers], corr.image_pts[fit.inliers]
        if cfg.refine == "ecc":
            H = self._refine(H, gray)
            image_pts = project(H, template_pts)  # the refined homography's own correspondences
        anchored = source != "klt" or cfg.refine != "lk"  # matched to the template, or refined against it
        aligned = (align_to_template(self.levels, gray, H, prepare=self._prepare_warp, max_level=cfg.align_fitted_max_level)
                   if cfg.refine == "lk" else None)
        if aligned is not None:
            anchored = True
            if aligned.refined:
                H, template_pts, image_pts = aligned.H, aligned.template_pts, aligned.image_pts
        prior = self.previous_H if self.previous_H is not None else self.lost_H
        supported = supported_model(H, template_pts, image_pts, self.template.corners, prior,
                                    cfg.support_sigma_px, cfg.support_bound_px, cfg.threshold_px)
        if supported is None:
            return Detection(False, f"{len(template_pts)} points too clustered to place the target's corners within "
                                    f"{cfg.support_bound_px:g} px", inliers=fit.n_inliers, **base)
        H, template_pts, image_pts = supported.H, template_pts[supported.inliers], image_pts[supported.inliers]
        corners = project(H, self.template.corners)
        reason = implausible(corners, gray.shape[::-1], self.previous_quad, cfg.outside_margin, cfg.max_area_change, cfg.max_aspect_change)
        if reason:
            return Detection(False, reason, inliers=fit.n_inliers, **base)
        u, v = project(H, self.template.centre[None, :])[0]
        pose, pan, tilt = None, 0.0, 0.0
        if camera is not None:
            try:
                pose = pose_from_homography(H, camera.K, self.template.plane, cfg.pose_method,
                                            template_pts, image_pts, self.prior_R)
            except PoseError as error:
                return Detection(False, f"pose: {error}", inliers=fit.n_inliers, **base)
            if pose.tz > cfg.max_range_m:
                return Detection(False, f"implausible range {pose.tz:.1f} m", inliers=fit.n_inliers, **base)
            normal = pose.R[:, 2] / np.linalg.norm(pose.R[:, 2])
            view_angle = math.degrees(math.acos(min(1.0, float(normal @ pose.t) / float(np.linalg.norm(pose.t)))))
            if view_angle > cfg.max_view_angle_deg:
                return Detection(False, f"implausibly oblique view ({view_angle:.0f} deg)", inliers=fit.n_inliers, **base)
            pan, tilt = -math.atan((u - camera.cx) / camera.fx), -math.atan((v - camera.cy) / camera.fy)
        n_i, n_t, coverage = fit.n_inliers, max(1, len(corr)), grid_coverage(template_pts, self.template.size)
        sigma = yaw_sigma(pose, camera.K, self.template.plane, template_pts, cfg.support_sigma_px) if pose else math.inf
        # a yaw sigma of pi or more: nothing is known of it, however the points were found
        measured = (pose is not None and supported.model == "homography" and (anchored or coverage >= cfg.yaw_track_coverage)
                    and sigma < math.pi)
        return Detection(
            True, "", H, pose, n_i, len(corr),
            certainty=min(1.0, n_i / self.ideal_features), weight=min(1.0, max(0.0, 1.0 - n_i / n_t)),
            roi=base["roi"], centroid=(float(u), float(v)), corners=corners,
            pan_error_rad=pan, tilt_error_rad=tilt, source=source,
            yaw_measured=measured, yaw_sigma_rad=sigma,
            extra={"inlier_mask": fit.inliers, "inlier_pts": image_pts, "anchored": anchored, "aligned": aligned is not None,
                   "model": supported.model, "corner_error_px": supported.corner_error_px, "coverage": coverage},
        )


#: most descriptor features detected in one search (the matching cost grows with it)
MAX_BUDGET = 20000


def feature_budget(target_features: float, searched_px: float, target_px: float, minimum: int) -> int:
    """Descriptor features to detect in a search of ``searched_px`` pixels for a target expected
    to cover ``target_px`` of them and to show ``target_features``: that count scaled by the ratio of the areas,
    with 50 % to spare for the background's competing features; at least ``minimum``. A fixed
    budget spends itself on the background when the target is a small part of the frame."""
    wanted = 1.5 * max(target_features, 1.0) * searched_px / max(target_px, 1.0)
    return int(min(MAX_BUDGET, max(minimum, math.ceil(wanted))))


def build_template(matcher: str, image: np.ndarray, width_m: float, box=None, warps: str = "") -> Template:
    """Enrol ``image`` with the warps ``matcher`` wants (or ``warps``)."""
    from services.perception.template import enrol

    return enrol(image, box=box, width_m=width_m, warps=warps or DEFAULT_WARPS.get(matcher, "none"))
