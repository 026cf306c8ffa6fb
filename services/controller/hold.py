"""``hold``, the default law: the thesis's PTU-centred turn with the person's velocity fed forward.

The thesis's forward PI (eq. 3.6.7) needs a standing range error to walk at the person's
speed (the integral builds it up slowly: 0.6 m behind on ``straight`` at 1 m/s). ``hold``
feeds the person's velocity estimated by the tracker (``ctrv``: vx, vz in the base-aligned
frame) forward instead, along the line of sight, and closes the remaining range error with
a proportional term; the turn is eq. 3.6.14's hybrid (the prose weighting, laws.py), which
keeps the PTU-centred robustness of p2p/hybrid at sharp turns and zigzags::

    rho = sqrt(tx^2 + tz^2),  e = rho - d*,  alpha = atan2(-tx, tz)
    v_away = (vx tx + vz tz) / rho                      (the person's speed away from the robot)
    v      = (f v_away + k e) / max(cos alpha, c_min)    (the robot closes at v cos alpha)
    omega  = (1 - w) omega1 + w omega2                   (eq. 3.6.14, prose; w = |phi_c| / phi_max)

``f`` = ``hold_feedforward`` (1), ``k`` = ``hold_k`` (1.5 1/s, the magnitude of K1 of table
3.2), ``c_min`` = ``hold_min_closing`` (0.5: a target far round to the side does not ask for
an unbounded speed). Without a velocity estimate (the thesis tracker) it is a P law. The
platform and safety limits (laws.limit, safety.py) apply afterwards, as for every law.
"""
from __future__ import annotations

import numpy as np

from services.controller import laws
from services.controller.laws import DEFAULT_GAINS, DESIRED_RANGE_M, Gains, StatelessLaw


def hold_command(tx, tz, phi, target_vx=0.0, target_vz=0.0, gains: Gains = DEFAULT_GAINS,
                 desired_range_m: float = DESIRED_RANGE_M):
    """(v, omega) before limits, over arrays or scalars (see the module docstring)."""
    geo = laws.geometry(tx, tz, phi, desired_range_m)
    rho = np.maximum(geo.range_m, 1e-6)
    v_away = (np.asarray(target_vx, float) * np.asarray(tx, float) + np.asarray(target_vz, float) * np.asarray(tz, float)) / rho
    closing = np.maximum(np.cos(geo.alpha_rad), gains.hold_min_closing)
    v = (gains.hold_feedforward * v_away + gains.hold_k * geo.range_error_m) / closing
    return v, laws.omega_hybrid_prose(geo, gains)


class HoldLaw(StatelessLaw):
    """``hold``: :func:`hold_command`, fed with the tracker's target velocity."""

    uses_target_velocity = True

    def __call__(self, tx, tz, phi, integral_m_s, target_vx=0.0, target_vz=0.0, target_omega=0.0):
        return hold_command(tx, tz, phi, target_vx, target_vz, self.gains, self.desired_range_m)
