"""Template enrolment (thesis 3.7, step 1): a fronto-parallel image of the target plane,
its metric width, and optional synthetic viewpoint warps.

Warps (ASIFT-like affine simulation, Morel & Yu 2009): a plane seen under a viewpoint
change is locally an affine map A = R(psi) T_t R(phi), T_t = diag(t, 1) for a tilt
t = 1 / cos(theta). SIFT is invariant to R(psi) and to scale but only to small tilts,
so the template is re-imaged under a lattice of tilts t and tilt directions phi, with
an anti-aliasing blur of sigma = 0.8 sqrt(t^2 - 1) across the compressed direction,
and features are pooled from every view, mapped back to template pixels. Presets:

- ``none``: the template alone;
- ``yaw``: tilts sqrt(2), 2, 2 sqrt(2) (45, 60, 69 deg) along the template's x axis
  (a person turning about the vertical) and along y (pitch), plus 45 deg diagonals at
  t = sqrt(2): the live default, 9 views;
- ``asift``: the full ASIFT lattice t in {1, sqrt2, 2, 2 sqrt2, 4}, phi stepping by
  72 deg / t over [0, 180): 28 views, for large general viewpoint changes (graf 1-5, 1-6).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from services.perception.pose import PlaneFrame

WARP_PRESETS = ("none", "yaw", "asift")
MIN_TEMPLATE_SIDE_PX = 16


class TemplateError(ValueError):
    """An image or region that cannot be enrolled as a template."""


@dataclass
class View:
    """One synthetic view: ``image`` (gray) = template warped by the 2x3 affine ``A``; ``mask`` where it is valid."""

    image: np.ndarray
    A: np.ndarray
    mask: np.ndarray
    tilt: float
    phi_deg: float

    def to_template(self, pts: np.ndarray) -> np.ndarray:
        """View pixels (N, 2) back to template pixels."""
        Ainv = cv2.invertAffineTransform(self.A)
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
        return p @ Ainv[:, :2].T + Ainv[:, 2]


@dataclass
class Template:
    """An enrolled template. ``image`` is gray, ``color`` the BGR crop; ``width_m`` the plane's
    physical width (metric pose); ``views[0]`` is the template itself."""

    image: np.ndarray
    color: np.ndarray
    width_m: float
    views: list[View]
    warps: str = "none"
    #: per-matcher data cache (features, trained classifiers), filled by the matchers
    cache: dict = field(default_factory=dict)

    @property
    def size(self) -> tuple[int, int]:
        return int(self.image.shape[1]), int(self.image.shape[0])

    # OpenCV pixel coordinates put pixel centres at integers: the image spans
    # [-0.5, w - 0.5] x [-0.5, h - 0.5] and its centre is ((w - 1) / 2, (h - 1) / 2).
    @property
    def plane(self) -> PlaneFrame:
        w, h = self.size
        return PlaneFrame(self.width_m / w, ((w - 1) / 2.0, (h - 1) / 2.0))

    @property
    def corners(self) -> np.ndarray:
        w, h = self.size
        return np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])

    @property
    def centre(self) -> np.ndarray:
        w, h = self.size
        return np.array([(w - 1) / 2.0, (h - 1) / 2.0])


def read_image(path: str | Path) -> np.ndarray:
    """A BGR image from a file, or TemplateError when unreadable or empty."""
    p = Path(path)
    if not p.is_file():
        raise TemplateError(f"image not found: {p}")
    data = np.fromfile(str(p), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None or image.size == 0:
        raise TemplateError(f"not a readable image: {p}")
    return image


def as_gray(image: np.ndarray) -> np.ndarray:
    """uint8 gray from a gray or BGR array; TemplateError for anything else."""
    if not isinstance(image, np.ndarray) or image.size == 0:
        raise TemplateError("empty image")
    if image.dtype != np.uint8:
        if not np.issubdtype(image.dtype, np.number) or not np.all(np.isfinite(image)):
            raise TemplateError("image has non-finite or non-numeric pixels")
        image = np.clip(image, 0, 255).astype(np.uint8)
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    raise TemplateError(f"unsupported image shape {image.shape}")


def _lattice(preset: str) -> list[tuple[float, float]]:
    """(tilt, phi_deg) pairs of a preset, identity first."""
    if preset == "none":
        return [(1.0, 0.0)]
    if preset == "yaw":
        return [(1.0, 0.0)] + [(t, phi) for t in (math.sqrt(2), 2.0, 2 * math.sqrt(2)) for phi in (0.0, 90.0)] + [
            (math.sqrt(2), 45.0), (math.sqrt(2), 135.0)]
    if preset == "asift":
        views = [(1.0, 0.0)]
        for t in (math.sqrt(2), 2.0, 2 * math.sqrt(2), 4.0):
            step = 72.0 / t
            views += [(t, phi) for phi in np.arange(0.0, 180.0, step)]
        return views
    raise TemplateError(f"unknown warp preset {preset!r}; use one of {WARP_PRESETS}")


def make_view(gray: np.ndarray, tilt: float, phi_deg: float) -> View:
    """The template rotated by phi, blurred and compressed by 1/tilt along x (ASIFT)."""
    h, w = gray.shape
    ones = np.full((h, w), 255, np.uint8)
    if tilt == 1.0 and phi_deg == 0.0:
        return View(gray, np.array([[1.0, 0, 0], [0, 1.0, 0]]), ones, 1.0, 0.0)
    rot = cv2.getRotationMatrix2D((0.0, 0.0), phi_deg, 1.0)
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], dtype=np.float64) @ rot[:, :2].T
    x0, y0 = corners.min(axis=0)
    x1, y1 = corners.max(axis=0)
    rot[:, 2] = [-x0, -y0]
    size = (int(math.ceil(x1 - x0)), int(math.ceil(y1 - y0)))
    rotated = cv2.warpAffine(gray, rot, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    mask = cv2.warpAffine(ones, rot, size, flags=cv2.INTER_NEAREST)
    if tilt > 1.0:
        rotated = cv2.GaussianBlur(rotated, (0, 0), sigmaX=0.8 * math.sqrt(tilt * tilt - 1.0), sigmaY=0.01)
        new_w = max(1, int(round(size[0] / tilt)))
        rotated = cv2.resize(rotated, (new_w, size[1]), interpolation=cv2.INTER_LINEAR)
        mask = cv2.resize(mask, (new_w, size[1]), interpolation=cv2.INTER_NEAREST)
        sx = new_w / size[0]
        # cv2.resize keeps pixel centres at integers: x -> (x + 0.5) sx - 0.5
        squash, shift = np.array([[sx, 0.0], [0.0, 1.0]]), np.array([0.5 * sx - 0.5, 0.0])
    else:
        squash, shift = np.eye(2), np.zeros(2)
    A = np.c_[squash @ rot[:, :2], squash @ rot[:, 2] + shift]
    # Keep features off the synthetic border: they describe the background, not the target.
    mask = cv2.erode(mask, np.ones((5, 5), np.uint8))
    return View(rotated, A, mask, float(tilt), float(phi_deg))


def width_at_distance(width_px: float, distance_m: float, fx_px: float) -> float:
    """The metric width of a fronto-parallel region ``width_px`` wide in a picture taken
    ``distance_m`` away by a camera of focal length ``fx_px`` (pinhole: W = d w / fx).

    A template scaled this way gives ranges in the ratio of the enrolment distance, whatever
    the focal length's calibration error (it cancels: range = fx W / w' = d w / w') and
    whatever the print looks like from behind (a curved back is narrower than the tape
    says), at the cost of the distance's own error."""
    if not all(math.isfinite(v) and v > 0 for v in (width_px, distance_m, fx_px)):
        raise TemplateError("width_at_distance needs a positive width in pixels, distance and focal length")
    return distance_m * width_px / fx_px


