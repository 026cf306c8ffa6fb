"""Which CPUs a process's threads run on: the bus threads pinned to one CPU, compute free.

Why: a message between two processes is handed from thread to thread four times (the
publisher's asyncio loop, Zenoh's send thread, Zenoh's receive thread in the subscriber,
the subscriber's loop), and a hand-off to an idle vCPU waits for the host to wake it; with
every process's bus threads on one CPU, that CPU is awake already. Heavy work must not be
confined with them: compute thread pools (capture's renderer, perception's worker and
OpenCV's threads started from it) call :func:`unpin_this_thread`, and processes are started
under :func:`every_cpu`, because a child inherits the mask of the thread that starts it.
What pinning gains on the bus and costs the pipeline, measured: docs/bus.md ("The Zenoh
floor and the pinning of the bus threads").

``[bus] cpus`` (:func:`parse_cpu_spec`): ``"auto"`` (the default) is the first allowed CPU
when there are two or more, ``"none"`` no pinning, and ``"0,2"`` those CPUs. Linux only;
elsewhere nothing is pinned. Linux affinity is per thread: :func:`pin_this_thread` pins the
calling thread, and the threads it starts afterwards inherit the pin.
"""
from __future__ import annotations

import contextlib
import logging
import os

log = logging.getLogger("follow.cpus")

_ANY_CPU = range(1024)  # the kernel keeps the CPUs of this mask the process may use


def supported() -> bool:
    return hasattr(os, "sched_setaffinity") and hasattr(os, "sched_getaffinity")


def allowed_cpus() -> set[int]:
    """Every CPU this process may run on (its cgroup's), also when it inherited a pinned mask;
    empty where affinity is not supported or cannot be read."""
    if not supported():
        return set()
    current = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, _ANY_CPU)
        return os.sched_getaffinity(0)
    except OSError:
        return current
    finally:
        os.sched_setaffinity(0, current)


def parse_cpu_spec(spec: str, available: set[int]) -> set[int]:
    """The CPUs a ``[bus] cpus`` value names: ``"auto"`` the lowest of ``available`` when there
    are two or more (one CPU has nothing to gain), ``""``/``"none"`` none (no pinning),
    ``"0"``/``"0,2"`` those. ValueError for anything else or CPUs not in ``available``."""
    text = str(spec).strip().lower()
    if text == "auto":
        return {min(available)} if len(available) >= 2 else set()
    if text in ("", "none"):
        return set()
    try:
        cpus = {int(part) for part in text.split(",") if part.strip()}
    except ValueError:
        raise ValueError(f"{spec!r} is not auto, none or a comma-separated list of CPU numbers") from None
    if not cpus or not cpus <= available:
        raise ValueError(f"CPUs {sorted(cpus - available)} are not available (this process may use {sorted(available)})")
    return cpus


def pin_this_thread(spec: str) -> set[int]:
    """Run the calling thread, and the threads it starts from now on, on the CPUs ``spec``
    names (:func:`parse_cpu_spec`); returns them. Naming none (``"none"``, or ``"auto"`` with a
    single CPU) gives the thread every allowed CPU, also when it inherited a pin. A bad
    ``spec`` is refused with a warning, and then too the thread gets every CPU."""
    if not supported():
        return set()
    available = allowed_cpus()
    try:
        cpus = parse_cpu_spec(spec, available)
    except ValueError as error:
        log.warning("[bus] cpus refused: %s; bus threads not pinned", error)
        cpus = set()
    try:
        os.sched_setaffinity(0, cpus or available)
    except OSError as error:  # a cpuset changed under us: run where we may
        log.warning("bus threads not pinned: %s", error)
        return set()
    return cpus


def unpin_this_thread() -> None:
    """Let the calling thread run on every CPU the process may use (the initializer of compute
    thread pools, whose threads would otherwise inherit the bus threads' pin)."""
    if supported():
        try:
            os.sched_setaffinity(0, _ANY_CPU)
        except OSError as error:
            log.warning("thread not unpinned: %s", error)


@contextlib.contextmanager
def every_cpu():
    """While inside, the calling thread may use every allowed CPU, so that a process started
    here does not inherit the bus threads' pin; the pin is restored afterwards."""
    if not supported():
        yield
        return
    current = os.sched_getaffinity(0)
    unpin_this_thread()
    try:
        yield
    finally:
        try:
            os.sched_setaffinity(0, current)
        except OSError:
            pass
