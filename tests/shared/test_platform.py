"""The platform's speed limits: validation and the clamp the hardware applies at the edge."""
import math

import pytest

from shared.platform import SpeedLimits


def test_clamp_to_the_limits_and_refuse_non_finite():
    limits = SpeedLimits(v_max_m_s=1.0, v_reverse_max_m_s=0.5, omega_max_rad_s=1.0)
    assert limits.clamp(2.0, -3.0) == (1.0, -1.0, True)
    assert limits.clamp(-2.0, 0.5) == (-0.5, 0.5, True)
    assert limits.clamp(0.2, 0.1) == (0.2, 0.1, False)
    assert limits.clamp(float("nan"), 0.1) == (0.0, 0.0, True)
    assert limits.clamp(0.1, math.inf) == (0.0, 0.0, True)


@pytest.mark.parametrize("bad", [{"v_max_m_s": -0.1}, {"omega_max_rad_s": math.inf}, {"v_reverse_max_m_s": math.nan}])
def test_validate_refuses_negative_and_non_finite_limits(bad):
    with pytest.raises(ValueError):
        SpeedLimits(**bad).validate()


def test_the_codes_defaults_are_the_robots_safe_limits():
    """Issue 18 item 6: with no [controller.limits] / [hardware.limits], 0.7 m/s (the thesis's
    practical speed); the design maxima only where declared."""
    from services.controller.loop import ControllerConfig
    from services.hardware.pioneer import PioneerConfig
    from services.hardware.service import HardwareConfig
    from shared.platform import DESIGN_LIMITS

    for limits in (ControllerConfig().limits, HardwareConfig().limits, PioneerConfig().limits):
        assert (limits.v_max_m_s, limits.v_reverse_max_m_s, limits.omega_max_rad_s) == (0.7, 0.3, 1.0)
    assert SpeedLimits().clamp(2.0, 0.0) == (0.7, 0.0, True)
    assert DESIGN_LIMITS.v_max_m_s == 2.0 and DESIGN_LIMITS.omega_max_rad_s == pytest.approx(math.pi / 2)
