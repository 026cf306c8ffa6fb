"""World geometry of the simulation: rigid transforms, the camera mount, camera and torso poses, the angle wrap.

Pure numpy (and OpenCV's ``projectPoints``): no bus, no asyncio. The sim world, the sim
camera (capture), perception's tests and ``follow`` all use these one definitions.

Frames (REP-103, all right-handed, metres and radians)
------------------------------------------------------
- **world**: x east, y north, z up; the floor is z = 0 (the frame of ``SimTruth``).
- **base**: the robot, x forward, y left, z up, at (robot_x, robot_y, 0), yawed by
  ``robot_theta`` counter-clockwise.
- **pan/tilt**: the PTU's pan axis is vertical at ``CameraMount.pan_forward_m`` /
  ``pan_left_m`` in the base frame; pan is positive to the left (about +z), tilt positive
  up (nose up, a rotation about the pan frame's +y by ``-tilt``). The tilt axis is at
  ``CameraMount.height_m`` above the floor.
- **camera optical frame**: z forward (the lens axis), x right, y down; its origin is
  ``CameraMount.optical_forward_m`` ahead of the tilt axis along the lens axis.
- **torso plane** (the printed back of the shirt): origin at the plane centre, which is
  ``TORSO_CENTRE_HEIGHT_M`` above the person's ground position (``SimTruth.person_x_m``,
  ``person_y_m`` are the ground projection of that centre); axis 1 = the person's right,
  axis 2 = down, axis 3 (the normal) = the person's walking direction. Seen from behind
  with the camera upright, plane axis 1 runs along image x and axis 2 along image y, so
  a fronto-parallel view has R = I and the texture appears unmirrored (thesis 3.3:
  template normal n = (0, 0, 1)).

A plane point (X, Y) (metres, plane axes 1 and 2) projects to the ideal (undistorted)
pixel ``p ~ K [r1 r2 t] (X, Y, 1)^T`` (thesis eq. 3.3.5), where ``[r1 r2 r3] = R`` and
``t`` is the plane pose in the camera optical frame; :func:`project_plane_points` adds
OpenCV's lens distortion model (``CameraModel.dist``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the hardware service imports the angle wrap: no OpenCV there
    from shared.camera import CameraModel

#: Metric size of the printed back of the shirt (width, height).
TORSO_SIZE_M = (0.40, 0.50)
#: Height of the torso plane's centre above the floor.
TORSO_CENTRE_HEIGHT_M = 1.30


def wrap_angle(angle):
    """Angle(s) wrapped to [-pi, pi): a float for a float (or int), an array for an array-like.

    The one wrap of the code base (tracker, controller, hardware odometry, sim metrics and
    the sim camera use it)."""
    if isinstance(angle, (float, int)):
        return (angle + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def base_point_to_odom(tx: float, tz: float, robot_x: float, robot_y: float, robot_theta: float) -> tuple[float, float]:
    """A point of the base-aligned camera frame (``tz`` forward, ``tx`` to the right: the
    tracker's frame) -> the odometry frame, with the robot at (x, y, theta) there."""
    c, s = math.cos(robot_theta), math.sin(robot_theta)
    return robot_x + tz * c + tx * s, robot_y + tz * s - tx * c


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def transform(R: np.ndarray, t) -> np.ndarray:
    """The 4x4 homogeneous transform with rotation ``R`` and translation ``t``."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, dtype=float)
    return T


#: Camera body (x forward, y left, z up) to optical (z forward, x right, y down):
#: the columns are the optical axes expressed in the body frame.
BODY_FROM_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class CameraMount:
    """Where the PTU and the camera sit on the robot (see the module docstring)."""

    height_m: float = 1.20
    pan_forward_m: float = 0.0
    pan_left_m: float = 0.0
    optical_forward_m: float = 0.0


def camera_pose(robot_x: float, robot_y: float, robot_theta: float, pan: float, tilt: float,
                mount: CameraMount = CameraMount()) -> np.ndarray:
    """``T_world_camera``: maps camera optical coordinates to world coordinates (4x4).

    T = T_world_base(x, y, theta) T_base_pan(offsets, Rz(pan)) T_pan_tilt(Ry(-tilt))
        T_tilt_optical(optical offset, BODY_FROM_OPTICAL)
    """
    R_pan = rot_z(robot_theta) @ rot_z(pan)
    R_body = R_pan @ rot_y(-tilt)
    pan_axis = np.array([robot_x, robot_y, 0.0]) + rot_z(robot_theta) @ np.array([mount.pan_forward_m, mount.pan_left_m, mount.height_m])
    centre = pan_axis + R_body @ np.array([mount.optical_forward_m, 0.0, 0.0])
    return transform(R_body @ BODY_FROM_OPTICAL, centre)


def torso_pose(person_x: float, person_y: float, heading: float,
               centre_height_m: float = TORSO_CENTRE_HEIGHT_M) -> np.ndarray:
    """``T_world_plane`` of the back of the shirt: axes (right, down, forward)."""
    c, s = math.cos(heading), math.sin(heading)
    R = np.array([[s, 0.0, c], [-c, 0.0, s], [0.0, -1.0, 0.0]])
    return transform(R, [person_x, person_y, centre_height_m])


def plane_in_camera(T_world_camera: np.ndarray, T_world_plane: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plane pose in the camera optical frame, ``(R, t)``."""
    T = np.linalg.inv(T_world_camera) @ T_world_plane
    return T[:3, :3], T[:3, 3]


def plane_homography(K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """H = K [r1 r2 t] (thesis eq. 3.3.5): plane metres (X, Y, 1) to ideal pixels."""
    return np.asarray(K, float) @ np.column_stack([R[:, 0], R[:, 1], t])


def plane_corners_m(size_m=TORSO_SIZE_M) -> np.ndarray:
    """The plane's corners (X, Y) in metres: top-left, top-right, bottom-right, bottom-left."""
    w, h = size_m[0] / 2.0, size_m[1] / 2.0
    return np.array([[-w, -h], [w, -h], [w, h], [-w, h]])


def project_plane_points(camera: "CameraModel", R: np.ndarray, t: np.ndarray, points_m: np.ndarray,
                         distorted: bool = True) -> np.ndarray:
    """Pixels of plane points (N x 2 metres) in a frame of ``camera`` (with its lens distortion
    when ``distorted``)."""
    import cv2

    pts = np.column_stack([points_m, np.zeros(len(points_m))]).astype(np.float64)
    rvec, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    dist = camera.dist if distorted else np.zeros(5)
    out, _ = cv2.projectPoints(pts, rvec, np.asarray(t, np.float64), camera.K, dist)
    return out.reshape(-1, 2)

