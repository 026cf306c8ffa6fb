"""The target's shirt as cloth for the sim camera: the print on a curved back with moving folds, in vertical strips.

The back is a cylinder section of radius ``radius_m`` (0.25 m) about a vertical axis
``radius_m`` ahead of the print's centre (in the walking direction), so the print's centre
is where the plane model puts it (``SimTruth``, ``shared.geometry.torso_pose``) and its
edges curve away from a camera behind. Folds move over it: a travelling wave of
``fold_m`` (1.2 cm) along the surface normal, ``fold_wavelength_m`` long, at
``fold_hz``. The surface is cut into ``strips`` vertical strips; each is planar (two
vertical edges), so the renderer draws it with one exact homography, and the strips'
premultiplied layers add up seamlessly. Plane-frame coordinates as the torso plane:
X right, Y down, Z = the walking direction (away from a camera behind).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Cloth:
    """The curved, folding back (see the module docstring)."""

    radius_m: float = 0.25
    fold_m: float = 0.012
    fold_wavelength_m: float = 0.11
    fold_hz: float = 0.8
    strips: int = 12

    def edges(self, size_m: tuple[float, float], t_s: float, columns: int) -> tuple[np.ndarray, np.ndarray]:
        """(texel column of each strip edge, their plane points X, Z) at time ``t_s`` for a
        print ``size_m`` of ``columns`` texels: edges at whole texels, ``strips + 1`` of them."""
        cols = np.round(np.linspace(0, columns, self.strips + 1)).astype(int)
        u = cols / columns * size_m[0] - size_m[0] / 2.0  # arc length from the centre
        angle = u / self.radius_m
        fold = self.fold_m * np.sin(2.0 * math.pi * (u / self.fold_wavelength_m - self.fold_hz * t_s))
        # On the cylinder, then along its outward normal (towards the camera: -Z at the centre).
        x = self.radius_m * np.sin(angle) + fold * np.sin(angle)
        z = self.radius_m * (1.0 - np.cos(angle)) - fold * np.cos(angle)
        return cols, np.column_stack([x, z])

    def chord_m(self, width_m: float) -> float:
        """The print's straight width across the curved back (what a box around it spans)."""
        return 2.0 * self.radius_m * math.sin(width_m / (2.0 * self.radius_m))
