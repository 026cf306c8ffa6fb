"""The ``[perception]`` config section's algorithm part (service.py's section adds the files):
the matcher, pose method, refinement, windowing and plausibility settings the pipeline
(pipeline.py) runs with, and their checks."""
from __future__ import annotations

import msgspec

from services.perception.matchers import MATCHERS
from services.perception.matchers.base import MIN_TEMPLATE_FEATURES
from services.perception.pose import POSE_METHODS


REFINEMENTS = ("none", "lk", "ecc")


class PerceptionConfig(msgspec.Struct, forbid_unknown_fields=True):
    """The ``[perception]`` config section's algorithm part (service.py adds the files)."""

    #: klt: pyramidal LK tracks between SIFT detections (re-initialised from SIFT when they thin
    #: out); measured faster than per-frame SIFT with no loss of precision (docs/perception.md)
    matcher: str = "klt"
    pose_method: str = "best"
    homography: str = "magsac"
    threshold_px: float = 3.0
    #: the ideal feature count of the certainty (thesis: 400); 0 = the template's own count
    ideal_features: int = 0
    #: template warps (template.WARP_PRESETS); empty = the matcher's default
    warps: str = ""
    #: fewest descriptor features per searched window; the budget grows with the window's size
    #: relative to the target's expected size (feature_budget)
    max_features: int = 500
    min_inliers: int = 10
    #: a detection needs at least this share of the template's feature count as inliers (plausibility.py)
    min_inlier_fraction: float = 0.01
    #: projected template corners may lie this fraction of the image size outside it (plausibility.py)
    outside_margin: float = 0.5
    #: largest change of the projected area / aspect ratio between consecutive detections
    max_area_change: float = 2.0
    max_aspect_change: float = 1.5
    #: fewest features of the fronto-parallel template (the one floor; follow enrol's
    #: --min-features, default 30, is the stricter advice at enrolment)
    min_template_features: int = MIN_TEMPLATE_FEATURES
    #: views more oblique than this (normal vs line of sight) are refused as implausible
    max_view_angle_deg: float = 80.0
    #: windowing on (thesis 3.2.5); off = the whole frame every time (the baseline)
    use_roi: bool = True
    roi_grow: float = 2.0 / 3.0
    roi_max_pixels: int = 240 * 180
    #: after a loss (search.py): the whole frame is searched downsampled to at most this many
    #: pixels, and the last detected box grown by ``lost_grow``
    search_max_pixels: int = 320 * 240
    lost_grow: float = 2.0
    klt_min_inlier_ratio: float = 0.6
    klt_min_tracks: int = 20
    #: most KLT tracks seeded (Shi-Tomasi corners on the projected template)
    klt_max_tracks: int = 200
    klt_reseed_fraction: float = 0.5
    #: most consecutive tracked frames the template alignment does not confirm (refine "lk")
    #: before the descriptors re-detect: tracks alone drift (docs/perception.md)
    klt_max_unanchored: int = 2
    max_range_m: float = 30.0
    #: the expected RMS corner error a detection's points must support (support.py), for
    #: ``support_sigma_px`` of localisation noise per point: the richest model within it is
    #: used (the homography, else an affine or similarity change of the last frame's)
    support_bound_px: float = 3.0
    support_sigma_px: float = 1.0
    #: homography refinement before the pose: "none"; "lk" (sparse Lucas-Kanade alignment of the
    #: template's corners on the target, alignment.py: sub-pixel, drift-free, a few ms); or "ecc"
    #: (dense photometric alignment, homography.refine_homography_ecc: sub-pixel, costs 5-20 ms)
    refine: str = "lk"
    ecc_iterations: int = 30
    #: LK pyramid levels above the finest (cv2's maxLevel) when the template is aligned to an H
    #: fitted to this frame's points (tracks or descriptors, refine "lk"); the alignment from the
    #: last frame's H always uses alignment.LEVELS (2). 1 costs about a fifth less per alignment
    #: but lost blurred and shaken frames of the stress benchmark (docs/perception.md, session 11)
    align_fitted_max_level: int = 2
    #: tracks the template did not confirm measure the yaw when they cover this share of a 4 x 4
    #: grid over the template (module docstring, "Yaw"); 0: always
    yaw_track_coverage: float = 0.75

    def validate(self) -> None:
        if self.matcher not in MATCHERS:
            raise ValueError(f"matcher {self.matcher!r}: use one of {', '.join(MATCHERS)}")
        if self.pose_method not in POSE_METHODS:
            raise ValueError(f"pose_method {self.pose_method!r}: use one of {', '.join(POSE_METHODS)}")
        if self.ideal_features < 0 or self.max_features < 10 or self.min_inliers < 4:
            raise ValueError("ideal_features >= 0, max_features >= 10 and min_inliers >= 4 required")
        if self.klt_max_unanchored < 0:
            raise ValueError("klt_max_unanchored >= 0 required")
        if self.klt_max_tracks < max(self.klt_min_tracks, 4):
            raise ValueError("klt_max_tracks >= klt_min_tracks (and 4) required")
        if not (0 <= self.align_fitted_max_level <= 5 and 0 <= self.yaw_track_coverage <= 1):
            raise ValueError("align_fitted_max_level in [0, 5] and yaw_track_coverage in [0, 1] required")
        if self.refine not in REFINEMENTS or not 1 <= self.ecc_iterations <= 500:
            raise ValueError(f"refine {self.refine!r}: use one of {', '.join(REFINEMENTS)} (ecc_iterations 1..500)")
        if not (0 <= self.min_inlier_fraction < 1 and self.outside_margin >= 0 and self.max_area_change > 1
                and self.max_aspect_change > 1 and self.min_template_features >= 4):
            raise ValueError("min_inlier_fraction in [0, 1), outside_margin >= 0, max_area_change > 1, "
                             "max_aspect_change > 1 and min_template_features >= 4 required")
        if not (self.support_bound_px > 0 and self.support_sigma_px > 0):
            raise ValueError("support_bound_px > 0 and support_sigma_px > 0 required")
        if not (0 <= self.roi_grow <= 4 and 0 <= self.lost_grow <= 8 and self.roi_max_pixels >= 64 * 48
                and self.search_max_pixels >= 64 * 48 and self.threshold_px > 0):
            raise ValueError("roi_grow in [0, 4], lost_grow in [0, 8], roi_max_pixels and search_max_pixels >= 3072 "
                             "and threshold_px > 0 required")


def algorithm_config(config: PerceptionConfig) -> PerceptionConfig:
    """The algorithm part of ``config`` (the service's section extends this one with its files)."""
    return PerceptionConfig(**{name: getattr(config, name) for name in PerceptionConfig.__struct_fields__})
