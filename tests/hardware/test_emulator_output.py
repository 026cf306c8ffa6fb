"""services/hardware/emulators/output.py: the queued bytes handed out once, the time-step guard."""
import math

from services.hardware.emulators.output import drain, is_time_step


def test_drain_hands_out_the_queued_bytes_once():
    out = bytearray(b"\xfa\xfb\x03")
    assert drain(out) == b"\xfa\xfb\x03" and out == bytearray()
    assert drain(out) == b""


def test_only_a_positive_finite_step_moves_time():
    assert is_time_step(0.01)
    assert not any(is_time_step(dt) for dt in (0.0, -0.01, math.inf, math.nan))
