"""The bus between real OS processes over real Zenoh on loopback."""
import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path

import msgpack
import pytest

from shared.bus import Bus, BusConfig
from shared.messages import PoseMeasurement, ServiceStatus, header

HERE = Path(__file__).parent
REPO = HERE.parents[1]

GARBAGE = [
    b"",
    b"\xc1",  # never-used msgpack byte
    b"not msgpack at all",
    msgpack.packb([1, 2, 3]),
    msgpack.packb({"v": 99, "t": "pose"}),  # wrong schema version
    msgpack.packb({"v": 1, "t": "frame"}),  # wrong type
    msgpack.packb({"v": 1, "t": "pose", "detected": "yes"}),  # missing fields / wrong types
    PoseMeasurement(header(1), detected=True, tz=1.0).encode().replace(b"\xcb", b"\xca", 1),  # truncated float
    b"\x00" * 100_000,  # oversized for a pose
]


def _start_echo(endpoint: str, robot: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_ROBOT": robot,
           "FOLLOW_ZENOH_CONNECT": endpoint, "FOLLOW_ZENOH_LISTEN": "tcp/127.0.0.1:0"}
    return subprocess.Popen([sys.executable, str(HERE / "echo_service.py")], env=env,
                            stdin=subprocess.DEVNULL, stderr=subprocess.PIPE)


async def test_round_trip_and_garbage_between_processes(hub_endpoint):
    robot = "bustest"
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))
    child = _start_echo(hub_endpoint, robot)
    try:
        echoed: list[PoseMeasurement] = []
        statuses: list[ServiceStatus] = []
        bus.subscribe(bus.keys.root + "/test/out", PoseMeasurement, echoed.append)
        bus.subscribe(bus.keys.diag("echo"), ServiceStatus, statuses.append)
        pub = bus.publisher(bus.keys.root + "/test/in")
        # Wait until the echo service is up (its heartbeat arrives) before publishing.
        for _ in range(200):
            if statuses:
                break
            await asyncio.sleep(0.05)
        assert statuses, "the echo service never sent a heartbeat"
        alive = [r.ok.key_expr for r in bus.session.liveliness().get(bus.keys.alive("*")) if r.ok]
        assert [str(k) for k in alive] == [bus.keys.alive("echo")]

        sent = []
        for i in range(20):
            msg = PoseMeasurement(header(0), detected=True, tx=0.1 * i, tz=1.0 + i, inliers=i, matches=2 * i)
            sent.append(msg)
            pub.put(msg)
            for junk in GARBAGE if i == 10 else []:
                pub.put_raw(junk)
                await asyncio.sleep(0.01)  # zenoh drops, not queues, under congestion
            await asyncio.sleep(0.01)
        for _ in range(200):
            if len(echoed) == len(sent) and statuses[-1].rejected >= len(GARBAGE):
                break
            await asyncio.sleep(0.05)
        assert [m.tz for m in echoed] == [m.tz for m in sent]
        assert [m.header.seq for m in echoed] == [m.header.seq for m in sent]  # seq and stamps survive
        assert echoed[-1].header.capture_stamp == sent[-1].header.capture_stamp
        assert statuses[-1].rejected == len(GARBAGE)
        assert statuses[-1].counters["echoed"] == len(sent)
        assert child.poll() is None, "garbage crashed the subscriber"
    finally:
        bus.close()
        child.send_signal(signal.SIGTERM)
        _, err = child.communicate(timeout=20)
    assert child.returncode == 0, err.decode()[-2000:]
    assert b"rejected payload" in err  # refusals are logged


async def test_latest_value_wins(hub_endpoint):
    bus = Bus.open(BusConfig(robot="latest", connect=[], listen=[hub_endpoint]))
    try:
        slot = bus.latest(bus.keys.pose, PoseMeasurement)
        pub = bus.publisher(bus.keys.pose)
        await asyncio.sleep(0.2)
        for i in range(5):
            pub.put(PoseMeasurement(header(0), tz=1.0 + i))
        for _ in range(100):
            if slot.count == 5:
                break
            await asyncio.sleep(0.02)
        assert slot.take().tz == 5.0  # only the newest is kept
        assert slot.take() is None
        assert await slot.wait_new(timeout=0.1) is None
    finally:
        bus.close()
