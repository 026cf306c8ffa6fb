"""The simulated camera: render the textured torso plane over a world-anchored background.

Pure numpy/OpenCV (no bus, no asyncio). Everything OpenCV provides is used from OpenCV
(``warpPerspective`` for the plane and the floor, ``remap`` for the lens, ``warpAffine`` /
``blur`` for motion blur, saturating ``add`` for sensor noise); hand-written here is only
the geometry that glues them together and the procedural background.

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
``t`` is the plane pose in the camera optical frame. Lens distortion follows OpenCV's
model (``CameraModel.dist``): a rendered frame is what ``cv2.undistort`` with the same
model turns back into the ideal pinhole image.

Motion blur is a straight smear over the exposure: the target is smeared by its own image
displacement during the exposure (relative angular rate of the target times focal
length times exposure), the background by the camera's rotation.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Optional

import cv2
import numpy as np

from shared.camera import CameraModel, sim_camera

#: Metric size of the printed back of the shirt (width, height).
TORSO_SIZE_M = (0.40, 0.50)
#: Height of the torso plane's centre above the floor.
TORSO_CENTRE_HEIGHT_M = 1.30
#: Default exposure time of the simulated camera (indoor, no strobe).
DEFAULT_EXPOSURE_S = 0.02

# --------------------------------------------------------------------------------------
# Rigid transforms
# --------------------------------------------------------------------------------------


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


def project_plane_points(camera: CameraModel, R: np.ndarray, t: np.ndarray, points_m: np.ndarray,
                         distorted: bool = True) -> np.ndarray:
    """Pixels of plane points (N x 2 metres) in a frame of ``camera`` (with its lens distortion
    when ``distorted``)."""
    pts = np.column_stack([points_m, np.zeros(len(points_m))]).astype(np.float64)
    rvec, _ = cv2.Rodrigues(np.asarray(R, np.float64))
    dist = camera.dist if distorted else np.zeros(5)
    out, _ = cv2.projectPoints(pts, rvec, np.asarray(t, np.float64), camera.K, dist)
    return out.reshape(-1, 2)


# --------------------------------------------------------------------------------------
# Textures (real photographs shipped inside installed packages)
# --------------------------------------------------------------------------------------


def _sample_data(name: str):
    import matplotlib.cbook

    return matplotlib.cbook.get_sample_data(name, asfileobj=False)


@functools.lru_cache(maxsize=4)
def _load_texture_cached(size_m: tuple[float, float]) -> np.ndarray:
    image = cv2.imread(str(_sample_data("grace_hopper.jpg")), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError("matplotlib sample image grace_hopper.jpg is missing")
    height, width = image.shape[:2]
    aspect = size_m[0] / size_m[1]
    if width / height > aspect:
        crop_w = int(round(height * aspect))
        x0 = (width - crop_w) // 2
        image = image[:, x0:x0 + crop_w]
    else:
        crop_h = int(round(width / aspect))
        y0 = (height - crop_h) // 2
        image = image[y0:y0 + crop_h]
    image = np.ascontiguousarray(image)
    image.setflags(write=False)
    return image


def load_texture(size_m=TORSO_SIZE_M) -> np.ndarray:
    """The shirt print: a real photograph (matplotlib's sample ``grace_hopper.jpg``, 512x600:
    uniform, insignia, flag, glasses: plenty of texture), centre-cropped to the torso aspect
    ``size_m`` (width / height). Returns a read-only BGR uint8 image (480x600 for 0.40x0.50 m)."""
    return _load_texture_cached((float(size_m[0]), float(size_m[1])))


# --------------------------------------------------------------------------------------
# Background: a tiled floor and a panoramic wall, both anchored to the world
# --------------------------------------------------------------------------------------


def _colour_map(values: np.ndarray, name: str) -> np.ndarray:
    import matplotlib

    v = values.astype(np.float64)
    v = (v - np.nanmin(v)) / max(np.nanmax(v) - np.nanmin(v), 1e-9)
    rgba = matplotlib.colormaps[name](np.nan_to_num(v))
    return np.ascontiguousarray((rgba[..., 2::-1] * 255).astype(np.uint8))


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell_px: int) -> np.ndarray:
    """Value noise in [0, 1]: random cells, bicubically upsampled."""
    small = rng.random((max(2, shape[0] // cell_px + 2), max(2, shape[1] // cell_px + 2))).astype(np.float32)
    big = cv2.resize(small, (small.shape[1] * cell_px, small.shape[0] * cell_px), interpolation=cv2.INTER_CUBIC)
    return np.clip(big[: shape[0], : shape[1]], 0.0, 1.0)


class Background:
    """World-anchored surroundings: a tiled floor (z = 0) and a distant wall panorama.

    The floor is a periodic tile texture (``floor_m_per_px`` metres per texel, period
    ``tile_m``) drawn exactly through the floor-to-image homography below the horizon.
    The wall is a cylindrical panorama at infinity above the horizon: an image column
    moves by ``fx`` pixels per radian of camera yaw (exact for pure rotation, an
    approximation of the perspective for camera pitch, which the PTU keeps small).
    The wall holds posters made of real photographs and colour-mapped terrain data from
    matplotlib's sample data and procedural doors and noise, so that a matcher can find
    false matches there. Deterministic given ``seed``.
    """

    def __init__(self, fx: float, seed: int = 0, floor_m_per_px: float = 0.025, tile_m: float = 0.5,
                 floor_extent_m: float = 40.0, wall_height_px: int = 900):
        rng = np.random.default_rng(seed)
        self.fx = float(fx)
        self.floor_m_per_px = floor_m_per_px
        self.tile_m = tile_m
        self.floor = self._make_floor(rng, floor_extent_m)
        # The tile pattern repeats every 4 tiles (whole texels, so shifts are seamless).
        self.period_m = 4 * int(round(tile_m / floor_m_per_px)) * floor_m_per_px
        self.floor_extent_m = self.floor.shape[1] * floor_m_per_px
        self.floor_colour = tuple(float(c) for c in self.floor.reshape(-1, 3).mean(axis=0))
        self.wall = self._make_wall(rng, wall_height_px)

    def _make_floor(self, rng: np.random.Generator, extent_m: float) -> np.ndarray:
        tile_px = int(round(self.tile_m / self.floor_m_per_px))
        period_px = tile_px * 4
        n_periods = max(2, int(math.ceil(extent_m / (period_px * self.floor_m_per_px))))
        shades = rng.uniform(0.75, 1.15, size=(4, 4))
        base = np.array([150.0, 165.0, 175.0])  # BGR: warm grey lino
        block = np.zeros((period_px, period_px, 3), np.float32)
        for i in range(4):
            for j in range(4):
                block[i * tile_px:(i + 1) * tile_px, j * tile_px:(j + 1) * tile_px] = base * shades[i, j]
        grain = _smooth_noise(rng, (period_px, period_px), 3)[..., None]
        block *= 0.85 + 0.3 * grain
        block[::tile_px, :] = 70.0  # grout lines
        block[:, ::tile_px] = 70.0
        floor = np.tile(block, (n_periods, n_periods, 1))
        return np.ascontiguousarray(np.clip(floor, 0, 255).astype(np.uint8))

    def _make_wall(self, rng: np.random.Generator, height_px: int) -> np.ndarray:
        width_px = int(round(2.0 * math.pi * self.fx))
        wall = np.empty((height_px, width_px, 3), np.float32)
        wall[:] = (200.0, 215.0, 225.0)
        wall *= (0.8 + 0.3 * _smooth_noise(rng, (height_px, width_px), 40))[..., None]
        wall[height_px - 60:] *= 0.55  # skirting band just above the floor
        posters = [_colour_map(np.load(_sample_data("jacksboro_fault_dem.npz"))["elevation"], "gist_earth"),
                   _colour_map(np.load(_sample_data("topobathy.npz"))["topo"], "terrain"),
                   cv2.imread(str(_sample_data("Minduka_Present_Blue_Pack.png")), cv2.IMREAD_COLOR),
                   cv2.imread(str(_sample_data("logo2.png")), cv2.IMREAD_COLOR)]
        posters = [p for p in posters if p is not None]
        x = int(rng.integers(0, 200))
        while x < width_px - 400:
            kind = rng.random()
            if kind < 0.25:  # a door: dark frame, plain panel, handle
                w, h = int(0.9 * self.fx / 3), int(2.0 * self.fx / 3)
                y1 = height_px - 40
                wall[y1 - h:y1, x:x + w] = rng.uniform(60, 140, 3)
                wall[y1 - h + 10:y1, x + 10:x + w - 10] *= 1.3
                wall[y1 - h // 2 - 6:y1 - h // 2 + 6, x + w - 40:x + w - 22] = 40.0
            else:  # a poster from a real image
                poster = posters[int(rng.integers(len(posters)))]
                scale = rng.uniform(150, 320) / max(poster.shape[:2])
                poster = cv2.resize(poster, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                h, w = poster.shape[:2]
                y0 = int(rng.integers(height_px - 60 - 250 - h, height_px - 60 - h - 20))
                wall[y0 - 6:y0 + h + 6, x - 6:x + w + 6] = 30.0
                wall[y0:y0 + h, x:x + w] = poster
            x += w + int(rng.integers(40, 180))
        wall = np.clip(wall, 0, 255).astype(np.uint8)
        wall = cv2.GaussianBlur(wall, (3, 3), 0)
        # Append a wrap-around margin so any window of up to 2048 columns is one slice.
        return np.ascontiguousarray(np.concatenate([wall, wall[:, :2048]], axis=1))

    @property
    def wall_period_px(self) -> int:
        return self.wall.shape[1] - 2048

    def view(self, T_world_camera: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """The background seen by an ideal pinhole camera ``K`` of ``size`` (w, h) at
        ``T_world_camera`` (its roll must be zero: pan and tilt only)."""
        width, height = size
        out = np.empty((height, width, 3), np.uint8)
        R, C = T_world_camera[:3, :3], T_world_camera[:3, 3]
        axis = R[:, 2]
        yaw = math.atan2(axis[1], axis[0])
        pitch = math.asin(max(-1.0, min(1.0, axis[2])))
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        horizon = cy + fy * math.tan(pitch)  # rows above this look at the wall (pitch up: lower)
        split = int(min(height, max(0, math.ceil(horizon))))
        if split > 0:
            c0 = int(round(-cx - yaw * fx)) % self.wall_period_px
            wall_rows = self.wall.shape[0]
            r_end = wall_rows  # the wall's foot is at the horizon (sub-pixel offset ignored)
            r0 = r_end - split
            if r0 >= 0:
                out[:split] = self.wall[r0:r_end, c0:c0 + width]
            else:
                out[-r0:split] = self.wall[0:r_end, c0:c0 + width]
                out[:-r0] = self.wall[0, c0:c0 + width]
        if split < height:
            # Shift the texture origin by whole pattern periods so the camera stays mid-texture.
            half = self.floor_extent_m / 2.0
            x0 = math.floor(C[0] / self.period_m) * self.period_m - half
            y0 = math.floor(C[1] / self.period_m) * self.period_m - half
            s = self.floor_m_per_px
            world_from_texel = np.array([[s, 0.0, x0 + 0.5 * s], [0.0, s, y0 + 0.5 * s], [0.0, 0.0, 1.0]])
            Rt = R.T
            cam_from_floor = np.column_stack([Rt[:, 0], Rt[:, 1], -Rt @ C])
            H = np.asarray(K) @ cam_from_floor @ world_from_texel
            H = np.array([[1.0, 0, 0], [0, 1.0, -split], [0, 0, 1.0]]) @ H
            cv2.warpPerspective(self.floor, H, (width, height - split), dst=out[split:],
                                flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=self.floor_colour)
        return out


# --------------------------------------------------------------------------------------
# Lens distortion
# --------------------------------------------------------------------------------------


class Lens:
    """Precomputed distortion: the ideal pinhole image is rendered on a canvas large enough
    to cover every distorted pixel's source, then ``cv2.remap`` produces the distorted frame.

    For each output pixel p_d the map holds p_u = undistortPoints(p_d) (OpenCV's inverse of
    its own distortion model), shifted into the canvas.
    """

    def __init__(self, camera: CameraModel):
        self.camera = camera
        w, h = camera.width, camera.height
        self.identity = not np.any(camera.dist)
        if self.identity:
            self.canvas_K = camera.K.copy()
            self.canvas_size = (w, h)
            self.maps = None
            return
        grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)), axis=-1)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9)
        ideal = cv2.undistortPoints(grid.reshape(-1, 1, 2), camera.K, camera.dist, None, None, camera.K,
                                    criteria).reshape(h, w, 2)
        margin_x = int(math.ceil(max(0.0, -ideal[..., 0].min(), ideal[..., 0].max() - (w - 1)))) + 2
        margin_y = int(math.ceil(max(0.0, -ideal[..., 1].min(), ideal[..., 1].max() - (h - 1)))) + 2
        self.canvas_K = camera.K.copy()
        self.canvas_K[0, 2] += margin_x
        self.canvas_K[1, 2] += margin_y
        self.canvas_size = (w + 2 * margin_x, h + 2 * margin_y)
        map_x = (ideal[..., 0] + margin_x).astype(np.float32)
        map_y = (ideal[..., 1] + margin_y).astype(np.float32)
        self.maps = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2)

    def apply(self, canvas: np.ndarray, out: Optional[np.ndarray] = None) -> np.ndarray:
        if self.identity:
            return canvas
        return cv2.remap(canvas, self.maps[0], self.maps[1], cv2.INTER_LINEAR, dst=out, borderMode=cv2.BORDER_REPLICATE)


# --------------------------------------------------------------------------------------
# Motion blur
# --------------------------------------------------------------------------------------


def smear(image: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Straight-line motion blur of displacement (dx, dy) pixels: the mean of sub-pixel shifted
    copies (``cv2.warpAffine``) at evenly spaced points of the path, one per pixel of length.
    Equal to convolving with an anti-aliased line kernel, and several times faster than
    ``filter2D`` with such a kernel. Returns ``image`` itself when the smear is under half a pixel."""
    length = math.hypot(dx, dy)
    if length < 0.5:
        return image
    samples = int(math.ceil(length)) + 1
    acc = np.zeros(image.shape, np.float32)
    shape = (image.shape[1], image.shape[0])
    for s in np.linspace(-0.5, 0.5, samples):
        M = np.array([[1.0, 0.0, s * dx], [0.0, 1.0, s * dy]])
        cv2.accumulate(cv2.warpAffine(image, M, shape, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT), acc)
    return acc * (1.0 / samples)


