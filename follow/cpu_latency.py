"""Hold a PM QoS CPU wake-up latency request (Linux ``/dev/cpu_dma_latency``).

Why: an idle CPU in a deep idle state (a halted vCPU, a C6 core) takes hundreds of
microseconds to wake, and every message on the bus wakes at least two threads (Zenoh's
receiving thread, then the asyncio loop). On this project's 2-vCPU VM that wake-up is most
of the bus latency: Zenoh alone needs 0.66-0.68 ms to carry 200 bytes to another process's
asyncio loop, 0.28-0.42 ms with a request of 0 us held (docs/bus.md). The kernel honours
the smallest value any process has written to ``/dev/cpu_dma_latency`` for as long as that
process keeps the file open (Documentation/power/pm_qos_interface.rst): the cpuidle
governor then only picks idle states whose exit latency is within it (0: poll, never halt).
This is what tuned's ``latency-performance`` profile does (``force_latency``).

The price is power: idle CPUs poll instead of sleeping. On the robot, whose motors draw far
more than a busy core, ``deploy/systemd/follow-cpu-latency.service`` holds 0 us while
``follow.target`` runs (mask that unit to save power). Writing the file needs root (it is
mode 0600).

Nothing here is specific to OpenCV or Zenoh; no library offers it, so it is these few lines.
Run ``python -m follow.cpu_latency US`` to hold a request until SIGTERM or SIGINT.
"""
from __future__ import annotations

import contextlib
import os
import signal
import struct
import sys
from typing import Iterator

DEVICE = "/dev/cpu_dma_latency"
MAX_US = 2_000_000_000  # a signed 32-bit value


class CpuLatencyError(RuntimeError):
    """The request could not be made (no such device, not permitted, bad value)."""


def open_request(microseconds: int, device: str = DEVICE) -> int:
    """Write the request and return the open descriptor: the request lasts until it is closed."""
    if isinstance(microseconds, bool) or not isinstance(microseconds, int) or not 0 <= microseconds <= MAX_US:
        raise CpuLatencyError(f"CPU latency must be a whole number of microseconds in 0..{MAX_US}, got {microseconds!r}")
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        raise CpuLatencyError(f"{device} does not exist: this kernel has no PM QoS CPU latency interface") from None
    except PermissionError:
        raise CpuLatencyError(f"{device} is writable by root only: run as root, or use "
                              "deploy/systemd/follow-cpu-latency.service") from None
    try:
        os.write(fd, struct.pack("=i", microseconds))
    except OSError as error:
        os.close(fd)
        raise CpuLatencyError(f"{device} refused {microseconds} us: {error.strerror}") from None
    return fd


@contextlib.contextmanager
def hold(microseconds: int | None, device: str = DEVICE) -> Iterator[int | None]:
    """Hold a request of ``microseconds`` for the ``with`` block (None: do nothing)."""
    if microseconds is None:
        yield None
        return
    fd = open_request(microseconds, device)
    try:
        yield microseconds
    finally:
        os.close(fd)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or not argv[0].isdigit():
        print("usage: python -m follow.cpu_latency MICROSECONDS (holds the request until SIGTERM/SIGINT)",
              file=sys.stderr)
        return 2
    try:
        fd = open_request(int(argv[0]))
    except CpuLatencyError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"holding a CPU wake-up latency request of {argv[0]} us", file=sys.stderr, flush=True)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: None)
    signal.pause()  # any handled signal ends the wait
    os.close(fd)
    return 0


if __name__ == "__main__":
    sys.exit(main())
