"""The image-based visual servoing simulations of thesis section 3.1.1 (`follow experiment ibvs`).

A free-flying 6-DOF camera servoes four points of a planar target from a fronto-parallel
start to a desired view with the classical IBVS law (Chaumette and Hutchinson 2008)::

    s_dot = L v,   L_i = [[-f/Z, 0, x/Z, x y/f, -(f^2 + x^2)/f,  y],        (eq. 3.1.2)
                          [0, -f/Z, y/Z, (f^2 + y^2)/f, -x y/f, -x]]
    v = -gamma L^+ (s - s*)                                                  (eq. 3.1.4-3.1.5)

with (x, y) in pixels from the principal point, f in pixels, Z the depth of each point,
v = (vx, vy, vz, wx, wy, wz) the camera twist in its own optical frame and L^+ the
Moore-Penrose pseudo-inverse of the stacked 8x6 matrix.

The camera pose is carried with strapdown kinematics (appendix E.1): the body-frame twist
is integrated on SE(3), T <- T exp(dt [v, w]^) (scipy's matrix exponential), which is the
exact solution of the appendix's C_dot = C Omega, X_dot = C v_c (eq. E.1.2-E.1.5) for a
twist held constant over the step, so the attitude needs no re-normalisation.

Cases (thesis figures 3.1-3.9): ``ideal`` (gamma 50, command updated every 1 ms step, true
depths), ``delay`` (gamma 2.5, features sampled at 12.5 fps and the command computed from a
frame applied one frame, 80 ms, later and held), ``delay_constant_depth`` (as ``delay`` with
every Z in L replaced by the constant desired depth Z*), and ``delay_gain50`` (the ideal
gain with the delay, to show why the thesis had to drop it: the sampled error obeys
e(k+1) = e(k) - gamma T e(k-1), stable only for gamma T < 1, i.e. gamma < 12.5 1/s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm
from scipy.spatial.transform import Rotation


FOCAL_PX = 12.5e-3 / 7.5e-6  # the thesis camera: 12.5 mm lens on 7.5 um pixels (3.6.1) = 1666.7 px
SIM_STEP_S = 1e-3  # integration step; gamma * step = 0.05 in the ideal case
FRAME_PERIOD_S = 0.08  # 80 ms = 12.5 fps (3.1.1)
DURATION_S = 5.0
SETTLING_FRACTION = 0.02  # settled once the error stays within 2 % of its initial value
DIVERGED_FACTOR = 10.0  # an error this many times the initial one ends the run as diverged
MIN_DEPTH_M = 0.05  # a point this close to (or behind) the camera ends the run as diverged

# Target: a 0.4 m square, fronto-parallel 1 m in front of the initial camera (world frame =
# initial camera optical frame: x right, y down, z forward).
TARGET_POINTS_W = np.array([[-0.2, -0.2, 1.0], [0.2, -0.2, 1.0], [0.2, 0.2, 1.0], [-0.2, 0.2, 1.0]])


def _pose(rotation: Rotation, position) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation.as_matrix()
    T[:3, 3] = position
    return T


INITIAL_POSE_W = np.eye(4)
# Desired: 0.4 m right, 0.1 m up, 0.2 m closer, turned to face the target centre obliquely
# (-26.6 deg yaw, -6.4 deg pitch) and rolled 40 deg about the optical axis. The thesis only
# says "an arbitrary set of desired positions"; this one needs all six degrees of freedom and
# gives a perspective-distorted, rotated desired quadrilateral.
DESIRED_POSE_W = _pose(Rotation.from_euler("YXZ", [-26.57, -6.38, 40.0], degrees=True), [0.4, -0.1, 0.2])


@dataclass(frozen=True)
class IbvsCase:
    name: str
    gamma: float  # 1/s
    frame_period_s: float | None = None  # None: the command is recomputed every SIM_STEP_S
    delay_s: float = 0.0  # transport delay between a frame and the command it produces
    constant_depth: bool = False  # use Z* for every point in L


CASES = (
    IbvsCase("ideal", 50.0),
    IbvsCase("delay", 2.5, FRAME_PERIOD_S, FRAME_PERIOD_S),
    IbvsCase("delay_constant_depth", 2.5, FRAME_PERIOD_S, FRAME_PERIOD_S, constant_depth=True),
    IbvsCase("delay_gain50", 50.0, FRAME_PERIOD_S, FRAME_PERIOD_S),
)


@dataclass
class IbvsRun:
    case: IbvsCase
    times_s: np.ndarray  # (N,)
    features_px: np.ndarray  # (N, 4, 2)
    desired_px: np.ndarray  # (4, 2)
    positions_m: np.ndarray  # (N, 3) camera centre in the world
    poses: list[np.ndarray] = field(repr=False)  # first and last 4x4 camera poses
    diverged_at_s: float | None = None

    @property
    def error_px(self) -> np.ndarray:
        """Largest distance of any point from its desired position, per time step (px)."""
        return np.linalg.norm(self.features_px - self.desired_px, axis=2).max(axis=1)

    def summary(self) -> dict:
        error = self.error_px
        settled = error <= SETTLING_FRACTION * error[0]
        # Settling time: the first instant after which the error never leaves the 2 % band.
        outside = np.nonzero(~settled)[0]
        if self.diverged_at_s is not None or not settled[-1]:
            settling = None
        else:
            settling = float(self.times_s[outside[-1] + 1]) if outside.size else 0.0
        final_pose = self.poses[-1]
        rotation_error = Rotation.from_matrix(DESIRED_POSE_W[:3, :3].T @ final_pose[:3, :3]).magnitude()
        return {
            "final_feature_error_px": None if self.diverged_at_s is not None else float(error[-1]),
            "settling_time_s": settling,
            "camera_path_length_m": float(np.linalg.norm(np.diff(self.positions_m, axis=0), axis=1).sum()),
            "initial_feature_error_px": float(error[0]),
            "final_position_error_m": float(np.linalg.norm(final_pose[:3, 3] - DESIRED_POSE_W[:3, 3])),
            "final_rotation_error_deg": float(np.degrees(rotation_error)),
            "diverged": self.diverged_at_s is not None,
            "diverged_at_s": self.diverged_at_s,
            "gamma": self.case.gamma,
            "frame_period_s": self.case.frame_period_s,
            "delay_s": self.case.delay_s,
            "constant_depth": self.case.constant_depth,
        }


def project(pose_w: np.ndarray, points_w: np.ndarray, focal_px: float = FOCAL_PX) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (from the principal point) and depths of world points seen from pose_w.

    pose_w maps camera to world (x_w = R x_c + t), so x_c = R^T (x_w - t); (x, y) = f (X, Y)/Z.
    """
    points_c = (points_w - pose_w[:3, 3]) @ pose_w[:3, :3]
    depths = points_c[:, 2]
    return focal_px * points_c[:, :2] / depths[:, None], depths


