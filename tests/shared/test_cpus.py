"""shared/cpus.py: the bus threads pinned, compute threads and child processes free."""
import os
import subprocess
import sys
import threading

import pytest

from shared import cpus

pytestmark = pytest.mark.skipif(not cpus.supported(), reason="CPU affinity is Linux-only")


def _thread_cpus(unpin: bool = False) -> set[int]:
    seen = {}

    def run():
        if unpin:
            cpus.unpin_this_thread()
        seen["cpus"] = os.sched_getaffinity(0)

    worker = threading.Thread(target=run)
    worker.start()
    worker.join()
    return seen["cpus"]


def test_specs_are_named_and_checked():
    assert cpus.parse_cpu_spec("auto", {0, 1}) == {0} and cpus.parse_cpu_spec("auto", {3}) == set()
    assert cpus.parse_cpu_spec("none", {0, 1}) == cpus.parse_cpu_spec("", {0, 1}) == set()
    assert cpus.parse_cpu_spec(" 1,0 ", {0, 1}) == {0, 1}
    for bad in ("x", "0;1", "2", "-1", ","):
        with pytest.raises(ValueError):
            cpus.parse_cpu_spec(bad, {0, 1})


def test_bus_threads_pinned_compute_threads_and_children_free():
    everything = cpus.allowed_cpus()
    child = [sys.executable, "-c", "import os; print(*sorted(os.sched_getaffinity(0)))"]
    try:
        assert cpus.pin_this_thread("99") == set() and os.sched_getaffinity(0) == everything  # refused: not pinned
        pinned = cpus.pin_this_thread("auto")
        assert os.sched_getaffinity(0) == (pinned or everything)
        assert _thread_cpus() == (pinned or everything)  # a thread started now inherits the pin
        assert _thread_cpus(unpin=True) == everything  # a compute thread takes every CPU back
        assert cpus.allowed_cpus() == everything  # also seen from a pinned thread
        with cpus.every_cpu():
            started_free = subprocess.run(child, capture_output=True, text=True, check=True).stdout
        assert {int(c) for c in started_free.split()} == everything and os.sched_getaffinity(0) == (pinned or everything)
        if len(everything) >= 2:  # "none" undoes a pin the process inherited
            os.sched_setaffinity(0, {min(everything)})
            assert cpus.pin_this_thread("none") == set() and os.sched_getaffinity(0) == everything
    finally:
        cpus.unpin_this_thread()
