"""Control laws of thesis section 3.6, vectorised over numpy arrays (scalars work too).

Thesis constants
----------------
Tables 3.2 and 3.3 as printed, the design sample rate (12 Hz, eq. 3.6.5), the
linearisation point (eq. 3.6.4) and the platform limits. The printed signs
belong to the thesis's own feedback convention (plant eq. 3.6.3, figures 3.24,
3.26, 3.29, where the controller sits in a negative-feedback loop); the laws
below apply the same magnitudes with REP-103 signs (v forward positive,
omega counter-clockwise positive, pan positive left), so that every loop is the
negative-feedback loop the root-locus designs intended.

Inputs: the target state in the *base-aligned camera frame*
------------------------------------------------------------
``tx`` (m, to the right), ``tz`` (m, forward along the robot's x axis) and
``phi`` (rad) = robot heading minus target heading, i.e. the yaw
(eq. 3.3.12, positive when the target faces to the right) that a camera on the
pan axis looking along the robot's forward axis would measure.
:func:`geometry` derives from it the thesis's quantities for a PTU that keeps
the target centred (section 3.6.1):

- range ``rho = sqrt(tx^2 + tz^2)``, range error ``e = rho - d*``
  (d* the following distance at which the template was enrolled);
- pan angle ``alpha = atan2(-tx, tz)`` (eq. 3.6.1 with the camera centred);
- platform heading relative to the target's facing direction
  ``theta = phi`` (the thesis's ``theta = phi_c + alpha``, eq. 3.6.3, with
  phi_c the yaw the centred camera measures);
- centred-camera yaw ``phi_c = phi + alpha`` (what perception measures, and
  what the feature-count model and the hybrid weighting use);
- cross-track error ``cross_track`` = signed distance of the robot from the line
  through the target along its facing direction, positive when the robot is to
  the left of that line (the thesis's ``tx`` of eq. 3.6.11, section 3.6.4).

Laws (REP-103 signs, gains from tables 3.2/3.3)
-----------------------------------------------
- forward PI, eq. 3.6.7 in the parallel form of figure 3.24
  (C(z) = K1 + tau_i Ts / (z - 1), zero at z = 0.9958)::

      v(k) = -K1 e(k) - tau_i * Ts * sum_{m<k} e(m)   (= 1.5 e + 0.075 * integral of e dt)

- point-to-point rotation, eq. 3.6.9: ``omega1 = K2 alpha``
- direction-based, eq. 3.6.11: ``omega2 = -K3 theta + K4 cross_track``
  (= -3 theta - 10 cross_track: turn back towards the target's line and heading),
  here with a bounded approach angle (see :func:`omega_direction`): identical to 3.6.11
  to first order, but it never asks for more than ``approach_max`` across the line
- hybrid gain scheduling, eq. 3.6.14 with w = min(|phi_c| / phi_max, 1)::

      printed: omega = w omega1 + (1 - w) omega2
      prose:   omega = (1 - w) omega1 + w omega2   (sharp turns favour omega2)

  ``hybrid`` is the weighting chosen from the Monte Carlo (docs/tracking-control.md);
  both are available by name.
- ``fov``: this project's controller (added with the Monte Carlo, see docs/tracking-control.md).
- ``hold``: this project's default, the hybrid's turn with the person's velocity fed
  forward (services/controller/hold.py).

Limits: :func:`limit` clips speeds to the platform's (shared/platform.py; the thesis's
design maxima are |v| <= 2 m/s, |omega| <= pi/2 rad/s, section 3.6.3) and rates to the
acceleration limits.
"""
from __future__ import annotations

import math
from typing import Annotated, Callable, NamedTuple

import msgspec
import numpy as np

from shared.geometry import wrap_angle as wrap  # the one angle wrap; experiments use it as laws.wrap
from shared import platform
from shared.platform import DESIGN_OMEGA_MAX_RAD_S, DESIGN_V_MAX_M_S, SpeedLimits

