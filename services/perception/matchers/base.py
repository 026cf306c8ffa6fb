"""The matcher interface: template + image in, point correspondences out."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from services.perception.template import Template, TemplateError

#: Fewest features a template must yield: the default of ``[perception] min_template_features``
#: (perception_config.PerceptionConfig), checked by the pipeline, not hidden in the matchers.
MIN_TEMPLATE_FEATURES = 12


@dataclass
class Correspondences:
    """``template_pts[i]`` (template pixels) matches ``image_pts[i]`` (pixels of the searched image)."""

    template_pts: np.ndarray
    image_pts: np.ndarray
    image_features: int = 0

    def __len__(self) -> int:
        return len(self.template_pts)

    @classmethod
    def empty(cls, image_features: int = 0) -> "Correspondences":
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), image_features)

    def mapped(self, scale: float, offset: tuple[float, float]) -> "Correspondences":
        """Image points from a (cropped, resized by ``scale``) window back to full-frame pixels.

        Pixel centres are at integers, so a resize maps x to (x + 0.5) s - 0.5, not x s."""
        back = (self.image_pts + 0.5) / scale - 0.5 if scale != 1.0 else self.image_pts
        return Correspondences(self.template_pts, back + np.asarray(offset, dtype=np.float64), self.image_features)


class Matcher(Protocol):
    name: str

    def prepare(self, template: Template) -> int:
        """Extract/train what matching needs (cached on the template); return the number of
        features of the fronto-parallel template (the ideal feature count; the caller decides
        whether it is enough, require_features)."""

    def match(self, template: Template, image: np.ndarray, budget: int | None = None) -> Correspondences:
        """Correspondences between ``template`` and the gray ``image``; ``budget``: most image
        features to detect (descriptor matchers; None = the matcher's own)."""


def require_features(count: int, name: str, minimum: int = MIN_TEMPLATE_FEATURES) -> None:
    """TemplateError when a template's ``count`` features are fewer than ``minimum``."""
    if count < minimum:
        raise TemplateError(f"template has {count} {name} features, fewer than {minimum}: too little texture")