def smear_reach(dx: float, dy: float) -> int:
    """How many pixels a smear of (dx, dy) spreads an edge outwards."""
    return int(math.ceil(max(abs(dx), abs(dy)) / 2.0)) + 1


def blur_vectors(camera: CameraModel, R0: np.ndarray, t0: np.ndarray, R1: np.ndarray, t1: np.ndarray,
                 yaw_rate_rad_s: float, pitch_rate_rad_s: float, dt: float,
                 exposure_s: float = DEFAULT_EXPOSURE_S) -> tuple[tuple[float, float], tuple[float, float]]:
    """Smear vectors (pixels over the exposure) from motion.

    Target: its centre's ideal-image displacement between the plane poses ``(R0, t0)`` and
    ``(R1, t1)`` taken ``dt`` apart, scaled to the exposure; this is fx times the target's
    angular rate relative to the camera times the exposure, so it grows with that rate.
    Background (distant): the image motion under the camera's yaw and pitch rates,
    (fx wz, fy wy) times the exposure (yawing left moves the scene right, pitching up
    moves it down).
    """
    if dt <= 0:
        return (0.0, 0.0), (0.0, 0.0)
    centre = np.zeros((1, 2))
    p0 = project_plane_points(camera, R0, t0, centre, distorted=False)[0]
    p1 = project_plane_points(camera, R1, t1, centre, distorted=False)[0]
    scale = exposure_s / dt
    target = ((p1[0] - p0[0]) * scale, (p1[1] - p0[1]) * scale)
    background = (camera.fx * yaw_rate_rad_s * exposure_s, camera.fy * pitch_rate_rad_s * exposure_s)
    return target, background


