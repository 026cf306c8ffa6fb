"""Descriptor matchers: SIFT (the substitute for the thesis's SURF, 3.2.2) and ORB (fast).

Template features are pooled over the enrolled views (template.py) and stored in
template pixels. Matching is nearest neighbour with Lowe's ratio test, where the
second neighbour is the nearest one that is a *different* template point (more than
``distinct_px`` away from the first): with several views the two nearest neighbours are
often the same physical point seen in two views, which a plain ratio test would reject.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from services.perception.matchers.base import Correspondences
from services.perception.template import Template


@dataclass
class FeatureSet:
    pts: np.ndarray          # (N, 2) template pixels
    descriptors: np.ndarray  # (N, D)
    base_count: int          # features of the fronto-parallel view alone

    @functools.cached_property
    def l2_train(self) -> tuple[np.ndarray, np.ndarray]:
        """The descriptors as float32 and their squared norms (the exact L2 product's constant half)."""
        train = self.descriptors.astype(np.float32)
        return train, np.einsum("ij,ij->i", train, train)

    def near(self, distinct_px: float) -> np.ndarray:
        """(N, N) bool: template point j lies within ``distinct_px`` of point i (not a distinct
        point for the ratio test), from the same offsets pts[j] - pts[i] the k lists compare."""
        cache = self.__dict__.setdefault("_near", {})
        if distinct_px not in cache:
            offsets = self.pts[None, :, :] - self.pts[:, None, :]
            cache[distinct_px] = ~(np.hypot(offsets[..., 0], offsets[..., 1]) > distinct_px)
        return cache[distinct_px]


def distinct_second(pts: np.ndarray, idx: np.ndarray, dist: np.ndarray, distinct_px: float) -> np.ndarray:
    """Per row of k lists (``idx``, ``dist``: nearest first, -1 / inf where a list is short):
    the distance of the first neighbour at a template point (``pts``) more than ``distinct_px``
    from the first neighbour's, or inf when the list holds none."""
    offsets = pts[np.maximum(idx, 0)] - pts[np.maximum(idx[:, :1], 0)]
    distinct = (np.hypot(offsets[..., 0], offsets[..., 1]) > distinct_px) & (idx >= 0)
    distinct[:, 0] = False
    return np.where(distinct.any(axis=1), dist[np.arange(len(idx)), np.argmax(distinct, axis=1)], np.inf)


class DescriptorMatcher:
    """SIFT or ORB detection + brute-force kNN matching with a distinct-point ratio test."""

    def __init__(self, kind: str = "sift", max_features: int = 1000, ratio: float | None = None, distinct_px: float = 4.0):
        if kind not in ("sift", "orb"):
            raise ValueError(f"unknown descriptor {kind!r}")
        self.name = kind
        self.kind = kind
        self.max_features = max_features
        self.ratio = ratio if ratio is not None else (0.8 if kind == "sift" else 0.85)
        self.distinct_px = distinct_px
        self._detector = self._make_detector(max_features)
        self._norm = cv2.NORM_L2 if kind == "sift" else cv2.NORM_HAMMING
        self._bf = cv2.BFMatcher(self._norm)
        self._flann = None  # built per template when its pooled SIFT set is large

    def _make_detector(self, n: int):
        if self.kind == "sift":
            # precise upscale: the default doubling of the first octave shifts keypoints by
            # half a pixel; fixing it took graf 1-3 from 4.6 to 3.3 px mean corner error.
            return cv2.SIFT_create(nfeatures=n, enable_precise_upscale=True)
        return cv2.ORB_create(nfeatures=n, scaleFactor=1.2, nlevels=8, edgeThreshold=15, patchSize=15, fastThreshold=10)

    def detect(self, image: np.ndarray, mask: np.ndarray | None = None, detector=None):
        """Keypoint pixel positions (N, 2) and descriptors of a gray image."""
        keypoints, descriptors = (detector or self._detector).detectAndCompute(image, mask)
        if descriptors is None or not keypoints:
            return np.zeros((0, 2)), None
        return np.array([k.pt for k in keypoints], dtype=np.float64), descriptors

    @property
    def _key(self) -> tuple:
        """Cache key on the template: features depend on the detector and its budget."""
        return ("descriptors", self.kind, self.max_features)

    def prepare(self, template: Template) -> int:
        key = self._key
        if key not in template.cache:
            # SIFT: the template gets a larger budget than a frame (extracted once). ORB: the
            # frame's budget per view; ORB finds many weak corners, and brute-force Hamming over
            # 9 views x 2000 of them cost 28 ms per frame for no more detections.
            # SIFT's fronto-parallel view keeps all its features (its budget follows its size,
            # as plain SIFT's would); each warped view gets a fixed one.
            detector = self._make_detector(max(2 * self.max_features, 2000) if self.kind == "sift" else self.max_features)
            whole = self._make_detector(0) if self.kind == "sift" else detector
            pts_all, desc_all, base = [], [], 0
            for index, view in enumerate(template.views):
                pts, desc = self.detect(view.image, view.mask, whole if index == 0 else detector)
                if desc is None:
                    continue
                if index == 0:
                    base = len(pts)
                pts_all.append(view.to_template(pts))
                desc_all.append(desc)
            pts = np.concatenate(pts_all) if pts_all else np.zeros((0, 2))
            desc = np.concatenate(desc_all) if desc_all else None
            template.cache[key] = FeatureSet(pts, desc, base)
        return template.cache[key].base_count

    def _nearest_and_distinct(self, features: FeatureSet, desc: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each query descriptor: its nearest template feature's index (-1 if none) and
        distance, and the distance of the nearest one at a *different* template point (more than
        ``distinct_px`` from the first) among the ``k`` nearest (inf when none is).

        SIFT: a FLANN k-d forest's k lists for the large pooled sets of the ASIFT lattice (brute
        force costs seconds there); else the exact L2 distances by one matrix product
        (|q|^2 + |t|^2 - 2 q.t; measured 2.8 against cv2.BFMatcher's 17 ms for 300 x 1386
        descriptors, one thread), reduced by two arg-minima instead of sorted k lists (the
        k lists' partition was two thirds of the matching's time; the same figures). ORB:
        brute-force Hamming k lists.
        """
        if self.kind == "sift" and len(features.pts) <= 6000:
            return self._nearest_dense(features, desc, k)
        if self.kind == "sift":
            if self._flann is None or self._flann[0] is not features:
                flann = cv2.FlannBasedMatcher({"algorithm": 1, "trees": 4}, {"checks": 64})
                flann.add([features.descriptors.astype(np.float32)])
                cv2.setRNGSeed(0)  # the randomised trees: the same forest, the same matches, in every process
                flann.train()
                self._flann = (features, flann)
            rows = self._flann[1].knnMatch(desc.astype(np.float32), k=k)
        else:
            rows = self._bf.knnMatch(desc, features.descriptors, k=k)
        idx = np.full((len(rows), k), -1, dtype=np.int64)
        dist = np.full((len(rows), k), np.inf)
        for i, row in enumerate(rows):
            for j, m in enumerate(row[:k]):
                idx[i, j], dist[i, j] = m.trainIdx, m.distance
        return idx[:, 0], dist[:, 0], distinct_second(features.pts, idx, dist, self.distinct_px)

    def _nearest_dense(self, features: FeatureSet, desc: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_nearest_and_distinct` from the whole (queries x template) matrix of squared
        distances: the nearest is its row's minimum; the nearest distinct one the minimum over
        the template points not near it, which is among the k nearest when fewer than k
        distances in the row are smaller (what sorted k lists of the matrix hold). Equal distances
        (SIFT's descriptors are whole numbers, so they occur) go to the lower template index,
        as a stable sort orders them."""
        train, train_sq = features.l2_train
        query = desc.astype(np.float32)
        # cv2.gemm, not numpy's matmul: it honours cv2.setNumThreads, where a multi-threaded
        # BLAS on two shared cores runs ten times slower than one thread.
        d2 = np.einsum("ij,ij->i", query, query)[:, None] + train_sq[None, :] - 2.0 * cv2.gemm(query, train, 1.0, None, 0.0, flags=cv2.GEMM_2_T)
        rows = np.arange(len(d2))
        best = np.argmin(d2, axis=1)
        best_d2 = d2[rows, best]
        d2_far = np.where(features.near(self.distinct_px)[best], np.float32(np.inf), d2)
        second_d2 = d2_far[rows, np.argmin(d2_far, axis=1)]
        ranked = np.count_nonzero(d2 < second_d2[:, None], axis=1) < k  # fewer than k nearer: in the k lists
        second = np.where(ranked & np.isfinite(second_d2), np.sqrt(np.maximum(second_d2, 0.0)), np.inf)
        return best, np.sqrt(np.maximum(best_d2, 0.0)), second

    def match(self, template: Template, image: np.ndarray, budget: int | None = None) -> Correspondences:
        self.prepare(template)
        features: FeatureSet = template.cache[self._key]
        n = budget or self.max_features
        if self.kind == "sift":
            self._detector.setNFeatures(n)
        else:
            self._detector.setMaxFeatures(n)
        pts, desc = self.detect(image)
        if desc is None or len(pts) < 2:
            return Correspondences.empty(len(pts))
        k = min(2 if len(template.views) == 1 else 8, len(features.pts))
        best, best_dist, second = self._nearest_and_distinct(features, desc, k)
        keep = (best >= 0) & (best_dist < self.ratio * second)  # no distinct second (inf): kept
        if not keep.any():
            return Correspondences.empty(len(pts))
        return Correspondences(features.pts[best[keep]], pts[keep], len(pts))
