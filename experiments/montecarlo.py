"""The controller Monte Carlo of thesis section 4.4.1.2 (`follow experiment montecarlo`).

Each run draws a constant target forward speed v_t ~ U(0, 2) m/s and turn rate
omega_t ~ U(-pi/2, pi/2) rad/s (the platform limits, section 3.6.3). The target is a
unicycle (eq. 2.5.1) starting 1 m (the following distance d*) in front of the robot,
facing the same way: the robot starts at the desired pose. Every frame (12 Hz, the
design rate of eq. 3.6.5):

1. The true pose of the target in the camera frame (camera on the pan axis, panned by
   the PTU) gives tx, tz and yaw; the detector sees the target only while
   - it is inside the field of view (|bearing off the optical axis| <= 45 deg, Table 4.1),
   - the range is within 0.5-4 m and |yaw| <= 60 deg (Table 4.1), and
   - the feature count of eq. 4.2.1, N = 400 exp(-yaw^2 / (2 15^2)) exp(-(rho - d*)^2 / 2)
     (yaw in degrees, rho - d* the translation from the template view, as in section 4.2),
     is at least ``min_features`` (8: a homography from fewer is not attempted, as in the
     pose simulation). The yaw here is taken along the line of sight (what a centred
     camera measures): turning the camera about its centre does not change the view of
     the plane, only where it falls in the image, which the field-of-view check covers.
   A frame that fails any of these ends the run as a failure (the target is lost).
2. The measured pose is the true one plus a Gaussian error with the first-order
   (Cramér-Rao) covariance of a least-squares homography pose from N points with
   10 px pixel noise (section 4.4.1.2), see :func:`pose_error_covariance`. This replaces
   the thesis's per-frame RANSAC + decomposition by its small-noise equivalent (no
   outliers are simulated, so RANSAC's consensus set is every point) and keeps a run
   cheap enough for 1000 runs x 4 controllers.
3. One frame of processing delay: the controller and the PTU act on the previous
   frame's measurement. The PTU points at the measured bearing (its dynamics neglected,
   section 3.6.2). The controller's command passes the platform limits
   (services.controller.laws.limit) and moves the robot (eq. 2.5.1).
4. A run succeeds once the target has walked ``distance`` metres (20) or after
   ``max_time`` seconds (40) for slow targets, whichever comes first.

All controllers see the same targets and the same noise draws. Controllers: ``p2p``,
``direction``, ``hybrid-printed`` and ``hybrid-prose`` (eq. 3.6.14 both ways; ``hybrid`` in
the JSON is the weighting chosen, the prose one) on the delayed measurement, and ``fov``
and ``hold`` (this project's; ``hold`` is the default) on the ctrv tracker's estimate (see
:class:`Controller`). JSON: ``runs``,
``seed``, ``hybrid_weighting``, ``controllers`` {NAME: {success_rate, failures,
failure_causes}}, ``elapsed_s``, ``plot`` when one was written.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from services.controller import laws
from services.controller.law_registry import make_law
from services.controller.laws import DEFAULT_GAINS, DESIGN_LIMITS, Gains, Limits

CONTROLLERS = ("p2p", "direction", "hybrid-printed", "hybrid-prose", "fov", "hold")
CAUSES = ("fov", "range", "yaw", "features")
#: the per-frame noise model holds (runs, 16, 2, 6) arrays: keep them within a few hundred MB
MAX_RUNS = 20_000


@dataclass(frozen=True)
class Scenario:
    """Parameters of the Monte Carlo (defaults: section 4.4.1.2, tables 4.1 and eq. 4.2.1)."""

    rate_hz: float = laws.DESIGN_RATE_HZ
    distance_m: float = 20.0
    max_time_s: float = 40.0
    desired_range_m: float = laws.DESIRED_RANGE_M
    min_features: int = 8
    ideal_features: float = 400.0
    yaw_sigma_deg: float = 15.0
    range_sigma_m: float = 1.0
    pixel_noise_px: float = 10.0
    focal_px: float = 1800.0  # K of eq. 4.2.2
    half_fov_rad: float = math.radians(45.0)
    min_range_m: float = 0.5
    max_range_m: float = 4.0
    max_yaw_rad: float = math.radians(60.0)
    pan_limit_rad: float = math.radians(159.0)  # PTU-D46 pan range
    target_v_max_m_s: float = laws.V_MAX_M_S
    target_omega_max_rad_s: float = laws.OMEGA_MAX_RAD_S
    delay_frames: int = 1
    template_size_m: float = 1.0  # side of the square template plane (section 4.2: X, Y in [-0.5, 0.5] m)


# 4 x 4 grid standing for the N template points spread uniformly over the 1 m x 1 m
# plane of section 4.2 (X, Y in [-0.5, 0.5] m); each grid point weighs N / 16.
_G = np.array([-0.375, -0.125, 0.125, 0.375])
_GRID = np.stack(np.meshgrid(_G, _G, indexing="ij"), axis=-1).reshape(-1, 2)


def feature_count(yaw_rad, tz_from_template_m, sc: Scenario = Scenario()):
    """Eq. 4.2.1: N = 400 exp(-yaw_deg^2 / (2 * 15^2)) exp(-tz^2 / (2 * 1^2))."""
    yaw_deg = np.degrees(yaw_rad)
    return sc.ideal_features * np.exp(-(yaw_deg**2) / (2 * sc.yaw_sigma_deg**2)) * np.exp(
        -(np.asarray(tz_from_template_m) ** 2) / (2 * sc.range_sigma_m**2)
    )


def pose_error_covariance(tx, tz, yaw, n_features, sc: Scenario = Scenario()):
    """First-order covariance of the pose from a least-squares fit to N noisy points.

    The template points X_i = (x_i, y_i, 0) map to the camera as P_i = R_y(yaw) X_i + t,
    t = (tx, 0, tz), and project to u_i = f P_x / P_z, v_i = f P_y / P_z. A small pose
    error (d_omega, d_t) moves P_i by d_omega x (R X_i) + d_t, so the image Jacobian is

        J_i = f [[1/Z, 0, -X/Z^2], [0, 1/Z, -Y/Z^2]] @ [-[R X_i]_x | I_3]

    and with independent pixel noise sigma the error covariance is
    sigma^2 (sum_i J_i^T J_i)^-1 (the Cramér-Rao bound, reached by least squares at small
    noise). Returns (runs, 6, 6) over [d_omega_x, d_omega_y, d_omega_z, d_tx, d_ty, d_tz];
    d_omega_y is the yaw error (eq. 3.3.12).
    """
    tx = np.asarray(tx, float)
    tz = np.asarray(tz, float)
    c, s = np.cos(yaw), np.sin(yaw)
    gx, gy = _GRID[:, 0] * sc.template_size_m, _GRID[:, 1] * sc.template_size_m
    # R_y(yaw) (x, y, 0) = (c x, y, -s x)
    rx = c[:, None] * gx[None, :]
    ry = np.broadcast_to(gy[None, :], rx.shape)
    rz = -s[:, None] * gx[None, :]
    px, py, pz = rx + tx[:, None], ry, rz + tz[:, None]
    pz = np.maximum(pz, 1e-3)
    f = sc.focal_px
    runs, m = rx.shape
    jp = np.zeros((runs, m, 2, 3))
    jp[..., 0, 0] = f / pz
    jp[..., 0, 2] = -f * px / pz**2
    jp[..., 1, 1] = f / pz
    jp[..., 1, 2] = -f * py / pz**2
    # -[r]_x
    neg_skew = np.zeros((runs, m, 3, 3))
    neg_skew[..., 0, 1], neg_skew[..., 0, 2] = rz, -ry
    neg_skew[..., 1, 0], neg_skew[..., 1, 2] = -rz, rx
    neg_skew[..., 2, 0], neg_skew[..., 2, 1] = ry, -rx
    dp = np.concatenate([neg_skew, np.broadcast_to(np.eye(3), (runs, m, 3, 3))], axis=-1)  # (runs, m, 3, 6)
    jac = jp @ dp  # (runs, m, 2, 6)
    weight = np.asarray(n_features, float)[:, None, None] / m
    info = np.einsum("rmki,rmkj->rij", jac, jac) * weight / sc.pixel_noise_px**2
    info += np.eye(6) * 1e-9
    return np.linalg.inv(info)


@dataclass
class RunSet:
    """Targets of one Monte Carlo: constant speeds and the noise stream seed."""

    v_t: np.ndarray
    omega_t: np.ndarray
    seed: int


def draw_targets(runs: int, seed: int, sc: Scenario = Scenario()) -> RunSet:
    rng = np.random.default_rng(seed)
    v_t = rng.uniform(0.0, sc.target_v_max_m_s, runs)
    omega_t = rng.uniform(-sc.target_omega_max_rad_s, sc.target_omega_max_rad_s, runs)
    return RunSet(v_t, omega_t, seed)


@dataclass
class Outcome:
    success: np.ndarray
    cause: np.ndarray  # "" for successes
    time_s: np.ndarray
    min_features: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def summary(self) -> dict:
        runs = len(self.success)
        causes = {c: int(np.sum(self.cause == c)) for c in CAUSES}
        return {
            "success_rate": float(np.mean(self.success)) if runs else 0.0,
            "failures": int(runs - np.sum(self.success)),
            "failure_causes": causes,
        }


class Controller:
    """One controller over all runs: law, PI integral, previous command, limits.

    A law that uses the target's velocity (``fov``) is fed by this project's tracker
    (services.tracker, ``ctrv`` model, one per run) from the delayed measurements and the
    robot's odometry, predicted to the control time; the thesis laws get the delayed
    measurement itself, as in section 4.4.1.2.
    """

    def __init__(self, name: str, runs: int, dt: float, gains: Gains, limits: Limits, desired_range_m: float,
                 filtered: bool = False):
        self.law = make_law(name, gains, desired_range_m)
        self.dt = dt
        self.limits = limits
        self.integral = np.zeros(runs)
        self.v = np.zeros(runs)
        self.omega = np.zeros(runs)
        self.trackers = None
        if self.law.uses_target_velocity or filtered:
            from services.tracker.ekf import Tracker, TrackerConfig

            config = TrackerConfig(model="ctrv", nominal_rate_hz=1.0 / dt)
            self.trackers = [Tracker(config) for _ in range(runs)]

    def step(self, t, measurement, robot, alive):
        tx, tz, phi, weight, t_capture = measurement
        vx = vz = om = 0.0
        if self.trackers is not None:
            from services.tracker.models import PoseSample

            tx, tz, phi = tx.copy(), tz.copy(), phi.copy()
            vx, vz, om = np.zeros_like(tx), np.zeros_like(tx), np.zeros_like(tx)
            xr, yr, th = robot
            for i in np.flatnonzero(alive):
                tracker = self.trackers[i]
                tracker.add_odometry(t, xr[i], yr[i], th[i], self.v[i], self.omega[i])
                if t_capture[i] >= 0:
                    tracker.update(PoseSample(float(t_capture[i]), tx[i], tz[i], phi[i], weight[i]))
                est = tracker.estimate(t)
                if est.status != "lost":
                    tx[i], tz[i], phi[i], vx[i], vz[i], om[i] = est.tx, est.tz, est.phi, est.vx, est.vz, est.omega
        v_raw, omega_raw = self.law(tx, tz, phi, self.integral, vx, vz, om)
        geo = self.law.geometry(tx, tz, phi)
        self.integral = laws.integrate(self.integral, geo.range_error_m, self.dt, v_raw, self.limits)
        self.v, self.omega = laws.limit(v_raw, omega_raw, self.v, self.omega, self.dt, self.limits)
        return self.v, self.omega


def simulate(name: str, targets: RunSet, sc: Scenario = Scenario(), gains: Gains = DEFAULT_GAINS,
             limits: Limits = DESIGN_LIMITS, bar=None, filtered: bool = False, rows=None) -> Outcome:
    """Run every target against controller ``name``; vectorised over runs.

    ``filtered`` feeds a thesis law through the ctrv tracker too (the ablation that tells the
    law's share of ``fov``'s gain from the tracker's). ``rows`` (indices into ``targets``)
    simulates only those runs, each with the noise it gets in a simulation of all of them (every
    step draws the noise of every run and keeps these rows; runs do not interact), so the
    outcomes of a split of the runs are those of one call (what :func:`run_all`'s ``jobs`` uses)."""
    total = len(targets.v_t)
    rows = np.arange(total) if rows is None else np.asarray(rows, int)
    runs = len(rows)
    v_t, omega_t = targets.v_t[rows], targets.omega_t[rows]
    dt = 1.0 / sc.rate_hz
    steps = steps_per_controller(sc)
    noise = np.random.default_rng(targets.seed + 1)  # same draws for every controller
    d_star = sc.desired_range_m
    # world: robot at the origin facing +x, target d* ahead facing +x
    xr, yr, th = np.zeros(runs), np.zeros(runs), np.zeros(runs)
    xt, yt, psi = np.full(runs, d_star), np.zeros(runs), np.zeros(runs)
    pan = np.zeros(runs)
    walked = np.zeros(runs)
    alive = np.ones(runs, bool)
    success = np.zeros(runs, bool)
    cause = np.full(runs, "", dtype=object)
    t_end = np.full(runs, sc.max_time_s)
    # delayed measurements (base-aligned frame at capture): start at the desired pose
    start = (np.zeros(runs), np.full(runs, d_star), np.zeros(runs), np.ones(runs), np.full(runs, -1.0))
    queue = [start] * sc.delay_frames
    ctrl = Controller(name, runs, dt, gains, limits, d_star, filtered)
    for k in range(steps):
        t = k * dt
        # -- 1. what the camera sees now
        cam = th + pan
        dx, dy = xt - xr, yt - yr
        tz_c = dx * np.cos(cam) + dy * np.sin(cam)
        tx_c = dx * np.sin(cam) - dy * np.cos(cam)
        yaw_c = laws.wrap(cam - psi)  # the plane's yaw in the camera frame (what eq. 3.3.12 measures)
        # the view of the plane (foreshortening, hence the feature count) depends on the
        # line of sight, not on where the camera points: a camera turning about its centre
        # changes the image by a pure rotation. So the detection limits use the yaw seen
        # along the line of sight (= the yaw a centred camera measures) and the range.
        yaw_los = laws.wrap(np.arctan2(dy, dx) - psi)
        off_axis = np.arctan2(tx_c, tz_c)
        rng_c = np.hypot(tx_c, tz_c)
        n = feature_count(yaw_los, rng_c - d_star, sc)
        checks = (
            ("fov", np.abs(off_axis) > sc.half_fov_rad),
            ("range", (rng_c < sc.min_range_m) | (rng_c > sc.max_range_m)),
            ("yaw", np.abs(yaw_los) > sc.max_yaw_rad),
            ("features", n < sc.min_features),
        )
        for label, failed in checks:
            newly = alive & failed
            cause[newly] = label
            t_end[newly] = t
            alive &= ~failed
        done = alive & (walked >= sc.distance_m)
        success |= done
        t_end[done] = t
        alive &= ~done
        if not alive.any():
            break
        # -- 2. the noisy measurement, converted to the base-aligned frame
        cov = pose_error_covariance(tx_c, tz_c, yaw_c, np.maximum(n, sc.min_features), sc)
        err = np.einsum("rij,rj->ri", np.linalg.cholesky(cov), noise.standard_normal((total, 6))[rows])
        mtx, mtz, myaw = tx_c + err[:, 3], tz_c + err[:, 5], yaw_c + err[:, 1]
        # camera -> base: (x, y) = Rz(pan) (tz, -tx); phi_base = yaw_cam - pan
        bx = mtz * np.cos(pan) + mtx * np.sin(pan)
        by = mtz * np.sin(pan) - mtx * np.cos(pan)
        # inlier weight w = 1 - n_i / n_t (3.5): no outliers are simulated, so the missing
        # share of the ideal feature count stands for it (1 - certainty, section 4.2)
        weight = np.clip(1.0 - n / sc.ideal_features, 0.0, 1.0)
        queue.append((-by, bx, laws.wrap(myaw - pan), weight, np.full(runs, t)))
        # -- 3. act on the delayed measurement
        delayed = queue.pop(0)
        mtx_d, mtz_d = delayed[0], delayed[1]
        v, w = ctrl.step(t, delayed, (xr, yr, th), alive)
        pan = np.clip(np.arctan2(-mtx_d, mtz_d), -sc.pan_limit_rad, sc.pan_limit_rad)
        # PTU set-point is the measured bearing; the robot turns during the frame, so the
        # pan relative to the base is what the PTU holds (it does not counter-rotate)
        v = np.where(alive, v, 0.0)
        w = np.where(alive, w, 0.0)
        # -- 4. move (eq. 2.5.1, midpoint heading)
        xr += v * np.cos(th + w * dt / 2) * dt
        yr += v * np.sin(th + w * dt / 2) * dt
        th = laws.wrap(th + w * dt)
        xt += v_t * np.cos(psi + omega_t * dt / 2) * dt
        yt += v_t * np.sin(psi + omega_t * dt / 2) * dt
        psi = laws.wrap(psi + omega_t * dt)
        walked += v_t * dt
        if bar is not None:
            bar.update(1)
    success |= alive  # survived max_time
    return Outcome(success, cause, t_end)


def steps_per_controller(sc: Scenario = Scenario()) -> int:
    """Time steps of one controller's runs (they step together): the progress total."""
    return int(math.ceil(sc.max_time_s * sc.rate_hz))


def run_all(runs: int, seed: int, controllers=CONTROLLERS, sc: Scenario = Scenario(), bar=None, jobs: int = 1):
    """(targets, {controller: Outcome}); ``bar``: a tqdm-like progress bar of
    ``steps_per_controller(sc) * len(controllers)`` steps, or None.

    ``jobs`` > 1 splits each controller's runs over that many processes (spawned: no fork of a
    process that may hold a Zenoh session), with the outcomes of one process (see
    :func:`simulate`'s ``rows``); the bar then advances as the parts finish. Worth it for the
    tracker-fed laws (``fov``, ``hold``): one Python tracker per run is most of their time."""
    targets = draw_targets(runs, seed, sc)
    steps = steps_per_controller(sc)
    if jobs > 1 and runs > 1:
        return targets, _run_split(targets, controllers, sc, bar, min(jobs, runs), steps)
    results = {}
    done = 0
    for name in controllers:
        results[name] = simulate(name, targets, sc, bar=bar)
        done += steps
        if bar is not None:
            bar.update(done - bar.n)  # a controller that ends early still fills its share
    return targets, results


def _run_split(targets: RunSet, controllers, sc: Scenario, bar, jobs: int, steps: int) -> dict[str, Outcome]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    runs = len(targets.v_t)
    parts = [np.arange(j, runs, jobs) for j in range(jobs)]  # interleaved: alike mixes of targets
    merged = {name: Outcome(np.zeros(runs, bool), np.full(runs, "", dtype=object), np.zeros(runs)) for name in controllers}
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(simulate, name, targets, sc, rows=rows): (name, rows)
                   for name in controllers for rows in parts}
        for future in as_completed(futures):
            name, rows = futures[future]
            part = future.result()
            merged[name].success[rows], merged[name].cause[rows], merged[name].time_s[rows] = part.success, part.cause, part.time_s
            if bar is not None:
                bar.update(steps * len(rows) / runs)
    if bar is not None:
        bar.update(steps * len(controllers) - bar.n)
    return {name: merged[name] for name in controllers}


def plot(path: str, targets: RunSet, results: dict[str, Outcome]) -> None:
    """Figure 4.12: success (1) / failure (0) of each run over target v and omega."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results)
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 4), sharey=True, squeeze=False)
    for ax, name in zip(axes[0], names):
        ok = results[name].success
        ax.scatter(targets.v_t[ok], targets.omega_t[ok], s=6, c="tab:green", label="success (1)")
        ax.scatter(targets.v_t[~ok], targets.omega_t[~ok], s=6, c="tab:red", label="failure (0)")
        ax.set_title(f"{name}: {100 * ok.mean():.1f} % success")
        ax.set_xlabel("target forward velocity (m/s)")
    axes[0][0].set_ylabel("target angular velocity (rad/s)")
    axes[0][-1].legend(loc="upper right", fontsize=7)
    fig.suptitle(f"Controller Monte Carlo (thesis fig. 4.12), {len(targets.v_t)} runs, seed {targets.seed}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


