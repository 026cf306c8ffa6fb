"""Scene light and auto-exposure of the sim camera (services/capture/render/light.py)."""
import numpy as np
import pytest

from services.capture.render.light import AutoExposure, Lighting, apply_light


def test_brightness_swings_up_to_40_percent_over_seconds():
    light = Lighting(seed=2)
    values = np.array([light.brightness(t) for t in np.arange(0.0, 60.0, 0.05)])
    assert values.min() >= 0.6 - 1e-9 and values.max() <= 1.4 + 1e-9
    assert values.max() - values.min() > 0.5
    assert np.abs(np.diff(values)).max() < 0.04  # smooth: under 0.8 per second, changes over seconds


def test_the_shadow_band_sweeps_across_the_image():
    light = Lighting(seed=0, band_period_s=9.0)
    starts = [light.band_columns(t, 700)[0] for t in np.arange(0.0, 9.0, 0.5)]
    assert min(starts) < 0 and max(starts) > 500
    x0, gain = light.band_columns(0.0, 700)
    assert gain.min() == pytest.approx(0.55) and gain.max() <= 1.0


def test_auto_exposure_lags_a_step_in_brightness():
    exposure = AutoExposure(time_constant_s=0.8)
    assert exposure.update(0.0, 1.0) == pytest.approx(1.0)
    after = exposure.update(0.8, 0.5)  # the scene halves; the gain heads for 2 with a 0.8 s lag
    assert after == pytest.approx(1.0 + (1 - np.exp(-1)) * 1.0)
    for t in np.arange(0.85, 6.0, 0.05):
        last = exposure.update(t, 0.5)
    assert last == pytest.approx(2.0, rel=1e-3)


def test_apply_light_scales_and_darkens_the_band_only():
    canvas = np.full((10, 50, 3), 100, np.uint8)
    apply_light(canvas, 1.5, (10, np.full(20, 0.5, np.float32)))
    assert canvas[0, 5].tolist() == [150] * 3 and canvas[0, 15].tolist() == [75] * 3 and canvas[0, 40].tolist() == [150] * 3
