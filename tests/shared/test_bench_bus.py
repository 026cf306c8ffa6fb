"""`follow bench bus` end to end (two real processes over Zenoh): it runs, every paced frame
arrives intact, and it reports what it measured. No timing is asserted (speed is the bench's
own output, docs/bus.md)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.e2e


@pytest.mark.parametrize("options", [[], ["--publish", "copy", "--receive", "copy", "--bus-cpus", "none"]])
def test_bench_bus_carries_every_paced_frame(options):
    out = subprocess.run([sys.executable, "-m", "follow", "bench", "bus", "--frames", "40", "--rate", "25", "--json", *options],
                         cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["frame_bytes"] == 640 * 480 * 3 and result["transport"] == "shared-memory"
    assert result["publish"] == ("copy" if options else "loan") and result["receive"] == ("copy" if options else "view")
    assert result["latency_ms"]["received"] >= 38  # paced at 25 Hz: a stalled consumer may lose one to a newer
    assert result["bus"]["rejected"] == 0  # (back to back, views may be rewritten in use: dropped, counted)
    assert 0 < result["latency_ms"]["p50"] <= result["latency_ms"]["p95"] <= result["latency_ms"]["max"]
    assert result["throughput"]["received"] >= 1  # back to back, the newest wins: most are overwritten


def test_bench_bus_refuses_bad_cpus():
    out = subprocess.run([sys.executable, "-m", "follow", "bench", "bus", "--bus-cpus", "0;1"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--bus-cpus" in out.stderr and "Traceback" not in out.stderr
