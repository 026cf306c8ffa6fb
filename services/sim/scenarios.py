"""Walking-person scenarios for the simulated world: the person's path as a function of time.

Pure and deterministic given ``(name, speed, seed)``. World frame of ``SimTruth``: x east,
y north, z up; the person starts at ``start`` = (x, y, heading) and walks forward.

Each scenario is a unicycle driven by a speed profile v(t) and a curvature profile
kappa(s) over the path length s (hand-written here: no library models walking paths):

    x' = v cos(psi),   y' = v sin(psi),   psi' = v kappa(s)

integrated once at construction on a fine grid (forward Euler at 5 ms, the gait is much
slower) and interpolated afterwards. Every profile starts with a 1 s ramp from standing
(people do not start walking at full speed) and is continuous in heading.

- ``straight``: a straight line.
- ``turn``: straight 5 s, a 90 deg left turn on a 2 m radius, straight, a 90 deg right
  turn, and so on (a staircase).
- ``circle``: a 3 m radius circle to the left.
- ``figure8``: two 2.5 m radius circles, left then right, joined tangentially with
  curvature blended over 0.5 m of path.
- ``zigzag``: heading swings +-35 deg about the start heading every ~3 s (segment
  lengths jittered by the seed), each swing a 0.8 s turn.
- ``stop-go``: a straight line, walking 3-5 s, standing 1.5-3 s (seeded), 0.5 s ramps.
- ``approach``: a straight line, walking 5 s, then stopping (0.5 s), standing 2 s, stepping
  back toward the robot at 0.5 m/s for 2.5 s (1.25 m, still facing away: the back stays in
  view), standing 2 s, walking on; again every cycle (the safe distance: 0.8 m).
- ``escape``: a straight line; every 12 s from 6 s the person sidesteps 1.6 m to one side
  (left first, then alternating) and 0.6 m back within 1 s (heading unchanged) and walks on:
  from 1.5 m behind (the sim's following distance) that is a bearing of about 60 deg, out of
  the camera's view.

The torso (what the camera sees) adds a small gait sway to the path: a lateral oscillation
of +-2.5 cm and a torso yaw oscillation of +-3 deg at the gait-cycle frequency (speed / 1.3 m
stride, at most 1.1 Hz), both scaled down at low speed and absent when standing; the gait
phase is drawn from the seed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SCENARIOS = ("straight", "turn", "circle", "figure8", "zigzag", "stop-go", "approach", "escape")
#: the person walks forward along their heading, never faster than the scenario's speed;
#: ``approach`` (stepping back) and ``escape`` (a sidestep lunge, up to 2.5 m/s) break that on purpose
WALKING_FORWARD = SCENARIOS[:6]
APPROACH_BACK_M_S = 0.5  # how fast the person steps back in ``approach``
ESCAPE_SIDE_M, ESCAPE_BACK_M, ESCAPE_S = 1.6, 0.6, 1.0  # the sidestep of ``escape``
ESCAPE_FIRST_S, ESCAPE_EVERY_S = 6.0, 12.0
DEFAULT_SPEED_M_S = 0.7  # the thesis's practical following speed
MAX_SPEED_M_S = 2.5
DEFAULT_HORIZON_S = 900.0
STEP_S = 0.005
RAMP_S = 1.0
SWAY_M = 0.025
SWAY_YAW_RAD = math.radians(3.0)
STRIDE_M = 1.3  # one gait cycle (two steps)
MAX_GAIT_HZ = 1.1


class ScenarioError(ValueError):
    """An unknown scenario or a parameter out of range."""


@dataclass(frozen=True)
class PersonState:
    """The walking person at time ``t_s``.

    ``x_m, y_m, heading_rad``: the torso (the shirt's back plane centre projected on the floor,
    and the direction its back faces away from), gait sway included; this is the ground truth.
    ``path_*``: the smooth path without sway. ``vx_m_s, vy_m_s, speed_m_s, yaw_rate_rad_s``:
    the path's velocity.
    """

    t_s: float
    x_m: float
    y_m: float
    heading_rad: float
    path_x_m: float
    path_y_m: float
    path_heading_rad: float
    vx_m_s: float
    vy_m_s: float
    speed_m_s: float
    yaw_rate_rad_s: float


def _ramp(t: np.ndarray, start: float, duration: float) -> np.ndarray:
    """Smooth 0 -> 1 (cosine) over [start, start + duration]."""
    u = np.clip((t - start) / duration, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(math.pi * u)


class Scenario:
    """The path of one scenario; ``state(t)`` for any t >= 0 (the person stands still after
    ``horizon_s``)."""

    def __init__(self, name: str = "straight", speed_m_s: float = DEFAULT_SPEED_M_S, seed: int = 0,
                 start: tuple[float, float, float] = (0.0, 0.0, 0.0), horizon_s: float = DEFAULT_HORIZON_S):
        if name not in SCENARIOS:
            raise ScenarioError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
        if not (isinstance(speed_m_s, (int, float)) and 0.0 < speed_m_s <= MAX_SPEED_M_S):
            raise ScenarioError(f"speed must be in (0, {MAX_SPEED_M_S}] m/s, not {speed_m_s!r}")
        if not all(math.isfinite(v) for v in start):
            raise ScenarioError(f"start pose must be finite, not {start!r}")
        if not (0.0 < horizon_s <= 24 * 3600.0):
            raise ScenarioError(f"horizon must be in (0, 86400] s, not {horizon_s!r}")
        self.name = name
        self.speed_m_s = float(speed_m_s)
        self.seed = int(seed)
        self.start = tuple(float(v) for v in start)
        rng = np.random.default_rng(self.seed)
        t = np.arange(0.0, horizon_s + STEP_S, STEP_S)
        v = self.speed_m_s * self._speed_profile(t, rng)
        s = np.concatenate([[0.0], np.cumsum(v[:-1] * STEP_S)])
        kappa = self._curvature(s, rng)
        omega = v * kappa
        psi = self.start[2] + np.concatenate([[0.0], np.cumsum(omega[:-1] * STEP_S)])
        x = self.start[0] + np.concatenate([[0.0], np.cumsum((v * np.cos(psi))[:-1] * STEP_S)])
        y = self.start[1] + np.concatenate([[0.0], np.cumsum((v * np.sin(psi))[:-1] * STEP_S)])
        side, back = self._sidesteps(t)  # in the person's frame (left, backward), escape only
        dx, dy = -back * np.cos(psi) - side * np.sin(psi), -back * np.sin(psi) + side * np.cos(psi)
        x, y = x + dx, y + dy
        self._vx = v * np.cos(psi) + (np.gradient(dx, STEP_S) if self.name == "escape" else 0.0)
        self._vy = v * np.sin(psi) + (np.gradient(dy, STEP_S) if self.name == "escape" else 0.0)
        v = np.abs(v)  # stepping back is walking too (gait and sway)
        gait_hz = np.minimum(v / STRIDE_M, MAX_GAIT_HZ)
        phase = rng.uniform(0.0, 2.0 * math.pi) + 2.0 * math.pi * np.concatenate([[0.0], np.cumsum(gait_hz[:-1] * STEP_S)])
        self._t, self._x, self._y, self._psi, self._v, self._omega = t, x, y, psi, v, omega
        self._sway_scale = np.minimum(1.0, v / 0.5)
        self._phase = phase

    # -- profiles -----------------------------------------------------------
    def _sidesteps(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``escape``'s displacement off the walked path: (to the left, backward), metres."""
        side, back = np.zeros_like(t), np.zeros_like(t)
        if self.name != "escape":
            return side, back
        at, direction = ESCAPE_FIRST_S, 1.0
        offset = 0.0
        while at < t[-1]:
            step = _ramp(t, at, ESCAPE_S)
            target = offset + direction * ESCAPE_SIDE_M
            side = np.where(t >= at, offset + (target - offset) * step, side)
            back = back + ESCAPE_BACK_M * step
            offset, direction, at = target, -direction, at + ESCAPE_EVERY_S
        return side, back

    def _speed_profile(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        profile = _ramp(t, 0.0, RAMP_S)
        if self.name == "approach":
            back = -APPROACH_BACK_M_S / self.speed_m_s  # stepping back, as a fraction of the walking speed
            cycle = 5.0 + 0.5 + 2.0 + 2.5 + 2.0
            u = np.mod(t - RAMP_S, cycle)
            walking = np.where(t < RAMP_S, 1.0, 1.0 - _ramp(u, 5.0, 0.5) + _ramp(u, cycle - 0.5, 0.5))
            backing = back * (_ramp(u, 7.5, 0.3) - _ramp(u, 9.7, 0.3))
            return np.where(t < RAMP_S, profile, walking + backing)
        if self.name != "stop-go":
            return profile
        moving = np.ones_like(t)
        edge = RAMP_S + rng.uniform(3.0, 5.0)
        while edge < t[-1]:
            stop = rng.uniform(1.5, 3.0)
            window = slice(int((edge - 0.25) / STEP_S), int((edge + stop + 0.25) / STEP_S) + 2)
            moving[window] -= _ramp(t[window], edge - 0.25, 0.5) - _ramp(t[window], edge + stop - 0.25, 0.5)
            edge += stop + rng.uniform(3.0, 5.0)
        return profile * moving

    def _curvature(self, s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        v = self.speed_m_s
        if self.name in ("straight", "stop-go", "approach", "escape"):
            return np.zeros_like(s)
        if self.name == "circle":
            return np.full_like(s, 1.0 / 3.0)
        if self.name == "turn":
            radius, straight_m = 2.0, 5.0 * v
            arc = radius * math.pi / 2.0
            period = 2.0 * (straight_m + arc)
            u = np.mod(s, period)
            left = (u >= straight_m) & (u < straight_m + arc)
            right = u >= 2.0 * straight_m + arc
            return (left.astype(float) - right.astype(float)) / radius
        if self.name == "figure8":
            radius, blend = 2.5, 0.5
            loop = 2.0 * math.pi * radius
            # +1 on the first loop, -1 on the second, ...; linear between over `blend` metres.
            q = np.mod(s, 2.0 * loop)
            to_switch = np.where(q < loop, loop / 2.0 - np.abs(q - loop / 2.0), -(loop / 2.0 - np.abs(q - 1.5 * loop)))
            sign = np.clip(to_switch / (blend / 2.0), -1.0, 1.0)
            return sign / radius
        # zigzag: turn by +-70 deg (after a first 35 deg) in 0.8 s at each corner.
        kappa = np.zeros_like(s)
        turn_m, amplitude = 0.8 * v, math.radians(35.0)
        corner, direction, swing = 1.5 * v, 1.0, amplitude
        while corner < s[-1]:
            k = direction * swing / turn_m
            kappa[(s >= corner) & (s < corner + turn_m)] = k
            corner += turn_m + rng.uniform(2.5, 3.5) * v
            direction, swing = -direction, 2.0 * amplitude
        return kappa

    # -- queries ------------------------------------------------------------
    @property
    def horizon_s(self) -> float:
        return float(self._t[-1])

    def state(self, t_s: float) -> PersonState:
        """The person at time ``t_s`` (clamped to [0, horizon])."""
        t = min(max(float(t_s), 0.0), self.horizon_s)
        i = min(int(t / STEP_S), len(self._t) - 2)
        f = (t - self._t[i]) / STEP_S
        lerp = lambda a: float(a[i] + f * (a[i + 1] - a[i]))  # noqa: E731
        x, y, psi, v, omega = lerp(self._x), lerp(self._y), lerp(self._psi), lerp(self._v), lerp(self._omega)
        vx, vy = lerp(self._vx), lerp(self._vy)
        if t_s > self.horizon_s:
            v = omega = vx = vy = 0.0
        phase, scale = lerp(self._phase), lerp(self._sway_scale)
        lateral = SWAY_M * scale * math.sin(phase)
        sway_yaw = SWAY_YAW_RAD * scale * math.sin(phase + math.pi / 2.0)  # yaw leads the lateral shift
        return PersonState(
            t_s=t,
            x_m=x - lateral * math.sin(psi),
            y_m=y + lateral * math.cos(psi),
            heading_rad=psi + sway_yaw,
            path_x_m=x,
            path_y_m=y,
            path_heading_rad=psi,
            vx_m_s=vx,
            vy_m_s=vy,
            speed_m_s=math.hypot(vx, vy),
            yaw_rate_rad_s=omega,
        )
