"""Where to look for the target in a frame, and at what resolution: the search plan.

While the target is tracked the search covers the last detection's window (thesis 3.2.5).
After a loss the thesis searches the whole frame at full resolution; on two cores that is 4-6
times the cost of a window (SIFT on 640x480: 150-250 ms), so the frame rate collapses exactly
when the target must be found again, and the tracker calls perception blind after 0.3 s
without a message. Here every search after a loss costs about one window, and the plan
cycles through the places the target can be:

- ``window``: where the target was last seen, the box grown by ``lost_grow``, at the detail
  it had (a person hidden by a passer-by reappears there: the PTU keeps aiming at the
  tracker's prediction);
- ``coarse``: the whole frame downsampled to ``search_max_pixels`` (a target near the camera,
  anywhere), unless the target last seen would be too small there to be found
  (``coarse_shows``): then a tile;
- ``tile``: one of four overlapping quarters of the frame at full resolution (a small, far
  target anywhere); the quarters overlap by the template's size, so a target of that size
  lies whole in one of them.

- ``centre``: the middle of the frame (a third of its width and height) at full resolution: while
  the tracker predicts and while the controller searches, the PTU aims at the tracker's
  prediction, so the person is most likely there, and smaller than last seen when they
  walked on while hidden (a standing robot, a passer-by in between).

With a last-seen box the plan is window, centre, window, then coarse and tile k (k = 0..3)
in turn: the window every other frame, the centre every fourth, the coarse frame every
eighth and a full-resolution sweep of the quarters every 32; for a target last seen too
small for the coarse frame, the quarters take its turns (a sweep every 16). Without a
last-seen box (never seen) it is coarse, tile k.
The very first search of a run, with nothing known, is the whole frame at full resolution
(acquisition, once); so is every search with windowing off (the thesis's baseline).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.perception.plausibility import quad_area


@dataclass(frozen=True)
class SearchRegion:
    """A part of the frame to search: box (x, y, w, h) in frame pixels, the resize factor,
    the target area expected in it (frame pixels), and what kind of search it is."""

    box: tuple[int, int, int, int]
    scale: float
    target_area: float
    kind: str  # "roi", "window", "centre", "coarse", "tile", "full"


def grow_box(box: tuple[float, float, float, float], grow: float, width: int, height: int) -> tuple[int, int, int, int]:
    """Box (x, y, w, h) grown by ``grow`` of its size (half on each side), clipped to the image."""
    x, y, w, h = box
    x0, y0 = math.floor(x - grow * w / 2), math.floor(y - grow * h / 2)
    x1, y1 = math.ceil(x + w + grow * w / 2), math.ceil(y + h + grow * h / 2)
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(width, x1), min(height, y1)
    return int(x0), int(y0), int(max(0, x1 - x0)), int(max(0, y1 - y0))


def bounding_box(quad: np.ndarray) -> tuple[float, float, float, float]:
    """(x, y, w, h) of the points' bounding box."""
    x0, y0 = quad.min(axis=0)
    x1, y1 = quad.max(axis=0)
    return float(x0), float(y0), float(x1 - x0), float(y1 - y0)


def detail_scale(box_px: float, target_area: float, template_area: float, max_pixels: int) -> float:
    """Resize factor of a window: never finer than the template has detail for (a target
    larger than the template is shrunk to the template's size), never more than
    ``max_pixels`` pixels, never enlarged."""
    return min(1.0, math.sqrt(max_pixels / max(box_px, 1.0)), math.sqrt(template_area / max(target_area, 1.0)))


#: smallest linear size of the target, relative to the template, at which the coarse search
#: still finds it: SIFT on the realistic sim's target (template 113x167 px) found it at 0.25 of the
#: template's size and not at 0.21 (a standing target 3.0 and 3.5 m away, 640x480 at half size)
MIN_COARSE_RELATIVE_SIZE = 0.3


def coarse_scale(width: int, height: int, search_max_pixels: int) -> float:
    """Resize factor of the coarse search: the whole frame in at most ``search_max_pixels``."""
    return min(1.0, math.sqrt(search_max_pixels / (width * height)))


