"""The platform's speed limits: one definition for the controller, the hardware service and the sim.

The defaults are the robot's safe ones: 0.7 m/s, the thesis's practical following speed
(chapter 5: motion blur limits it), 0.3 m/s in reverse and 1 rad/s of turn, as the robot's
deployed config has them. The P3-AT's design maxima in the thesis are 2 m/s and pi/2 rad/s
(section 3.6.3, :data:`DESIGN_LIMITS`); whoever needs more declares it
(``[controller.limits]``, ``[hardware.limits]``, both this class's fields): the simulator
does, to walk its scenarios at 1-1.5 m/s, and the thesis's Monte Carlo. The controller plans within them (services/controller/laws.py adds its
acceleration limits); the hardware service clamps every command to them again at the edge,
so that a wrong or forged command cannot exceed them whatever the controller did.
"""
from __future__ import annotations

import math

import msgspec

#: Section 3.6.3: the platform's design maxima (what the thesis's laws were designed within).
DESIGN_V_MAX_M_S = 2.0
DESIGN_OMEGA_MAX_RAD_S = math.pi / 2


class SpeedLimits(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Largest forward speed, reverse speed (magnitude) and turn rate (magnitude), SI units."""

    v_max_m_s: float = 0.7
    v_reverse_max_m_s: float = 0.3  # backing away from a too-close target, slowly
    omega_max_rad_s: float = 1.0

    def validate(self) -> None:
        values = (self.v_max_m_s, self.v_reverse_max_m_s, self.omega_max_rad_s)
        if not all(math.isfinite(v) and v >= 0 for v in values):
            raise ValueError("speed limits must be finite and not negative")

    def clamp(self, v_m_s: float, omega_rad_s: float) -> tuple[float, float, bool]:
        """(v, omega, clamped?) within the limits; non-finite inputs become zero (reported clamped)."""
        if not (math.isfinite(v_m_s) and math.isfinite(omega_rad_s)):
            return 0.0, 0.0, True
        v = min(max(v_m_s, -self.v_reverse_max_m_s), self.v_max_m_s)
        w = min(max(omega_rad_s, -self.omega_max_rad_s), self.omega_max_rad_s)
        return v, w, v != v_m_s or w != omega_rad_s


#: The thesis's design maxima (section 3.6.3) with 0.5 m/s of reverse: the simulator's and
#: the Monte Carlo's limits, declared where they are used.
DESIGN_LIMITS = SpeedLimits(DESIGN_V_MAX_M_S, 0.5, DESIGN_OMEGA_MAX_RAD_S)
