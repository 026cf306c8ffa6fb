"""docs/operations.md's plain Zenoh subscriber, run as written (its own process) against a
hub that publishes tracker states: it receives one and decodes it."""
import asyncio
import re
import subprocess
import sys
import time
from pathlib import Path

from follow.supervisor import free_port
from shared.bus import Bus, BusConfig
from shared.messages import TrackerState, header

REPO = Path(__file__).resolve().parents[2]


def _snippet() -> str:
    text = (REPO / "docs" / "operations.md").read_text()
    part = text.split("### The bus from a plain Zenoh subscriber", 1)[1]
    return re.search(r"```python\n(.*?)```", part, re.S).group(1)


async def test_the_documented_subscriber_decodes_a_tracker_state(tmp_path):
    script = tmp_path / "sub.py"
    script.write_text(_snippet())
    hub = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus.open(BusConfig(robot="doc", connect=[], listen=[hub]))
    proc = subprocess.Popen([sys.executable, str(script), hub, "doc"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    try:
        pub = bus.publisher(bus.keys.state)
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            pub.put(TrackerState(header(1), status="tracking", tx=0.3, tz=1.6))
            await asyncio.sleep(0.1)
    finally:
        if proc.poll() is None:
            proc.kill()
        bus.close()
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err.decode()[-2000:]
    assert "follow/doc/tracker/state: TrackerState tracking, range 1.63 m" in out.decode()