# -- thesis constants (tables 3.2, 3.3; section 3.6) ---------------------------------------
#: Table 3.2: forward proportional gain (thesis sign convention).
THESIS_K1 = -1.5
#: Table 3.2: forward integral "time constant" (thesis sign convention; enters as tau_i * Ts).
THESIS_TAU_I = -0.075
#: Table 3.2: rotation gain on the pan angle alpha (eq. 3.6.9).
THESIS_K2 = 2.5
#: Table 3.3: gain on the relative orientation phi + alpha (eq. 3.6.11).
THESIS_K3 = 3.0
#: Table 3.3: gain on the cross-track error tx (eq. 3.6.11, thesis sign convention).
THESIS_K4 = -10.0
#: Eq. 3.6.14: largest detectable orientation (Table 4.1: yaw +-60 deg).
THESIS_PHI_MAX_RAD = math.radians(60.0)
#: Eq. 3.6.5: the z-domain design sample rate (the vision frame rate).
DESIGN_RATE_HZ = 12.0
DESIGN_DT_S = 1.0 / DESIGN_RATE_HZ
#: Eq. 3.6.4: linearisation point.
LINEARISATION_POINT = {"tx_m": 0.0, "tz_m": 1.0, "theta_rad": 0.0, "v_m_s": 0.75, "omega_rad_s": 0.0}
#: Section 3.6.3: platform limits (the design maxima, shared/platform.py).
V_MAX_M_S = DESIGN_V_MAX_M_S
OMEGA_MAX_RAD_S = DESIGN_OMEGA_MAX_RAD_S
#: Desired following distance (the template's enrolment distance; eq. 3.6.4's tz = 1 m).
DESIRED_RANGE_M = 1.0

#: Thesis design figures (section 3.6.3-3.6.4), for comparison by experiments/controller_design.py.
THESIS_DESIGN_FIGURES = {
    "forward": {"bandwidth_rad_s": 1.4, "phase_margin_deg": 91.7, "closed_loop_poles": [[0.893, 0.0]],
                "controller_zero": 0.9958},
    "rotation_p2p": {"bandwidth_rad_s": 2.87, "phase_margin_deg": 79.1,
                     "closed_loop_poles": [[0.0908, 0.0488], [0.0908, -0.0488]], "damping": 0.87},
    "orientation_inner": {"bandwidth_rad_s": 0.25, "phase_margin_deg": 89.4, "closed_loop_poles": [[0.9792, 0.0]]},
    "crosstrack_outer": {"bandwidth_rad_s": 1.75, "phase_margin_deg": 52.3,
                         "closed_loop_poles": [[0.80, 0.27], [0.80, -0.27]], "damping": 0.468},
}


