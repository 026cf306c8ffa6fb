"""The bus between real OS processes over real Zenoh on loopback."""
import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path

import msgpack
import msgspec
import numpy as np
import pytest

from shared.bus import Bus, BusConfig
from shared.frame_ref import FRAME_REF_MAGIC, FrameRef
from shared.messages import Frame, PoseMeasurement, ServiceStatus, header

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
        # ... and its subscription has reached us: its heartbeat can come before it subscribes,
        # and a pose put before the route exists reaches no one (the first one was lost once)
        for _ in range(200):
            if pub.matching:
                break
            await asyncio.sleep(0.05)
        assert pub.matching, "the echo service's subscription never reached the publisher"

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


def _start_frames(endpoint: str, robot: str, **env) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_ROBOT": robot,
           "FOLLOW_ZENOH_CONNECT": endpoint, "FOLLOW_ZENOH_LISTEN": "tcp/127.0.0.1:0", **env}
    return subprocess.Popen([sys.executable, str(HERE / "frame_service.py")], env=env,
                            stdin=subprocess.DEVNULL, stderr=subprocess.PIPE)


def _expected_image(seed: int) -> np.ndarray:  # frame_service.image_for
    return np.random.default_rng(seed).integers(0, 255, (120, 160, 3), dtype=np.uint8)


async def _until(condition, timeout_s: float = 15.0) -> bool:
    for _ in range(int(timeout_s / 0.05)):
        if condition():
            return True
        await asyncio.sleep(0.05)
    return condition()


def _stop(child: subprocess.Popen) -> bytes:
    child.send_signal(signal.SIGTERM)
    _, err = child.communicate(timeout=20)
    assert child.returncode == 0, err.decode()[-2000:]
    return err


