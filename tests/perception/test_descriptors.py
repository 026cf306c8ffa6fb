"""The descriptor matcher's nearest and nearest-distinct neighbours (matchers/descriptors.py)."""
import cv2
import numpy as np

from services.perception.matchers.descriptors import DescriptorMatcher, FeatureSet, distinct_second
from services.perception.template import as_gray, enrol


def squared_distances(features: FeatureSet, query: np.ndarray) -> np.ndarray:
    """The matcher's own float32 matrix of squared L2 distances (the same expression)."""
    train, train_sq = features.l2_train
    return np.einsum("ij,ij->i", query, query)[:, None] + train_sq[None, :] - 2.0 * cv2.gemm(query, train, 1.0, None, 0.0, flags=cv2.GEMM_2_T)


def sorted_lists(features: FeatureSet, query: np.ndarray, k: int, distinct_px: float):
    """The reference: sorted k lists of the matrix, reduced by distinct_second."""
    d2 = squared_distances(features, query)
    idx = np.argsort(d2, axis=1, kind="stable")[:, :k]
    dist = np.sqrt(np.maximum(np.take_along_axis(d2, idx, axis=1), 0.0))
    return idx[:, 0], dist[:, 0], distinct_second(features.pts, idx, dist, distinct_px)


def test_dense_reduction_equals_sorted_k_lists_on_real_descriptors(enrolment, render):
    image, width_m = enrolment
    template = enrol(image, width_m=width_m, warps="yaw")
    matcher = DescriptorMatcher("sift", max_features=800)
    matcher.prepare(template)
    features = template.cache[matcher._key]
    frame, _, _ = render(30.0, 2.0)
    _, desc = matcher.detect(as_gray(frame))
    assert len(desc) > 100 and len(features.pts) > 500
    for k in (2, 8):
        best, best_dist, second = matcher._nearest_dense(features, desc.astype(np.float32), k)
        ref_best, ref_dist, ref_second = sorted_lists(features, desc.astype(np.float32), k, matcher.distinct_px)
        np.testing.assert_array_equal(best, ref_best)
        np.testing.assert_array_equal(best_dist, ref_dist)
        np.testing.assert_array_equal(second, ref_second)
        assert np.isinf(second).any() and np.isfinite(second).any()  # both cases occur


def test_nearest_distinct_is_inf_beyond_the_k_nearest():
    # Template points 0-2 at one place, 3 far away; the query is nearest to 0, 1, 2, then 3.
    pts = np.array([[10.0, 10.0], [11.0, 10.0], [10.0, 12.0], [50.0, 50.0]])
    descriptors = np.zeros((4, 4), np.float32)
    descriptors[:, 0] = [1.0, 2.0, 3.0, 4.0]
    features = FeatureSet(pts, descriptors, 4)
    matcher = DescriptorMatcher("sift", distinct_px=4.0)
    query = np.zeros((1, 4), np.float32)
    best, best_dist, second = matcher._nearest_dense(features, query, 3)
    assert best[0] == 0 and best_dist[0] == 1.0 and np.isinf(second[0])  # point 3 is 4th: not in 3 lists
    best, best_dist, second = matcher._nearest_dense(features, query, 4)
    assert second[0] == 4.0  # within the 4 nearest: the distinct second
