"""deploy/bench/world_perception.py's yaw metric on hand-made rows."""
import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "deploy" / "bench" / "world_perception.py"


@pytest.fixture(scope="module")
def world_perception():
    spec = importlib.util.spec_from_file_location("world_perception", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_yaw_error_is_summarised_per_visible_band_all_and_measured(world_perception):
    rows = [
        {"visible": 0.5, "yaw_error_deg": -30.0, "yaw_measured": False},
        {"visible": 0.6, "yaw_error_deg": 12.0, "yaw_measured": True},
        {"visible": 0.69, "yaw_error_deg": 2.0, "yaw_measured": True},
        {"visible": 0.7, "yaw_error_deg": -1.0, "yaw_measured": True},  # the next band: [0.7, 0.9)
        {"visible": 1.0, "yaw_error_deg": 4.0, "yaw_measured": False},
        {"visible": 0.95},  # not detected: no error, not counted
        {"visible": 0.2, "yaw_error_deg": 90.0, "yaw_measured": True},  # below every band
    ]
    out = world_perception.yaw_error_summary(rows)
    assert list(out) == ["0.4-0.7", "0.7-0.9", "0.9-1"]
    low = out["0.4-0.7"]
    assert low["all"] == {"n": 3, "p50": 12.0, "p90": pytest.approx(26.4), "over_10": 2, "over_20": 1}
    assert low["measured"] == {"n": 2, "p50": 7.0, "p90": pytest.approx(11.0), "over_10": 1, "over_20": 0}
    assert out["0.7-0.9"]["all"]["n"] == 1 and out["0.7-0.9"]["all"]["p50"] == 1.0
    assert out["0.9-1"]["all"]["n"] == 1 and out["0.9-1"]["measured"] == {"n": 0, "p50": None, "p90": None, "over_10": 0, "over_20": 0}