def interaction_matrix(features_px: np.ndarray, depths: np.ndarray, focal_px: float = FOCAL_PX) -> np.ndarray:
    """The stacked 2n x 6 interaction matrix of eq. 3.1.2 (pixel form, f in pixels)."""
    f = focal_px
    rows = []
    for (x, y), Z in zip(features_px, np.broadcast_to(depths, len(features_px))):
        rows.append([-f / Z, 0.0, x / Z, x * y / f, -(f * f + x * x) / f, y])
        rows.append([0.0, -f / Z, y / Z, (f * f + y * y) / f, -x * y / f, -x])
    return np.array(rows)


def ibvs_twist(features_px, desired_px, depths, gamma: float, focal_px: float = FOCAL_PX) -> np.ndarray:
    """v = -gamma L^+ (s - s*) (eq. 3.1.4-3.1.5): the camera twist (vx, vy, vz, wx, wy, wz)."""
    L = interaction_matrix(features_px, depths, focal_px)
    error = (np.asarray(features_px) - np.asarray(desired_px)).ravel()
    return -gamma * np.linalg.pinv(L) @ error


def twist_matrix(twist: np.ndarray) -> np.ndarray:
    """The 4x4 se(3) element [[Omega, v], [0, 0]] of twist (v, w); Omega = [w]x (eq. E.1.3)."""
    v, (wx, wy, wz) = twist[:3], twist[3:]
    return np.array([[0.0, -wz, wy, v[0]], [wz, 0.0, -wx, v[1]], [-wy, wx, 0.0, v[2]], [0.0, 0.0, 0.0, 0.0]])


def twist_step(twist: np.ndarray, dt: float) -> np.ndarray:
    """exp(dt [twist]^): the body-frame motion over dt of a twist held constant (appendix E.1)."""
    return expm(twist_matrix(np.asarray(twist, dtype=float)) * dt)


