"""shared/backoff.py: the retry schedule and which failures are said."""
import pytest

from shared.backoff import Backoff


def test_doubles_to_the_cap_and_resets():
    b = Backoff(0.1, 0.5)
    assert [b.next_delay() for _ in range(6)] == pytest.approx([0.1, 0.2, 0.4, 0.5, 0.5, 0.5])
    assert b.failures == 6
    b.reset()
    assert b.failures == 0 and b.next_delay() == 0.1


def test_zero_first_delay_is_followed_by_the_floor():
    b = Backoff(0.0, 0.2, floor_s=0.05)
    assert [b.next_delay() for _ in range(5)] == pytest.approx([0.0, 0.05, 0.1, 0.2, 0.2])


def test_refuses_a_schedule_that_cannot_be():
    for first, cap in ((1.0, 0.5), (-0.1, 1.0)):
        with pytest.raises(ValueError):
            Backoff(first, cap)


def test_a_repeating_failure_is_said_at_failures_1_2_4_8_and_at_least_once_a_minute():
    b = Backoff(0.1, 0.5, report_max_s=60.0)
    said = []
    for _ in range(300):  # about 150 s of retrying at 0.5 s
        b.next_delay()
        if b.should_report():
            said.append(b.failures)
    assert said[:8] == [1, 2, 4, 8, 16, 32, 64, 128]
    assert said[8] <= 128 + 121  # 60 s at 0.5 s after the last report
    gaps = [after - before for before, after in zip(said, said[1:])]
    assert max(gaps) * 0.5 <= 60.0 + 0.5
    assert len(said) < 300 // 10
    b.reset()
    b.next_delay()
    assert b.should_report()  # a new outage is said at once
