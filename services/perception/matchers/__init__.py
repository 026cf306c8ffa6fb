"""Matchers behind one interface (base.Matcher), by name.

- ``sift``: SIFT (the substitute for the thesis's SURF), template as enrolled;
- ``asift``: SIFT on a template enrolled with the full ASIFT lattice of affine views;
- ``orb``: ORB, fast binary features;
- ``ferns``: Ozuysal's random-ferns classifier (numpy);
- ``klt``: pyramidal Lucas-Kanade tracking, re-initialised by a descriptor matcher
  (a tracker, not a Matcher: see klt.KltTracker and pipeline.Perception).
"""
from __future__ import annotations

from services.perception.matchers.base import Correspondences, Matcher
from services.perception.matchers.descriptors import DescriptorMatcher
from services.perception.matchers.ferns import FernsMatcher
from services.perception.matchers.klt import KltTracker, grid_coverage

MATCHERS = ("sift", "asift", "orb", "klt", "ferns")
#: Template warps each matcher wants by default (template.WARP_PRESETS).
DEFAULT_WARPS = {"sift": "yaw", "asift": "asift", "orb": "yaw", "klt": "yaw", "ferns": "none"}


def make_matcher(name: str, max_features: int = 1000) -> Matcher:
    """A descriptor/classifier matcher by name (``klt`` gets its re-initialiser, SIFT)."""
    if name in ("sift", "asift", "klt"):
        return DescriptorMatcher("sift", max_features=max_features)
    if name == "orb":
        return DescriptorMatcher("orb", max_features=max_features)
    if name == "ferns":
        return FernsMatcher()
    raise ValueError(f"unknown matcher {name!r}; use one of {', '.join(MATCHERS)}")


__all__ = ["Correspondences", "Matcher", "DescriptorMatcher", "FernsMatcher", "KltTracker", "grid_coverage", "MATCHERS", "DEFAULT_WARPS", "make_matcher"]
