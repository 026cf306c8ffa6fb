"""shared/allocator.py: a worker thread's freed frame-sized temporaries stay resident in its
malloc arena until release_free_memory gives them back, or never get there with large blocks
mapped (the mechanism behind the services' memory steps; docs/reliability.md, "Memory")."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np

from shared.allocator import can_release, map_large_blocks, release_free_memory

MB = 1 << 20


def anonymous_mb() -> float:
    """This process's resident anonymous memory (RssAnon), MB."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("RssAnon:"):
                return int(line.split()[1]) / 1024.0
    raise AssertionError("no RssAnon in /proc/self/status")


def transient_peak(kept: list) -> None:
    """What a compute thread does on a frame: a large temporary, then 40 frame-sized ones with
    small blocks between them that outlive them (so the freed ones cannot merge into the
    arena's top and be trimmed on free), all written, then freed."""
    large = np.ones(8 * MB, np.uint8)  # freeing a large block raises glibc's mmap threshold
    del large
    temporaries = []
    for _ in range(40):
        temporaries.append(np.ones(MB, np.uint8))
        kept.append(np.ones(4096, np.uint8))
    temporaries.clear()


def test_the_c_library_can_release_on_linux():
    assert sys.platform != "linux" or can_release()  # glibc (CI, the robot): must work there


def _measure_in_this_process(mapped: bool = False) -> dict:
    """The worker thread's transient peak, measured: resident after the free (``held``), whether
    the release ran, resident after it (``after``); with ``mapped`` large blocks mapped first."""
    if mapped:
        assert map_large_blocks()
    kept: list = []
    before = anonymous_mb()
    worker = threading.Thread(target=transient_peak, args=(kept,))
    worker.start()
    worker.join()
    held = anonymous_mb() - before
    released = release_free_memory()
    return {"held": held, "released": released, "after": anonymous_mb() - before, "kept": len(kept)}


def measure_in_fresh_interpreter(mapped: bool = False) -> dict:
    """:func:`_measure_in_this_process` in a fresh interpreter: in a process that has run hundreds
    of tests the worker thread may get an arena that others' freed memory already fills, and the
    40 MB then land elsewhere (the full suite saw only 16.7 MB held once); and a mapping threshold
    holds for the whole process from then on."""
    code = f"import json, test_allocator as t; print(json.dumps(t._measure_in_this_process({mapped})))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                         cwd=Path(__file__).parent, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_freed_temporaries_stay_resident_until_released():
    m = measure_in_fresh_interpreter()
    # Precondition, so that the test shows something: the freed 40 MB are still resident.
    assert m["held"] > 30.0, f"only {m['held']:.1f} MB held after the free: the allocator behaved otherwise"
    assert m["released"]
    assert m["after"] < 5.0, f"{m['after']:.1f} MB still resident after release_free_memory ({m['held']:.1f} before)"
    assert m["kept"] == 40  # the small blocks outlived the release


def test_with_large_blocks_mapped_freed_temporaries_go_at_once():
    m = measure_in_fresh_interpreter(mapped=True)
    assert m["held"] < 5.0, f"{m['held']:.1f} MB of freed 1 MB temporaries still resident with large blocks mapped"
    assert m["kept"] == 40