def rectify_quad(image: np.ndarray, quad) -> np.ndarray:
    """The planar region whose corners ``quad`` (top-left, top-right, bottom-right, bottom-left;
    image pixels) are seen in ``image``, warped to a fronto-parallel view: width and height the
    means of the quad's opposite sides, so that the print keeps about the resolution it was seen
    at. TemplateError for a quad that is not a convex, clockwise (in y-down axes) quadrilateral of
    at least MIN_TEMPLATE_SIDE_PX a side, or one reaching outside the image."""
    try:
        q = np.asarray(quad, dtype=np.float64).reshape(4, 2)
    except (TypeError, ValueError):
        raise TemplateError(f"quad must be 4 corners x1,y1,...,x4,y4, not {quad!r}") from None
    if not np.all(np.isfinite(q)):
        raise TemplateError("quad has non-finite corners")
    H_img, W_img = image.shape[:2]
    if q[:, 0].min() < -0.5 or q[:, 1].min() < -0.5 or q[:, 0].max() > W_img - 0.5 or q[:, 1].max() > H_img - 0.5:
        raise TemplateError(f"quad reaches outside the {W_img}x{H_img} image")
    edges = np.roll(q, -1, axis=0) - q
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
    if np.any(turns <= 0):
        raise TemplateError("quad is not convex in the order top-left, top-right, bottom-right, bottom-left")
    side = np.linalg.norm(edges, axis=1)
    w, h = int(round((side[0] + side[2]) / 2.0)), int(round((side[1] + side[3]) / 2.0))
    if min(w, h) < MIN_TEMPLATE_SIDE_PX:
        raise TemplateError(f"quad of {w}x{h} px is too small (at least {MIN_TEMPLATE_SIDE_PX} px a side)")
    # Pixel centres at integers: the template's own corners are at -0.5 and w - 0.5 (Template.corners).
    target = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
    H = cv2.getPerspectiveTransform(q.astype(np.float32), target.astype(np.float32))
    return cv2.warpPerspective(image, H, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def enrol(
    image: np.ndarray,
    box: tuple[int, int, int, int] | None = None,
    width_m: float = 0.4,
    warps: str = "none",
) -> Template:
    """Enrol a template from ``image`` (BGR or gray), cropped to ``box`` = (x, y, w, h).

    ``width_m`` is the physical width of the cropped region (the plane's metric size,
    needed for metric pose). Raises TemplateError on bad input.
    """
    if not (isinstance(width_m, (int, float)) and math.isfinite(width_m) and width_m > 0):
        raise TemplateError(f"template width must be a positive number of metres, not {width_m!r}")
    gray = as_gray(image)
    color = image if (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3) else cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    if box is not None:
        try:
            x, y, w, h = (int(v) for v in box)
        except (TypeError, ValueError):
            raise TemplateError(f"box must be (x, y, w, h), not {box!r}") from None
        H, W = gray.shape
        x0, y0, x1, y1 = max(0, x), max(0, y), min(W, x + w), min(H, y + h)
        if x1 - x0 < MIN_TEMPLATE_SIDE_PX or y1 - y0 < MIN_TEMPLATE_SIDE_PX:
            raise TemplateError(f"box {box} leaves less than {MIN_TEMPLATE_SIDE_PX} px inside the {W}x{H} image")
        gray, color = gray[y0:y1, x0:x1], color[y0:y1, x0:x1]
    if min(gray.shape) < MIN_TEMPLATE_SIDE_PX:
        raise TemplateError(f"template of {gray.shape[1]}x{gray.shape[0]} px is too small")
    if float(gray.std()) < 2.0:
        raise TemplateError("template has no texture (uniform image)")
    gray = np.ascontiguousarray(gray)
    views = [make_view(gray, t, phi) for t, phi in _lattice(warps)]
    return Template(gray, np.ascontiguousarray(color), float(width_m), views, warps)