class Gains(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Controller gains, thesis sign convention (tables 3.2, 3.3), plus this project's ``fov`` gains."""

    k1: float = THESIS_K1
    tau_i: float = THESIS_TAU_I
    k2: float = THESIS_K2
    k3: float = THESIS_K3
    k4: float = THESIS_K4
    phi_max_rad: float = THESIS_PHI_MAX_RAD
    #: omega_direction's largest approach angle to the target's line (ours); inf = 3.6.11 as printed
    #: (the one gain that may be infinite: its type lets the config loader take ``inf``)
    approach_max_rad: Annotated[float, msgspec.Meta(gt=0.0)] = math.radians(90.0)
    # fov law (ours), see fov_command
    fov_kx: float = 1.5  # 1/s, along-track (the magnitude of K1)
    fov_ky: float = 8.0  # 1/m^2, cross-track (times the reference speed), at full urgency
    fov_ktheta: float = 2.0  # 1/m, heading (times the reference speed)
    fov_k0: float = 2.0  # 1/s, heading when the reference point stands still
    fov_feedforward: float = 1.0  # scale of the target-velocity feedforward (0: feedback only)
    fov_swing: float = 0.5  # scale of the reference point's sideways swing -d* omega_t n
    fov_heading_blend_m_s: float = 0.2  # below this reference speed, face the target's heading
    fov_min_steer_speed_m_s: float = 0.4  # lateral authority kept when the reference point is slow
    fov_calm: float = 0.25  # gain fraction at zero yaw; rises to 1 as the features fade (eq. 4.2.1)
    fov_yaw_sigma_rad: float = math.radians(15.0)  # eq. 4.2.1's yaw spread
    fov_bearing_soft_rad: float = math.radians(70.0)  # beyond this bearing, blend towards omega1 ...
    fov_bearing_hard_rad: float = math.radians(110.0)  # ... reaching it fully here (PTU range, blur)
    # hold law (ours, the default), see services/controller/hold.py
    hold_k: float = 1.5  # 1/s, on the range error (the magnitude of K1)
    hold_feedforward: float = 1.0  # scale of the person's velocity fed forward along the line of sight
    hold_min_closing: float = 0.5  # cos(bearing) floor: the speed asked for a target off to the side

    def validate(self) -> None:
        if self.phi_max_rad <= 0:
            raise ValueError("phi_max_rad must be positive")
        if not self.approach_max_rad > 0:
            raise ValueError("approach_max_rad must be positive (inf: the linear law of eq. 3.6.11)")


#: Table 3.2 (point-to-point) and 3.3 (direction-based) as one default set.
TABLE_3_2 = {"k1": THESIS_K1, "tau_i": THESIS_TAU_I, "k2": THESIS_K2}
TABLE_3_3 = {"k3": THESIS_K3, "k4": THESIS_K4}
DEFAULT_GAINS = Gains()


class Limits(SpeedLimits, frozen=True):
    """The platform's speed limits (shared/platform.py) and this project's acceleration limits."""

    accel_m_s2: float = 2.0
    decel_m_s2: float = 3.0
    angular_accel_rad_s2: float = 6.0

    def validate(self) -> None:
        super().validate()
        if any(v < 0 for v in (self.accel_m_s2, self.decel_m_s2, self.angular_accel_rad_s2)):
            raise ValueError("limits must not be negative")


DEFAULT_LIMITS = Limits()
#: The thesis's design maxima (shared/platform.py) with the same accelerations: what the
#: laws were designed within (the Monte Carlo, the simulator).
DESIGN_LIMITS = Limits(**msgspec.structs.asdict(platform.DESIGN_LIMITS))


class Geometry(NamedTuple):
    """Thesis quantities derived from a base-aligned state (see the module docstring)."""

    range_m: np.ndarray
    range_error_m: np.ndarray
    alpha_rad: np.ndarray  # pan that centres the target, positive left
    theta_rad: np.ndarray  # robot heading minus target heading
    yaw_rad: np.ndarray  # phi_c: yaw measured by the centred camera
    cross_track_m: np.ndarray  # robot left of the target's line: positive
    along_m: np.ndarray  # distance of the robot behind the target along its facing direction


def geometry(tx, tz, phi, desired_range_m: float = DESIRED_RANGE_M) -> Geometry:
    """Derive range, alpha, theta, phi_c and cross-track error from the base-aligned state.

    With the target at base position (x, y) = (tz, -tx) and facing psi = -phi in the base
    frame, the robot (origin) in the target's frame is at along = x cos psi + y sin psi behind
    it and cross_track = x sin psi - y cos psi to its left.
    """
    tx = np.asarray(tx, dtype=float)
    tz = np.asarray(tz, dtype=float)
    phi = np.asarray(phi, dtype=float)
    rng = np.hypot(tx, tz)
    alpha = np.arctan2(-tx, tz)
    x, y, psi = tz, -tx, -phi
    along = x * np.cos(psi) + y * np.sin(psi)
    cross = x * np.sin(psi) - y * np.cos(psi)
    return Geometry(rng, rng - desired_range_m, alpha, wrap(phi), wrap(phi + alpha), cross, along)


# -- the laws --------------------------------------------------------------------------------
def v_pi(geo: Geometry, integral_m_s, gains: Gains = DEFAULT_GAINS):
    """Eq. 3.6.7 (parallel PI of figure 3.24): v = -K1 e - tau_i * integral(e dt).

    ``integral_m_s`` is the running integral of the range error (m s), accumulated by the
    caller from the errors of *previous* samples (sum_{m<k} e(m) Ts), see :func:`integrate`.
    """
    return -gains.k1 * geo.range_error_m - gains.tau_i * np.asarray(integral_m_s, dtype=float)


def omega_p2p(geo: Geometry, gains: Gains = DEFAULT_GAINS):
    """Eq. 3.6.9: omega1 = K2 alpha (turn towards the target the PTU is looking at)."""
    return gains.k2 * geo.alpha_rad


def omega_direction(geo: Geometry, gains: Gains = DEFAULT_GAINS):
    """Eq. 3.6.11 with a bounded approach angle: turn onto the target's line and heading.

    As printed (REP-103 signs), omega2 = -K3 theta + K4 cross_track = -K3 (theta - theta_ref)
    with a heading reference theta_ref = (K4 / K3) cross_track that grows without bound: 1.5 m
    off the line it asks for -15 rad/s, saturates the platform, and spins the robot through
    its reference and away from the target (the ``turn`` scenario of ``follow sim``). Here
    theta_ref saturates smoothly at the approach angle ``a = approach_max`` (the usual
    guidance-law fix), with the same slope at the line, so the small-signal loop (and the
    root-locus design of table 3.3) is unchanged::

        theta_ref = (2 a / pi) atan((pi / (2 a)) (K4 / K3) cross_track)
        omega2    = -K3 wrap(theta - theta_ref)

    ``approach_max_rad = inf`` gives eq. 3.6.11 exactly (no wrap, as printed).
    """
    slope = gains.k4 / gains.k3  # rad of heading reference per metre off the line
    if math.isinf(gains.approach_max_rad):
        return -gains.k3 * geo.theta_rad + gains.k4 * geo.cross_track_m
    shape = 2.0 * gains.approach_max_rad / math.pi
    theta_ref = shape * np.arctan(slope * np.asarray(geo.cross_track_m, float) / shape)
    return -gains.k3 * wrap(geo.theta_rad - theta_ref)


def hybrid_weight(geo: Geometry, gains: Gains = DEFAULT_GAINS):
    """w = min(|phi_c| / phi_max, 1) of eq. 3.6.14 (phi_c: the yaw the camera measures)."""
    return np.clip(np.abs(geo.yaw_rad) / gains.phi_max_rad, 0.0, 1.0)


def omega_hybrid_printed(geo: Geometry, gains: Gains = DEFAULT_GAINS):
    """Eq. 3.6.14 as printed: omega = w omega1 + (1 - w) omega2."""
    w = hybrid_weight(geo, gains)
    return w * omega_p2p(geo, gains) + (1 - w) * omega_direction(geo, gains)


def omega_hybrid_prose(geo: Geometry, gains: Gains = DEFAULT_GAINS):
    """Eq. 3.6.14 as the prose describes it: omega = (1 - w) omega1 + w omega2."""
    w = hybrid_weight(geo, gains)
    return (1 - w) * omega_p2p(geo, gains) + w * omega_direction(geo, gains)


def fov_command(tx, tz, phi, target_vx=0.0, target_vz=0.0, target_omega=0.0, gains: Gains = DEFAULT_GAINS,
                desired_range_m: float = DESIRED_RANGE_M):
    """``fov`` (this project): keep the target in view by tracking the point behind it.

    The detector fails when the centred-camera yaw phi_c or the range error grow (eq. 4.2.1,
    Table 4.1), and phi_c is zero exactly when the robot stands on the target's backward
    axis. So the reference posture is the point G at the following distance d* directly
    behind the target, heading along G's own velocity (the target's velocity estimated by
    the tracker, ``target_v*``, base-aligned frame, and turn rate ``target_omega``)::

        T = (tz, -tx), h = (cos psi, sin psi), n = (-sin psi, cos psi), psi = -phi
        G = T - d* h,      V_G = V_T - s d* omega_t n        (base frame, robot at origin)
        theta_r = atan2(V_G + b h),  v_r = |V_G|,  omega_r = omega_t

    and the robot follows it with Kanayama et al.'s (1990) posture-tracking law on the error
    (e_x, e_y, e_theta) = (G_x, G_y, theta_r), adapted in three ways::

        v     = v_r cos e_theta + k_x e_x
        omega = omega_r + v_r k_theta sin e_theta + u(phi_c) max(v_r, v_min) k_y e_y
                + k_0 (b / (b + v_r)) sin psi
        u(phi_c) = calm + (1 - calm) (1 - exp(-phi_c^2 / (2 sigma^2)))     (sigma = 15 deg)
        omega <- (1 - s) omega + s K2 alpha,  s = clip((|alpha| - a_soft) / (a_hard - a_soft), 0, 1)

    - urgency ``u``: the cross-track gain grows with the share of the ideal features that the
      yaw phi_c already costs (eq. 4.2.1): gentle (``calm`` = 1/4 of k_y) while the view is
      good, so perception noise and latency do not make the robot weave, full as the yaw nears
      the detection limit;
    - ``v_min`` keeps lateral authority when the reference point barely moves (Kanayama's law
      cannot correct a sideways offset at v_r = 0, and a slowly turning target then drifts out
      of the yaw limit); the ``k_0`` term faces the target's heading when it stands;
    - ``b`` (``fov_heading_blend_m_s``) makes the reference heading the target's own when the
      reference speed is below it (noise in a near-zero velocity must not swing the heading);
    - ``s`` (``fov_swing`` = 1/2) scales the reference point's sideways swing: the full swing
      (s = 1, exact for a constant turn) wins more Monte Carlo runs but swings the robot out
      of a sharp path corner, which lost the target in the closed-loop simulation;
    - bearing hand-over: beyond ``a_soft`` (70 deg) the command blends into eq. 3.6.9's turn
      towards the target, fully at ``a_hard`` (110 deg), so the target is never steered out
      behind the robot (the pan runs out and the view blurs).

    Gains tuned on Monte Carlo seed 2, reported on seed 1 (docs/tracking-control.md).

    The PTU keeps the target centred whatever the robot's heading (for a target turning on
    the spot the robot circles it sideways). With zero feedforward (no velocity estimate) it
    still steers towards the reference point. Returns (v, omega) before limits.
    """
    tx = np.asarray(tx, float)
    tz = np.asarray(tz, float)
    psi = -np.asarray(phi, float)
    ff = gains.fov_feedforward
    hx, hy = np.cos(psi), np.sin(psi)
    nx, ny = -hy, hx
    om_t = ff * np.asarray(target_omega, float)
    d = desired_range_m
    gx, gy = tz - d * hx, -tx - d * hy
    # urgency: the share of the ideal features lost to the yaw the centred camera sees
    yaw_c = wrap(np.asarray(phi, float) + np.arctan2(-tx, tz))
    urgency = 1.0 - np.exp(-(yaw_c**2) / (2 * gains.fov_yaw_sigma_rad**2))
    scale = gains.fov_calm + (1.0 - gains.fov_calm) * urgency
    swing = gains.fov_swing
    vgx = ff * np.asarray(target_vz, float) - swing * d * om_t * nx
    vgy = -ff * np.asarray(target_vx, float) - swing * d * om_t * ny
    v_r = np.hypot(vgx, vgy)
    b = gains.fov_heading_blend_m_s
    e_theta = np.arctan2(vgy + b * hy, vgx + b * hx)
    v = v_r * np.cos(e_theta) + gains.fov_kx * gx
    v_steer = np.maximum(v_r, gains.fov_min_steer_speed_m_s)
    standing = b / (b + v_r)  # 1 when the reference point stands still, -> 0 as it moves
    omega = (om_t + v_r * gains.fov_ktheta * np.sin(e_theta) + scale * v_steer * gains.fov_ky * gy
             + gains.fov_k0 * standing * np.sin(psi))
    # never steer the target out behind the robot: far round on the PTU the view blurs and the
    # pan runs out, so a large bearing hands over to turning towards the target (eq. 3.6.9)
    alpha = np.arctan2(-tx, tz)
    span = max(gains.fov_bearing_hard_rad - gains.fov_bearing_soft_rad, 1e-6)
    turn_to_target = np.clip((np.abs(alpha) - gains.fov_bearing_soft_rad) / span, 0.0, 1.0)
    omega = (1.0 - turn_to_target) * omega + turn_to_target * gains.k2 * alpha
    return v, omega


class Law(NamedTuple):
    v: Callable
    omega: Callable
    equation: str


LAWS: dict[str, Law] = {
    "p2p": Law(v_pi, omega_p2p, "3.6.7 + 3.6.9"),
    "direction": Law(v_pi, omega_direction, "3.6.7 + 3.6.11"),
    "hybrid-printed": Law(v_pi, omega_hybrid_printed, "3.6.7 + 3.6.14 as printed"),
    "hybrid-prose": Law(v_pi, omega_hybrid_prose, "3.6.7 + 3.6.14 as described in the prose"),
}
#: Which weighting of eq. 3.6.14 ``hybrid`` means: the Monte Carlo decides (docs/tracking-control.md).
HYBRID_WEIGHTING = "hybrid-prose"
LAWS["hybrid"] = LAWS[HYBRID_WEIGHTING]


class StatelessLaw:
    """A law as a callable over arrays:
    (tx, tz, phi, integral, target_vx, target_vz, target_omega) -> (v, omega) before limits.
    The PI integral lives with the caller (see :func:`integrate`); the thesis laws ignore
    the target velocity."""

    uses_target_velocity = False

    def __init__(self, name: str, gains: Gains = DEFAULT_GAINS, desired_range_m: float = DESIRED_RANGE_M):
        self.name = name
        self.gains = gains
        self.desired_range_m = desired_range_m
        self._law = LAWS.get(name)

    def geometry(self, tx, tz, phi) -> Geometry:
        return geometry(tx, tz, phi, self.desired_range_m)

    def __call__(self, tx, tz, phi, integral_m_s, target_vx=0.0, target_vz=0.0, target_omega=0.0):
        geo = self.geometry(tx, tz, phi)
        return self._law.v(geo, integral_m_s, self.gains), self._law.omega(geo, self.gains)


class FovLaw(StatelessLaw):
    """``fov``: :func:`fov_command`, fed with the tracker's target velocity."""

    uses_target_velocity = True

    def __call__(self, tx, tz, phi, integral_m_s, target_vx=0.0, target_vz=0.0, target_omega=0.0):
        return fov_command(tx, tz, phi, target_vx, target_vz, target_omega, self.gains, self.desired_range_m)


def integrate(integral_m_s, range_error_m, dt_s, v_unclipped, limits: Limits = DEFAULT_LIMITS):
    """Accumulate the PI integral (eq. 3.6.7's sum_{m<k} e(m) Ts) with conditional anti-windup.

    The thesis has no anti-windup; here the integral does not grow while the command is
    saturated in the direction the error pushes (otherwise a long saturation would wind
    it up and overshoot). Returns the new integral.
    """
    integral = np.asarray(integral_m_s, dtype=float)
    error = np.asarray(range_error_m, dtype=float)
    v_unclipped = np.asarray(v_unclipped, dtype=float)
    saturated = ((v_unclipped >= limits.v_max_m_s) & (error > 0)) | (
        (v_unclipped <= -limits.v_reverse_max_m_s) & (error < 0)
    )
    return np.where(saturated, integral, integral + error * dt_s)


def limit(v, omega, v_prev, omega_prev, dt_s, limits: Limits = DEFAULT_LIMITS):
    """Clip to the platform speed limits, then to the acceleration limits over ``dt_s``.

    Non-finite inputs become zero demand. Deceleration towards zero may use ``decel_m_s2``;
    speeding up uses ``accel_m_s2``. The result is always finite and within both limits
    relative to (v_prev, omega_prev), provided those were within the speed limits.
    """
    v = np.nan_to_num(np.asarray(v, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
    omega = np.nan_to_num(np.asarray(omega, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
    dt = max(float(dt_s), 0.0)
    v = np.clip(v, -limits.v_reverse_max_m_s, limits.v_max_m_s)
    omega = np.clip(omega, -limits.omega_max_rad_s, limits.omega_max_rad_s)
    v_prev = np.asarray(v_prev, dtype=float)
    omega_prev = np.asarray(omega_prev, dtype=float)
    # slowing down (towards zero, same sign) may use the stronger deceleration
    slowing = (np.abs(v) < np.abs(v_prev)) & (v * v_prev >= 0)
    step = np.where(slowing, limits.decel_m_s2, limits.accel_m_s2) * dt
    v = np.clip(v, v_prev - step, v_prev + step)
    w_step = limits.angular_accel_rad_s2 * dt
    omega = np.clip(omega, omega_prev - w_step, omega_prev + w_step)
    # a previous command outside the speed limits (a reconfiguration) must not leak through
    v = np.clip(v, -limits.v_reverse_max_m_s, limits.v_max_m_s)
    omega = np.clip(omega, -limits.omega_max_rad_s, limits.omega_max_rad_s)
    return v, omega
