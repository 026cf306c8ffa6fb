"""The realistic world's scene for the sim camera: other people, cloth, gait bounce and light, from the truth.

:class:`Scene` turns one ``SimTruth`` into the extra arguments of
:meth:`~services.capture.render.renderer.Renderer.render` for the parts ``[world]`` has on
(``shared.world.WorldConfig``): billboards of the people in ``SimTruth.people`` (person i
wears print ``(i + seed) % PRINT_BANK_SIZE`` of :func:`~services.capture.render.textures.print_bank`),
the cloth at the truth's time, the target's gait bounce (+-2 cm per step of the distance
it walked, integrated from ``person_speed_m_s``) and the light with the lagging
auto-exposure. Stateful only in the walked distance and the exposure; deterministic given
the truths and ``seed``. The ideal world gets nothing from it (the renderer's defaults).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from services.capture.render.cloth import Cloth
from services.capture.render.light import AutoExposure, Lighting
from services.capture.render.people import Body
from services.capture.render.renderer import Billboard
from services.capture.render.textures import print_bank
from shared.geometry import TORSO_CENTRE_HEIGHT_M, plane_in_camera, torso_pose, wrap_angle
from shared.messages import SimTruth
from shared.world import BODY_HEIGHT_M, BOUNCE_M, STEP_M, WorldConfig

#: People farther than this (a corridor's end), or outside the view by more than their width, are not drawn.
DRAW_RANGE_M = 12.0


class Scene:
    """The realism parts of one frame (see the module docstring)."""

    def __init__(self, world: WorldConfig, canvas_width: int, fx: float, width: int, seed: int = 0):
        self.world = world
        self.seed = seed
        self.canvas_width = canvas_width
        self.half_fov = math.atan2(width / 2.0, fx)
        self.cloth = Cloth() if world.cloth else None
        self.lighting = Lighting(seed) if world.lighting else None
        self.exposure = AutoExposure()
        self.bodies: dict[int, Body] = {}
        self.walked_m = 0.0
        self._last_t: Optional[float] = None

    def torso_height_m(self, truth: SimTruth) -> float:
        """The print centre's height: the plane model's, plus the gait bounce with cloth on."""
        if self._last_t is not None and 0.0 < truth.t_s - self._last_t < 1.0:
            self.walked_m += truth.person_speed_m_s * (truth.t_s - self._last_t)
        self._last_t = truth.t_s
        if self.cloth is None:
            return TORSO_CENTRE_HEIGHT_M
        return TORSO_CENTRE_HEIGHT_M + BOUNCE_M * math.sin(2.0 * math.pi * self.walked_m / STEP_M)

    def body(self, index: int) -> Body:
        if index not in self.bodies:
            bank = print_bank()
            self.bodies[index] = Body.make(bank[(index + self.seed) % len(bank)], self.seed + index)
        return self.bodies[index]

    def billboards(self, truth: SimTruth, T_world_camera: np.ndarray) -> list[Billboard]:
        """The people in view, as camera-facing billboards in the camera optical frame."""
        if not self.world.people:
            return []
        C = T_world_camera[:3, 3]
        axis = T_world_camera[:3, 2]
        camera_yaw = math.atan2(axis[1], axis[0])
        out = []
        for index, (x, y, yaw) in enumerate(truth.people):
            dx, dy = x - C[0], y - C[1]
            distance = math.hypot(dx, dy)
            if not 0.3 < distance < DRAW_RANGE_M:
                continue
            off_axis = abs(wrap_angle(math.atan2(dy, dx) - camera_yaw))
            if off_axis > self.half_fov + math.atan2(0.6, distance) + 0.2:  # margin for the lens and the body
                continue
            R, t = plane_in_camera(T_world_camera, torso_pose(x, y, math.atan2(dy, dx), BODY_HEIGHT_M / 2.0))
            body = self.body(index)
            out.append(Billboard(R, t, body.billboard(math.atan2(-dy, -dx), yaw), body.size_m))
        return out

    def light(self, t_s: float):
        """(exposure x brightness, shadow band) for the renderer, or None with lighting off."""
        if self.lighting is None:
            return None
        brightness = self.lighting.brightness(t_s)
        return brightness * self.exposure.update(t_s, brightness), self.lighting.band_columns(t_s, self.canvas_width)

    def render_options(self, truth: SimTruth, T_world_camera: np.ndarray) -> dict:
        """The keyword arguments for ``Renderer.render``."""
        return {"cloth": self.cloth, "cloth_t_s": truth.t_s, "people": self.billboards(truth, T_world_camera),
                "light": self.light(truth.t_s)}
