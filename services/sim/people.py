"""Other pedestrians of the realistic sim world: their paths, and how much of the target's print they hide.

Pure and deterministic (no bus, no asyncio). Each pedestrian walks a path defined in the
target's path frame (origin at the target's smooth path point, x along its heading, y to
its left) that repeats every ``CYCLE_S`` = 20 s of scenario time, so that every 20 s:

- the **crosser** crosses the line of sight between the camera and the target, half way
  along it (``gap_m / 2`` from the target, within 0.45-1.5 m), at ``CROSS_SPEED_M_S``
  across it while keeping pace, alternating sides (continuous: each cycle ends where the
  next starts). Its 0.44 m wide body hides the 0.40 m print fully for about 0.7-0.9 s at
  0.9-2.5 m of following distance (tests/sim/test_people.py);
- the **companion** comes up from behind the robot on one side, walks beside the target
  (0.8 m to its side) for ``BESIDE_S`` = 4 s, then peels away ahead and out; sides alternate;
- the **passer-by** walks a straight line of its own each cycle, the other way, 1.6 m to
  the side of where the target was, from 16 m ahead (seen from the front: no print; it
  starts over out of sight: the sim camera draws nobody beyond 12 m).

Nobody walks through the robot: a pedestrian whose path comes nearer than ``KEEP_CLEAR_M``
to the robot's centre steps round it at that distance (radially out, the least detour),
as people do round a robot in their way. Their paths are laid out relative to the target's
path, which the robot does not walk (it cuts the inside of every curve), so without this
the companion walked through the robot on ``circle`` and ``figure8`` (the nearest person
0.01 m from the camera), which no sensor, law or metric of this project can answer. Nor
through the target: a pedestrian steps round it at ``PASS_CLEAR_M`` (session 11;
``escape``'s sidestep put the target on the passer-by's line, and the two bodies overlapped).

Extra people (``[world] people`` > 3) are more passers-by, on other offsets and phases.
Positions are the ground points of the body axes (``shared.world.BODY_RADIUS_M``
cylinders); yaw is the direction each walks in (finite difference of the path).

:func:`target_visibility` is the truth of occlusion: the print's in-frame area (rasterised
at a quarter of the camera's resolution, undistorted pinhole) that no nearer body covers.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import cv2
import numpy as np

from shared.camera import CameraModel
from shared.geometry import TORSO_SIZE_M, plane_corners_m, plane_homography, plane_in_camera, torso_pose
from shared.world import BODY_HEIGHT_M, BODY_RADIUS_M

CYCLE_S = 20.0
CROSS_SPEED_M_S = 0.30
CROSS_AT_S = 10.0  # the crossing's centre within each cycle
BESIDE_M = 0.8
BESIDE_S = 4.0
BESIDE_FROM_S = 12.0
PASS_SIDE_M = 1.6
PASS_AHEAD_M = 16.0
PASS_SPEED_M_S = 1.0
#: how near a pedestrian comes to the robot's centre: the P3-AT's half-diagonal (0.40 m), a
#: body's radius (0.22 m) and a step of room (0.2 m)
KEEP_CLEAR_M = 0.8
#: how near a pedestrian comes to the target's centre: two bodies' radii and 0.1 m between
#: shoulders (two people passing)
PASS_CLEAR_M = 2 * BODY_RADIUS_M + 0.1
VISIBILITY_SCALE = 0.25

Pose2 = tuple[float, float]  # (along, left) in the target's path frame


@dataclass(frozen=True)
class Pedestrian:
    """One other person: ``role`` (crosser, companion, passer-by), ``phase_s`` (shift within
    the 20 s cycle), ``side`` (+1 left, -1 right),
    ``lateral_m`` (a passer-by's distance to the side)."""

    role: str
    phase_s: float = 0.0
    side: float = 1.0
    lateral_m: float = PASS_SIDE_M

    def offset(self, t_s: float, gap_m: float = 1.5) -> Pose2:
        """(along, left) metres from the target's path point at scenario time ``t_s``; ``gap_m``:
        the camera's distance behind the target (where the crosser passes)."""
        cycle, tau = divmod(t_s + self.phase_s, CYCLE_S)
        flip = 1.0 if int(cycle) % 2 == 0 else -1.0
        if self.role == "crosser":
            return -min(max(0.5 * gap_m, 0.45), 1.5), self.side * flip * CROSS_SPEED_M_S * (tau - CROSS_AT_S)
        if self.role == "companion":
            side = self.side * flip
            if tau < BESIDE_FROM_S:  # from 5 m out, 3.6 m behind: in to 0.8 m by 4 s, then up beside
                left = 5.0 - (5.0 - BESIDE_M) * min(tau / 4.0, 1.0)
                return -0.3 * (BESIDE_FROM_S - tau), side * left
            if tau < BESIDE_FROM_S + BESIDE_S:
                return 0.0, side * BESIDE_M
            out = tau - BESIDE_FROM_S - BESIDE_S  # 0..4 s: ahead and away to 6.4 m
            return 0.3 * out, side * (BESIDE_M + 1.4 * out)
        raise ValueError(f"a {self.role} walks its own path, not one relative to the target")

    def own_path(self, t_s: float, path: Callable[[float], tuple[float, float, float]]) -> tuple[float, float]:
        """A passer-by's world position: each cycle a straight line of its own, laid out from
        where the target's path was at the cycle's start: from 16 m ahead of it, ``lateral_m``
        to the side, walking back along that line at ``PASS_SPEED_M_S``."""
        _, tau = divmod(t_s + self.phase_s, CYCLE_S)
        x0, y0, heading = path(t_s - tau)
        c, s = math.cos(heading), math.sin(heading)
        along, left = PASS_AHEAD_M - PASS_SPEED_M_S * tau, self.side * self.lateral_m
        return x0 + along * c - left * s, y0 + along * s + left * c


def default_pedestrians(count: int) -> list[Pedestrian]:
    """``count`` people: crosser, companion, passer-by, then more passers-by further out. (Their
    shirts are the sim camera's choice: person i of ``SimTruth.people`` wears print i of its bank.)"""
    people = [Pedestrian("crosser", 0.0, 1.0), Pedestrian("companion", 0.0, -1.0), Pedestrian("passer-by", 3.0, 1.0)]
    people += [Pedestrian("passer-by", 3.0 + 5.0 * k, (-1.0) ** k, PASS_SIDE_M + 0.8 * k) for k in range(1, 6)]
    return people[:count]


def keep_clear(x_m: float, y_m: float, centre_xy: tuple[float, float] | None, heading_rad: float = 0.0,
               clear_m: float = KEEP_CLEAR_M) -> tuple[float, float]:
    """(x, y) moved radially out to ``clear_m`` from ``centre_xy`` (the robot's, or the
    target's) when nearer (None: as is); a point on the centre steps to the left of
    ``heading_rad``."""
    if centre_xy is None:
        return x_m, y_m
    dx, dy = x_m - centre_xy[0], y_m - centre_xy[1]
    d = math.hypot(dx, dy)
    if d >= clear_m:
        return x_m, y_m
    if d < 1e-9:
        dx, dy, d = -math.sin(heading_rad), math.cos(heading_rad), 1.0
    return centre_xy[0] + dx * clear_m / d, centre_xy[1] + dy * clear_m / d


def pedestrian_poses(people: Sequence[Pedestrian], t_s: float, path: Callable[[float], tuple[float, float, float]],
                     gap_m: float = 1.5, dt_s: float = 0.1, robot_xy: tuple[float, float] | None = None,
                     camera_xy: tuple[float, float] | None = None,
                     previous: Sequence[Sequence[float]] | None = None,
                     target_xy: tuple[float, float] | None = None) -> list[list[float]]:
    """[x_m, y_m, yaw_rad] in the world frame of each pedestrian at scenario time ``t_s``;
    ``path(t)`` is the target's smooth path (x, y, heading), ``gap_m`` the camera's distance
    to the target, ``robot_xy`` the robot's centre (kept clear of, :func:`keep_clear`; None:
    no robot), ``camera_xy`` the camera's ground point (None: straight behind the target's
    path point along its heading). Yaw: the walking direction since ``previous`` (the poses
    this returned a step before; the previous yaw while standing), or without it over the last
    ``dt_s`` of the paths (the path's heading while standing). The crosser's motion depends on
    where the camera went, so only ``previous`` gives its true walking direction.
    ``target_xy``: the target's position now (None: not kept clear of), which a pedestrian
    passes no nearer than ``PASS_CLEAR_M``, as the robot no nearer than ``KEEP_CLEAR_M``.

    Nobody walks through the target either: the paths are laid out from the target's *path*,
    and a scenario that leaves it (``escape``'s sidestep of 60 deg and more, 1.6 m to the left)
    put the target on the passer-by's line at the moment the passer-by came by: on every
    recorded ``escape`` run the two bodies' centres came within 0.02-0.03 m, the two drawn one
    inside the other for about 0.4 s.

    The crosser's frame is the line of sight, not the target's heading: it crosses the line
    from the camera to the target wherever the robot is. In the target's heading frame a robot
    off that line (the inside of a curve, an oblique view) saw the crosser sweep across the
    line of sight slowly or turn with it: on ``figure8`` and ``circle`` the target was hidden
    for 3-4 s where the world's specification says 0.5-2 s."""
    def world(person: Pedestrian, t: float) -> tuple[float, float]:
        px, py, heading = path(t)
        if person.role == "passer-by":
            x, y = person.own_path(t, path)
        else:
            frame = heading
            if person.role == "crosser" and camera_xy is not None and math.hypot(px - camera_xy[0], py - camera_xy[1]) > 1e-6:
                frame = math.atan2(py - camera_xy[1], px - camera_xy[0])
            along, left = person.offset(t, gap_m)
            c, s = math.cos(frame), math.sin(frame)
            x, y = px + along * c - left * s, py + along * s + left * c
        x, y = keep_clear(x, y, target_xy, heading, PASS_CLEAR_M)
        return keep_clear(x, y, robot_xy, heading)

    if previous is not None and len(previous) != len(people):
        raise ValueError(f"previous: {len(previous)} poses for {len(people)} people")
    out = []
    for k, person in enumerate(people):
        x, y = world(person, t_s)
        if previous is not None:
            x0, y0, standing_yaw = previous[k]
        else:
            (x0, y0), standing_yaw = world(person, t_s - dt_s), path(t_s)[2]
        moved = math.hypot(x - x0, y - y0)
        yaw = math.atan2(y - y0, x - x0) if moved > 1e-3 else standing_yaw
        out.append([x, y, yaw])
    return out


def body_outline(T_world_camera: np.ndarray, K: np.ndarray, x_m: float, y_m: float) -> np.ndarray | None:
    """Ideal-pixel corners of a body's silhouette (its camera-facing billboard: 2 r wide, from
    the floor to ``BODY_HEIGHT_M``), or None when behind the camera."""
    centre = T_world_camera[:3, 3]
    heading = math.atan2(y_m - centre[1], x_m - centre[0])  # the billboard's normal points away from the camera
    R, t = plane_in_camera(T_world_camera, torso_pose(x_m, y_m, heading, BODY_HEIGHT_M / 2.0))
    corners = plane_homography(K, R, t) @ np.column_stack([plane_corners_m((2 * BODY_RADIUS_M, BODY_HEIGHT_M)), np.ones(4)]).T
    if np.any(corners[2] <= 1e-3):
        return None
    return (corners[:2] / corners[2]).T


def target_visibility(T_world_camera: np.ndarray, camera: CameraModel, target: tuple[float, float, float],
                      people: Sequence[Sequence[float]], centre_height_m: float) -> tuple[bool, float]:
    """(in view, visible fraction) of the target's print: in view when any of it falls in the
    frame in front of the camera (occluders ignored); the fraction is of its in-frame pixels
    that no body nearer to the camera than the print covers (0 when not in view)."""
    s = VISIBILITY_SCALE
    K = np.diag([s, s, 1.0]) @ camera.K
    size = (max(1, int(round(camera.width * s))), max(1, int(round(camera.height * s))))
    R, t = plane_in_camera(T_world_camera, torso_pose(target[0], target[1], target[2], centre_height_m))
    corners = plane_homography(K, R, t) @ np.column_stack([plane_corners_m(TORSO_SIZE_M), np.ones(4)]).T
    if np.any(corners[2] <= 1e-3):
        return False, 0.0
    mask = np.zeros((size[1], size[0]), np.uint8)
    cv2.fillConvexPoly(mask, np.round((corners[:2] / corners[2]).T * 16).astype(np.int32), 1, cv2.LINE_8, 4)
    in_frame = int(mask.sum())
    if in_frame == 0:
        return False, 0.0
    C = T_world_camera[:3, 3]
    target_range = math.hypot(target[0] - C[0], target[1] - C[1])
    for x, y, _ in people:
        if math.hypot(x - C[0], y - C[1]) >= target_range:
            continue
        outline = body_outline(T_world_camera, K, x, y)
        if outline is not None:
            cv2.fillConvexPoly(mask, np.round(outline * 16).astype(np.int32), 0, cv2.LINE_8, 4)
    return True, float(mask.sum()) / in_frame
