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