# --------------------------------------------------------------------------------------
# The renderer
# --------------------------------------------------------------------------------------


@dataclass
class RenderInfo:
    """What the renderer drew: ideal-pinhole corners of the plane in the output frame (before
    distortion), the mipmap level used, and whether any of the plane was in view."""

    corners_px: np.ndarray
    mip_level: int
    visible: bool


class Renderer:
    """Renders frames of ``camera``: the torso plane (``texture``, ``size_m``) at a pose in the
    camera optical frame, over the background seen from the camera's world pose.

    Order (like a real camera): background (smeared by camera rotation), the plane (its own
    smear, alpha-composited so that its edges smear into the background), the lens
    (distortion remap), then sensor noise (seeded by ``seed``).
    """

    def __init__(self, camera: Optional[CameraModel] = None, texture: Optional[np.ndarray] = None,
                 size_m=TORSO_SIZE_M, background: Optional[Background] = None, seed: int = 0):
        self.camera = camera or sim_camera()
        self.size_m = (float(size_m[0]), float(size_m[1]))
        texture = load_texture(self.size_m) if texture is None else texture
        if texture.ndim != 3 or texture.shape[2] != 3 or texture.dtype != np.uint8:
            raise ValueError("texture must be a BGR uint8 image")
        # Mipmaps (BGRA, alpha 255) so that minified texture does not alias.
        self.mips = self._mipmaps(texture)
        # Seen from the front, the shirt shows no print: a plain cloth of the print's mean colour.
        front = np.empty_like(texture)
        front[:] = texture.reshape(-1, 3).mean(axis=0)
        self.front_mips = self._mipmaps(front)
        self.lens = Lens(self.camera)
        self.background = background if background is not None else Background(self.camera.fx, seed=seed)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self._noise_bank: Optional[np.ndarray] = None

    _NOISE_MARGIN = 64

    @staticmethod
    def _mipmaps(texture: np.ndarray) -> list[np.ndarray]:
        level = cv2.cvtColor(np.ascontiguousarray(texture), cv2.COLOR_BGR2BGRA)
        mips = [level]
        while min(level.shape[:2]) > 16:
            level = cv2.pyrDown(level)
            mips.append(level)
        return mips

    def _noise(self, shape: tuple[int, ...], std: float) -> np.ndarray:
        """Gaussian sensor noise (float32) of ``std`` grey levels: a window at a random offset into
        a bank of unit noise drawn once (drawing 0.9 M normals per frame costs 3 ms; a window
        costs nothing and still differs from frame to frame)."""
        m = self._NOISE_MARGIN
        if self._noise_bank is None or self._noise_bank.shape[0] < shape[0] + m or self._noise_bank.shape[1] < shape[1] + m:
            self._noise_bank = self.rng.standard_normal((shape[0] + m, shape[1] + m) + tuple(shape[2:]), dtype=np.float32)
        y, x = (int(v) for v in self.rng.integers(0, m, size=2))
        window = self._noise_bank[y:y + shape[0], x:x + shape[1]]
        return window * np.float32(std)

    def _mip(self, K: np.ndarray, t: np.ndarray) -> int:
        """The level where one texel covers between half and one image pixel at the plane's depth."""
        z = max(float(t[2]), 1e-3)
        px_per_texel = K[0, 0] * (self.size_m[0] / self.mips[0].shape[1]) / z
        level = int(math.floor(math.log2(1.0 / px_per_texel))) if px_per_texel < 1.0 else 0
        return min(max(level, 0), len(self.mips) - 1)

    def render(self, R: np.ndarray, t: np.ndarray, T_world_camera: Optional[np.ndarray] = None, *,
               target_blur_px=(0.0, 0.0), background_blur_px=(0.0, 0.0), noise_std: float = 0.0,
               distort: bool = True, background: bool = True, out: Optional[np.ndarray] = None) -> tuple[np.ndarray, RenderInfo]:
        """One BGR uint8 frame of ``camera`` size and what was drawn. With ``out`` (an array of
        that shape, e.g. a loaned bus slot), the frame is written there and ``out`` returned.

        ``R, t``: plane pose in the camera optical frame. ``T_world_camera``: the camera's world
        pose for the background (default: at the origin, 1.2 m up, looking along world x).
        ``distort=False`` renders the ideal pinhole image (what perception sees after
        undistortion); ``background=False`` draws on mid grey.
        """
        R = np.asarray(R, float)
        t = np.asarray(t, float)
        K = self.lens.canvas_K if distort else self.camera.K
        size = self.lens.canvas_size if distort else (self.camera.width, self.camera.height)
        if background:
            if T_world_camera is None:
                T_world_camera = camera_pose(0.0, 0.0, 0.0, 0.0, 0.0)
            canvas = self.background.view(T_world_camera, K, size)
            if math.hypot(*background_blur_px) >= 0.5:
                # Camera rotation is mostly yaw: a box along each image axis is the fast smear.
                kx = max(1, int(round(abs(background_blur_px[0]))))
                ky = max(1, int(round(abs(background_blur_px[1]))))
                canvas = cv2.blur(canvas, (kx, ky))
        else:
            canvas = np.full((size[1], size[0], 3), 128, np.uint8)
        offset = np.array([K[0, 2] - self.camera.cx, K[1, 2] - self.camera.cy])
        corners = plane_homography(K, R, t) @ np.column_stack([plane_corners_m(self.size_m), np.ones(4)]).T
        in_front = bool(np.all(corners[2] > 1e-6))
        corners_px = (corners[:2] / np.where(np.abs(corners[2]) < 1e-12, 1e-12, corners[2])).T
        level = self._mip(K, t)
        visible = False
        if in_front:
            pad = 2 + smear_reach(*target_blur_px)
            x0 = max(0, int(math.floor(corners_px[:, 0].min())) - pad)
            y0 = max(0, int(math.floor(corners_px[:, 1].min())) - pad)
            x1 = min(size[0], int(math.ceil(corners_px[:, 0].max())) + pad + 1)
            y1 = min(size[1], int(math.ceil(corners_px[:, 1].max())) + pad + 1)
            if x1 > x0 and y1 > y0:
                visible = True
                from_behind = float(R[:, 2] @ t) > 0.0  # the normal points away: we see the back
                mip = (self.mips if from_behind else self.front_mips)[level]
                texel = self.size_m[0] / mip.shape[1]
                plane_from_texel = np.array([[texel, 0.0, -self.size_m[0] / 2 + 0.5 * texel],
                                             [0.0, self.size_m[1] / mip.shape[0], -self.size_m[1] / 2 + 0.5 * self.size_m[1] / mip.shape[0]],
                                             [0.0, 0.0, 1.0]])
                H = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1.0]]) @ plane_homography(K, R, t) @ plane_from_texel
                layer = cv2.warpPerspective(mip, H, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                            borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
                # The warp with a zero border yields premultiplied colour: out = bg (1 - a) + layer.
                layer = smear(layer, *target_blur_px).astype(np.float32, copy=False)
                alpha = layer[..., 3:4] * (1.0 / 255.0)
                region = canvas[y0:y1, x0:x1]
                region[:] = np.clip(region * (1.0 - alpha) + layer[..., :3], 0, 255).astype(np.uint8)
        frame = self.lens.apply(canvas, None if noise_std > 0 else out) if distort else canvas
        if noise_std > 0:
            frame = cv2.add(frame, self._noise(frame.shape, noise_std), dst=out, dtype=cv2.CV_8U)
        if out is not None and frame is not out:  # the last step could not write there (no lens, no noise)
            np.copyto(out, frame)
            frame = out
        return frame, RenderInfo(corners_px - offset, level, visible)


@functools.lru_cache(maxsize=4)
def _cached_renderer(camera_key: tuple) -> Renderer:
    width, height, K, dist = camera_key
    return Renderer(CameraModel(width, height, np.array(K).reshape(3, 3), np.array(dist)))


def cached_renderer(camera: Optional[CameraModel] = None) -> Renderer:
    """A shared :class:`Renderer` (default texture and background, seed 0) for ``camera``
    (default ``sim_camera()``); building one costs about half a second."""
    camera = camera or sim_camera()
    return _cached_renderer((camera.width, camera.height, tuple(camera.K.ravel()), tuple(camera.dist)))


def render_view(R: np.ndarray, t: np.ndarray, camera: Optional[CameraModel] = None, **options) -> np.ndarray:
    """Render one frame of the torso plane at pose ``(R, t)`` (camera optical frame) with
    ``camera`` (default ``sim_camera()``); ``options`` are those of :meth:`Renderer.render`
    (``T_world_camera``, ``target_blur_px``, ``background_blur_px``, ``noise_std``,
    ``distort``, ``background``)."""
    return cached_renderer(camera).render(R, t, **options)[0]


# --------------------------------------------------------------------------------------
# The enrolment view
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Template:
    """The fronto-parallel enrolment view (thesis 3.7 step 1) of the torso plane at
    ``distance_m`` on the optical axis of the ideal (undistorted) sim camera.

    ``image`` is the crop holding only the plane (no background), ``box`` = (x, y, w, h) that
    crop in ``frame`` (the whole ideal frame, background included). ``camera`` is the
    pinhole camera of the crop (principal point shifted by the crop offset, no distortion):
    a template pixel (u, v) is the plane point ``(u - cx, v - cy) * distance_m / fx`` metres,
    i.e. ``plane_from_pixel @ (u, v, 1)``.
    """

    image: np.ndarray
    frame: np.ndarray
    box: tuple[int, int, int, int]
    distance_m: float
    size_m: tuple[float, float]
    camera: CameraModel
    plane_from_pixel: np.ndarray = field(repr=False)


def fronto_parallel_template(distance_m: float = 1.5, camera: Optional[CameraModel] = None,
                             renderer: Optional[Renderer] = None) -> Template:
    """Render the enrolment view: the plane facing the camera (R = I) at t = (0, 0, d)."""
    if not distance_m > 0:
        raise ValueError(f"template distance must be positive, not {distance_m}")
    renderer = renderer or cached_renderer(camera)
    cam = renderer.camera
    ideal = CameraModel(cam.width, cam.height, cam.K, np.zeros(5))
    frame, info = renderer.render(np.eye(3), np.array([0.0, 0.0, distance_m]), distort=False)
    c = info.corners_px
    # Pixel centres strictly inside the plane's edges (texture edges fall between centres).
    x0, y0 = int(math.ceil(c[:, 0].min())), int(math.ceil(c[:, 1].min()))
    x1, y1 = int(math.floor(c[:, 0].max())), int(math.floor(c[:, 1].max()))
    x0, y0 = max(0, x0), max(0, y0)
    x1, y1 = min(cam.width - 1, x1), min(cam.height - 1, y1)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"the plane at {distance_m} m does not fit the frame")
    image = np.ascontiguousarray(frame[y0:y1 + 1, x0:x1 + 1])
    K = ideal.K.copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    crop_camera = CameraModel(image.shape[1], image.shape[0], K, np.zeros(5))
    plane_from_pixel = np.array([[distance_m / K[0, 0], 0.0, -K[0, 2] * distance_m / K[0, 0]],
                                 [0.0, distance_m / K[1, 1], -K[1, 2] * distance_m / K[1, 1]],
                                 [0.0, 0.0, 1.0]])
    return Template(image, frame, (x0, y0, image.shape[1], image.shape[0]), float(distance_m),
                    renderer.size_m, crop_camera, plane_from_pixel)