def integrate_twist(pose_w: np.ndarray, twist: np.ndarray, dt: float) -> np.ndarray:
    """Strapdown update T(t + dt) = T(t) exp(dt [v, w]^), twist in the body (camera) frame."""
    return pose_w @ twist_step(twist, dt)


def simulate(case: IbvsCase, duration_s: float = DURATION_S, step_s: float = SIM_STEP_S) -> IbvsRun:
    """Run one case from INITIAL_POSE_W towards the view from DESIRED_POSE_W."""
    desired_px, desired_depths = project(DESIRED_POSE_W, TARGET_POINTS_W)
    constant_depth = float(desired_depths.mean())
    steps = int(round(duration_s / step_s))
    frame_steps = 1 if case.frame_period_s is None else max(1, int(round(case.frame_period_s / step_s)))
    delay_steps = int(round(case.delay_s / step_s))

    pose = INITIAL_POSE_W.copy()
    twist = np.zeros(6)
    motion = np.eye(4)
    pending: list[tuple[int, np.ndarray]] = []  # (step at which it takes effect, twist)
    times, features, positions = [], [], []
    diverged_at = None
    initial_error = np.linalg.norm(project(pose, TARGET_POINTS_W)[0] - desired_px, axis=1).max()
    for k in range(steps + 1):
        image_px, depths = project(pose, TARGET_POINTS_W)
        error = np.linalg.norm(image_px - desired_px, axis=1).max() if np.all(depths > MIN_DEPTH_M) else math.inf
        if not np.isfinite(error) or error > DIVERGED_FACTOR * initial_error:
            diverged_at = k * step_s
            break
        times.append(k * step_s)
        features.append(image_px)
        positions.append(pose[:3, 3].copy())
        if k == steps:
            break
        if k % frame_steps == 0:
            depth_in_law = np.full(4, constant_depth) if case.constant_depth else depths
            pending.append((k + delay_steps, ibvs_twist(image_px, desired_px, depth_in_law, case.gamma)))
        if pending and pending[0][0] <= k:
            _, twist = pending.pop(0)
            motion = twist_step(twist, step_s)
        pose = pose @ motion
    return IbvsRun(case, np.array(times), np.array(features), desired_px, np.array(positions),
                   [INITIAL_POSE_W.copy(), pose], diverged_at)


def run_all(duration_s: float = DURATION_S) -> dict[str, IbvsRun]:
    return {case.name: simulate(case, duration_s) for case in CASES}


def plot_runs(runs: dict[str, IbvsRun], path: str) -> None:
    """Per case: the features' image paths (thesis figures 3.1/3.4/3.7) and the camera path (3.3/3.6/3.9)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(4.2 * len(runs), 8.4))
    for column, (name, run) in enumerate(runs.items()):
        ax = fig.add_subplot(2, len(runs), column + 1)
        for i in range(4):
            ax.plot(run.features_px[:, i, 0], run.features_px[:, i, 1], lw=1)
        for quad, style in ((run.features_px[0], "b-"), (run.desired_px, "k:")):
            closed = np.vstack([quad, quad[:1]])
            ax.plot(closed[:, 0], closed[:, 1], style)
        ax.set_title(f"{name} (gamma {run.case.gamma:g})" + (" diverged" if run.diverged_at_s is not None else ""))
        ax.set_xlabel("x (px)")
        ax.set_ylabel("y (px)")
        ax.invert_yaxis()
        ax.set_aspect("equal", adjustable="datalim")
        ax3 = fig.add_subplot(2, len(runs), len(runs) + column + 1, projection="3d")
        p = run.positions_m
        ax3.plot(p[:, 0], p[:, 2], -p[:, 1], "r-")
        for pose in run.poses:
            axis = pose[:3, 2] * 0.15
            ax3.quiver(pose[0, 3], pose[2, 3], -pose[1, 3], axis[0], axis[2], -axis[1], color="g")
        ax3.scatter(TARGET_POINTS_W[:, 0], TARGET_POINTS_W[:, 2], -TARGET_POINTS_W[:, 1], c="k", s=8)
        ax3.set_xlabel("x (m)")
        ax3.set_ylabel("z (m)")
        ax3.set_zlabel("-y (m)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