def coarse_shows(lost_quad: np.ndarray, width: int, height: int, template_area: float, search_max_pixels: int) -> bool:
    """Whether the target last seen as ``lost_quad`` is still large enough to be found in the
    whole frame downsampled to ``search_max_pixels``; a person who walked away while hidden is
    smaller still, and is looked for at full resolution (the tiles) instead."""
    return coarse_scale(width, height, search_max_pixels) * math.sqrt(quad_area(lost_quad) / max(template_area, 1.0)) >= MIN_COARSE_RELATIVE_SIZE


def centre_box(width: int, height: int, template_size: tuple[int, int]) -> tuple[int, int, int, int]:
    """The middle of the frame, a third of its width and height (at least the template's size):
    +-11 deg about the axis of a 62 deg camera, where the PTU aims; 20-25 ms of SIFT on
    640x480, where a quarter costs 50 ms and half the width and height 60-85 ms."""
    w, h = min(width, max(width // 3, template_size[0])), min(height, max(height // 3, template_size[1]))
    return (width - w) // 2, (height - h) // 2, w, h


def tile(index: int, width: int, height: int, overlap: tuple[int, int]) -> tuple[int, int, int, int]:
    """Quarter ``index`` (0..3: top-left, top-right, bottom-left, bottom-right) of the frame,
    each grown so neighbours overlap by ``overlap`` (w, h) pixels, clipped to the frame."""
    tile_w = min(width, math.ceil((width + overlap[0]) / 2))
    tile_h = min(height, math.ceil((height + overlap[1]) / 2))
    x = 0 if index % 2 == 0 else width - tile_w
    y = 0 if index // 2 == 0 else height - tile_h
    return x, y, tile_w, tile_h


def search_region(attempt: int, width: int, height: int, template_size: tuple[int, int],
                  tracked_box: tuple[int, int, int, int] | None, known_quad: np.ndarray | None,
                  lost_quad: np.ndarray | None, *, roi_max_pixels: int, search_max_pixels: int,
                  lost_grow: float, acquire: bool) -> SearchRegion:
    """The region of search number ``attempt`` (0, 1, ... since the target was last detected).

    ``tracked_box``/``known_quad``: the tracking window and the detection it came from, or None
    after a loss; ``lost_quad``: the last detection before the loss (None when never seen);
    ``acquire``: search the whole frame at full resolution (nothing searched yet, or windowing off).
    """
    tw, th = template_size
    template_area = float(tw * th)
    if tracked_box is not None and known_quad is not None:
        area = quad_area(known_quad)
        return SearchRegion(tracked_box, detail_scale(tracked_box[2] * tracked_box[3], area, template_area, roi_max_pixels), area, "roi")
    whole = (0, 0, width, height)
    if acquire:
        return SearchRegion(whole, 1.0, template_area, "full")
    if lost_quad is not None:
        step, cycle = attempt % 4, attempt // 4
        if step % 2 == 0:
            box = grow_box(bounding_box(lost_quad), lost_grow, width, height)
            if box[2] >= 16 and box[3] >= 16:
                area = quad_area(lost_quad)
                return SearchRegion(box, detail_scale(box[2] * box[3], area, template_area, roi_max_pixels), area, "window")
        if step == 1:
            return SearchRegion(centre_box(width, height, template_size), 1.0, template_area, "centre")
        coarse = coarse_shows(lost_quad, width, height, template_area, search_max_pixels)
        if coarse and cycle % 2 == 0:
            plan, slot = "coarse", 0
        else:
            plan, slot = "tile", cycle // 2 if coarse else cycle
    else:
        slot = attempt // 2
        plan = "coarse" if attempt % 2 == 0 else "tile"
    if plan == "tile":
        return SearchRegion(tile(slot % 4, width, height, (tw, th)), 1.0, template_area, "tile")
    return SearchRegion(whole, coarse_scale(width, height, search_max_pixels), template_area, "coarse")
