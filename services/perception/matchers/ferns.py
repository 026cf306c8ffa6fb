"""Ferns: the semi-naive Bayesian keypoint classifier of Ozuysal, Calonder, Lepetit and Fua
(2010, "Fast keypoint recognition using random ferns"), thesis 3.2.3. Written in numpy
(OpenCV's FernClassifier left the main modules long ago).

Every template keypoint is a class c. A fern F_k is a group of S binary tests
f_j = [I(d_j1) < I(d_j2)] on pixel pairs around the keypoint; its S bits form an index
into 2^S leaves. Training renders many randomly warped views of the template (in-plane
rotation, scale, tilt in a random direction, noise), and counts for every fern how often
each class lands in each leaf. Classification is the semi-naive Bayes rule

    c* = argmax_c  sum_k log P(F_k | C = c),   P(F_k = leaf | c) = (N_leaf,c + 1) / (N_c + 2^S)

(a Dirichlet prior of one count per leaf keeps unseen leaves from vetoing a class).
Keypoints are FAST corners on a blurred image, both
when choosing the template's classes and at run time.

Limits: one image scale (the training warps span scales 0.6-1.5 of the template), so a
target much smaller or larger than the enrolled view is not recognised; the robust
homography rejects the misclassified keypoints.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from services.perception.matchers.base import Correspondences
from services.perception.template import Template


@dataclass
class FernModel:
    keypoints: np.ndarray   # (C, 2) template pixels, one class each
    offsets: np.ndarray     # (F, S, 2, 2) test pixel offsets (dx, dy) of each pair
    log_prob: np.ndarray    # (F, 2^S, C) float32
    base_count: int


class FernsMatcher:
    name = "ferns"

    def __init__(
        self,
        n_classes: int = 250,
        n_ferns: int = 24,
        depth: int = 10,
        patch: int = 31,
        n_views: int = 500,
        max_keypoints: int = 500,
        min_margin: float = 2.0,
        seed: int = 0,
    ):
        self.n_classes, self.n_ferns, self.depth, self.patch = n_classes, n_ferns, depth, patch
        self.n_views, self.max_keypoints, self.min_margin, self.seed = n_views, max_keypoints, min_margin, seed
        self._fast = cv2.FastFeatureDetector_create(threshold=12, nonmaxSuppression=True)

    # -- keypoints shared by training and run time ---------------------------------
    @staticmethod
    def _smooth(gray: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(gray, (0, 0), 1.2)

    def _corners(self, smooth: np.ndarray, count: int, mask: np.ndarray | None = None) -> np.ndarray:
        """The ``count`` strongest FAST corners (an absolute contrast threshold, so that a
        smooth, textureless template yields none rather than its best weak ones)."""
        keypoints = self._fast.detect(smooth, mask)
        if not keypoints:
            return np.zeros((0, 2))
        keypoints = sorted(keypoints, key=lambda k: -k.response)[:count]
        return np.array([k.pt for k in keypoints], dtype=np.float64)

    def _fern_indices(self, padded: np.ndarray, pts: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """Leaf index (N, F) of every fern for keypoints ``pts`` (N, 2) in an image padded by patch//2."""
        half = self.patch // 2
        p = np.rint(pts).astype(np.int64) + half
        x = p[:, 0, None, None, None] + offsets[None, ..., 0]  # (N, F, S, 2)
        y = p[:, 1, None, None, None] + offsets[None, ..., 1]
        values = padded[y, x]
        bits = values[..., 0] < values[..., 1]  # (N, F, S)
        return bits.astype(np.int64) @ (1 << np.arange(self.depth, dtype=np.int64))

    # -- training -------------------------------------------------------------------
    def prepare(self, template: Template) -> int:
        key = ("ferns", self.n_classes, self.n_ferns, self.depth, self.n_views, self.seed)
        if key not in template.cache:
            template.cache[key] = self._train(template)
        model: FernModel = template.cache[key]
        return min(model.base_count, len(model.keypoints))

    def _train(self, template: Template) -> FernModel:
        rng = np.random.default_rng(self.seed)
        half = self.patch // 2
        smooth = self._smooth(template.image)
        keypoints = self._corners(smooth, self.n_classes)
        C, F, S = len(keypoints), self.n_ferns, self.depth
        offsets = rng.integers(-half, half + 1, size=(F, S, 2, 2))
        if C == 0:
            return FernModel(keypoints, offsets, np.zeros((F, 1 << S, 0), np.float32), 0)
        h, w = template.image.shape
        centre = np.array([w / 2.0, h / 2.0])
        fern_base = (np.arange(F) * (1 << S) * C)[None, :]
        hits = []  # flat (fern, leaf, class) indices, counted once at the end
        for _ in range(self.n_views):
            angle = rng.uniform(-math.pi / 4, math.pi / 4)
            scale = math.exp(rng.uniform(math.log(0.6), math.log(1.5)))
            tilt = rng.uniform(1.0, 2.5)
            phi = rng.uniform(0, math.pi)
            Rphi = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
            Ra = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
            L = scale * Ra @ Rphi @ np.diag([1.0 / tilt, 1.0]) @ Rphi.T
            size = int(math.ceil(max(w, h) * 1.6 * scale)) + 2 * half
            out_centre = np.array([size / 2.0, size / 2.0])
            A = np.c_[L, out_centre - L @ centre]
            view = cv2.warpAffine(template.image, A, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            noise = rng.normal(0, 6.0, view.shape)
            view = self._smooth(np.clip(view + noise, 0, 255).astype(np.uint8))
            pts = keypoints @ L.T + A[:, 2]
            inside = np.all((pts >= half) & (pts < size - half - 1), axis=1)
            classes = np.flatnonzero(inside)
            padded = cv2.copyMakeBorder(view, half, half, half, half, cv2.BORDER_REPLICATE)
            leaves = self._fern_indices(padded, pts[classes], offsets)  # (n, F)
            flat = fern_base + leaves * C + classes[:, None]
            hits.append(flat.ravel())
        counts = 1.0 + np.bincount(np.concatenate(hits), minlength=F * (1 << S) * C).reshape(F, 1 << S, C)
        log_prob = np.log(counts / counts.sum(axis=1, keepdims=True)).astype(np.float32)
        return FernModel(keypoints, offsets, log_prob, C)

    # -- run time ---------------------------------------------------------------------
    def match(self, template: Template, image: np.ndarray, budget: int | None = None) -> Correspondences:
        """``budget`` is ignored: the ferns classify a fixed number of keypoints per frame."""
        self.prepare(template)
        model: FernModel = template.cache[("ferns", self.n_classes, self.n_ferns, self.depth, self.n_views, self.seed)]
        smooth = self._smooth(image)
        pts = self._corners(smooth, self.max_keypoints)
        if len(pts) == 0:
            return Correspondences.empty(0)
        half = self.patch // 2
        padded = cv2.copyMakeBorder(smooth, half, half, half, half, cv2.BORDER_REPLICATE)
        leaves = self._fern_indices(padded, pts, model.offsets)  # (N, F)
        scores = np.zeros((len(pts), model.log_prob.shape[2]), np.float32)
        for k in range(model.log_prob.shape[0]):
            scores += model.log_prob[k][leaves[:, k]]
        order = np.argsort(scores, axis=1)
        best, second = order[:, -1], order[:, -2]
        rows = np.arange(len(pts))
        margin = scores[rows, best] - scores[rows, second]
        keep = margin > self.min_margin
        # One keypoint per class: the most confident one.
        idx = np.flatnonzero(keep)
        idx = idx[np.argsort(-margin[idx])]
        _, first = np.unique(best[idx], return_index=True)
        idx = idx[first]
        return Correspondences(model.keypoints[best[idx]], pts[idx], len(pts))