async def test_frames_cross_processes_through_the_ring(hub_endpoint):
    """capture -> perception as the services do it: the key carries a small FrameRef, the
    pixels come out of the publisher's shared-memory ring into a latest-value-wins slot;
    raw subscribers (recorders) still get whole frames; forged refs are refused."""
    robot = "ringtest"
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))
    child = _start_frames(hub_endpoint, robot)
    wire: list[bytes] = []
    listening = [True]  # until the forging starts (our own puts arrive here too)
    try:
        slot = bus.latest(bus.keys.frame, Frame)
        in_place = bus.latest(bus.keys.frame, Frame, copy=False)  # as perception reads them
        raw: list[bytes] = []
        bus.subscribe_raw(bus.keys.everything, lambda key, payload: raw.append(payload) if key == bus.keys.frame else None)
        # What travels on the key itself, seen by a plain Zenoh subscriber.
        plain = bus.session.declare_subscriber(
            bus.keys.frame, lambda sample: wire.append(sample.payload.to_bytes()) if listening[0] else None)
        assert await _until(lambda: slot.count >= 5 and len(raw) >= 5), "no frames arrived"
        frame = slot.take()
        assert np.array_equal(frame.image(), _expected_image(int(frame.source)))
        assert frame.header.seq == int(frame.source)  # the publisher numbered it
        ref = FrameRef.decode(wire[-1])
        assert len(wire[-1]) < 1024 and Path("/dev/shm", ref.ring).exists()
        whole = Frame.decode(raw[-1])
        assert np.array_equal(whole.image(), _expected_image(int(whole.source)))
        assert await _until(lambda: in_place.count >= 5)
        viewed, taken_at = in_place.take(), in_place.count
        pixels = viewed.image().copy()  # as perception reads it: copy first, then check it was intact
        assert viewed.intact() and not viewed.image().flags.writeable
        assert np.array_equal(pixels, _expected_image(int(viewed.source)))
        assert await _until(lambda: in_place.count >= taken_at + 10), "the ring did not wrap"
        assert not viewed.intact()  # its slot was rewritten: what was read from it is discarded
        assert {int(Frame.decode(p).source) % 2 for p in raw[-4:]} == {0, 1}  # loaned and copied frames

        forger = bus.publisher(bus.keys.frame)
        await _until(lambda: slot.count >= 20)  # the ring (8 slots) has wrapped
        listening[0] = False
        ref = FrameRef.decode(wire[-1])  # the newest: forged refs differ from it in one field
        forged = [
            msgspec.structs.replace(ref, slot=63).encode(),  # no such slot
            msgspec.structs.replace(ref, width=ref.width // 2).encode(),  # not the size written there
            ref.encode()[:4] + b"\x09" + ref.encode()[5:],  # an unknown schema version
        ]
        overwritten_before = bus.frames_overwritten
        forger.put_raw(msgspec.structs.replace(ref, generation=2).encode())  # long overwritten
        forger.put_raw(msgspec.structs.replace(ref, ring="follow-frames-1-" + "0" * 32).encode())  # no such ring here
        for junk in forged + GARBAGE:
            forger.put_raw(junk)
            await asyncio.sleep(0.01)
        assert await _until(lambda: bus.rejected >= 3 + len(GARBAGE))
        assert bus.frames_overwritten > overwritten_before
        assert bus.frame_refs_unreadable >= 1
        count = slot.count
        assert await _until(lambda: slot.count > count + 3), "frames stopped after the forged refs"
        frame = slot.take()
        assert np.array_equal(frame.image(), _expected_image(int(frame.source)))
        assert child.poll() is None
        plain.undeclare()
    finally:
        bus.close()
        _stop(child)
    assert not Path("/dev/shm", ref.ring).exists(), "the ring outlived its publisher"


async def test_a_subscriber_that_cannot_read_the_ring_gets_whole_frames(hub_endpoint, tmp_path):
    """A peer on another host cannot open the ring: it asks for whole frames and gets them.
    (The publisher's ring lives in a directory this process does not look in.)"""
    robot = "ringremote"
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))
    child = _start_frames(hub_endpoint, robot, FOLLOW_FRAME_RING_DIR=str(tmp_path))
    try:
        frames: list[Frame] = []
        bus.subscribe(bus.keys.frame, Frame, frames.append)
        assert await _until(lambda: len(frames) >= 5), "no whole frames arrived"
        assert bus.frame_refs_unreadable >= 1 and bus.rejected == 0
        assert [p.name for p in tmp_path.iterdir()][0].startswith("follow-frames-")
        for frame in frames[-3:]:
            assert np.array_equal(frame.image(), _expected_image(int(frame.source)))
        assert len({f.header.seq for f in frames}) == len(frames)  # each frame once
    finally:
        bus.close()
        _stop(child)
    assert not list(tmp_path.iterdir())



async def test_frames_no_descriptor_can_carry_go_whole_and_foreign_loans_are_copied(hub_endpoint):
    """A frame whose source is too long for a FrameRef goes whole (not lost, not a crash); a
    loan put on another publisher is copied like any frame; numpy floats are fine angles."""
    robot = "ringedge"
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub_endpoint]))
    try:
        frames, wire = [], []
        bus.subscribe(bus.keys.frame, Frame, frames.append)
        plain = bus.session.declare_subscriber(bus.keys.frame, lambda sample: wire.append(sample.payload.to_bytes()))
        ours, other = bus.publisher(bus.keys.frame, shared_memory=True), bus.publisher(bus.keys.frame, shared_memory=True)
        await asyncio.sleep(0.3)
        image = _expected_image(7)
        ours.put(Frame.from_image(image, header(0), source="s" * 40, copy=False))
        loan = ours.loan_frame(image.shape[1], image.shape[0])
        loan.image[:] = image
        other.put(loan.frame(header(0), pan_rad=np.float64(0.25), source="foreign"))
        assert await _until(lambda: len(frames) >= 2), "frames were lost"
        assert [f.source for f in frames] == ["s" * 40, "foreign"]
        assert all(np.array_equal(f.image(), image) for f in frames) and frames[1].pan_rad == 0.25
        assert not wire[0].startswith(FRAME_REF_MAGIC) and wire[1].startswith(FRAME_REF_MAGIC)  # whole, then a ref
        assert bus.rejected == 0
        plain.undeclare()
    finally:
        bus.close()
