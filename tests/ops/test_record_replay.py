"""Record and replay over real Zenoh between OS processes: counts, order and content survive."""
import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from shared import recording
from shared.bus import Bus, BusConfig
from shared.messages import Frame, Odometry, PoseMeasurement, TrackerState, VelocityCommand, decode_any, header

REPO = Path(__file__).resolve().parents[2]
ROBOT = "opsrec"
GARBAGE = b"\xc1 not a message"


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}


def _follow(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "follow", *args], env=_env(), cwd=REPO,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


async def _finish(proc: subprocess.Popen, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        await asyncio.sleep(0.05)
    if proc.poll() is None:
        proc.kill()
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err.decode()[-3000:]
    return json.loads(out.decode().strip().splitlines()[-1])


def _messages(n_rounds: int):
    """Several message types interleaved, in the order they are published, plus one malformed payload."""
    image = np.random.default_rng(1).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    out = []
    for i in range(n_rounds):
        h = header(0)
        out.append(("camera/frame", Frame.from_image(image, h, pan_rad=0.01 * i, source=f"f{i}")))
        out.append(("perception/pose", PoseMeasurement(header(0, h.capture_stamp), detected=True, tx=0.01 * i, tz=1.0 + i, inliers=i)))
        if i % 2 == 0:
            out.append(("tracker/state", TrackerState(header(0, h.capture_stamp), status="tracking", tx=0.1, tz=1.0 + i)))
        out.append(("controller/cmd_vel", VelocityCommand(header(0, h.capture_stamp), v_m_s=0.01 * i, omega_rad_s=-0.02 * i, law="hybrid")))
        if i % 3 == 0:
            out.append(("hardware/odom", Odometry(header(0), x_m=0.1 * i, theta_rad=0.01 * i)))
        if i == n_rounds // 2:
            out.append(("perception/pose", None))  # the malformed payload, recorded and replayed as is
    return out


async def test_record_then_replay_preserves_counts_order_and_content(tmp_path, hub_endpoint):
    path = tmp_path / "run.mcap"
    plan = _messages(12)
    bus = Bus.open(BusConfig(robot=ROBOT, connect=[], listen=[hub_endpoint]))
    try:
        pubs = {topic: bus.publisher(f"{bus.keys.root}/{topic}") for topic, _ in plan}
        recorder = _follow("record", str(path), "--connect", hub_endpoint, "--robot", ROBOT, "--count", str(len(plan)), "--json")
        for _ in range(400):  # until the recorder's subscription reaches every publisher
            if all(p._pub.matching_status.matching for p in pubs.values()):
                break
            await asyncio.sleep(0.05)
        assert all(p._pub.matching_status.matching for p in pubs.values()), "the recorder never subscribed"
        sent = []
        for topic, msg in plan:
            if msg is None:
                pubs[topic].put_raw(GARBAGE)
                sent.append((topic, GARBAGE))
            else:
                pubs[topic].put(msg)
                sent.append((topic, msg.encode()))
            await asyncio.sleep(0.004)  # a publisher's queue drops under congestion; pace like a robot
        summary = await _finish(recorder)
        assert summary["messages"] == len(plan)
        assert summary["undecodable"] == 1
        assert sum(summary["counts"].values()) == len(plan)

        # The file: one channel per key, msgpack, in arrival order, bytes intact.
        stored = list(recording.read(path))
        assert [(s.key, s.payload) for s in stored] == [(f"follow/{ROBOT}/{t}", p) for t, p in sent]
        assert all(b.log_time_ns > a.log_time_ns for a, b in zip(stored, stored[1:]))
        frame0 = next(s for s in stored if s.key.endswith("camera/frame"))
        assert frame0.publish_time_ns == round(decode_any(frame0.payload).header.stamp * 1e9)
        meta = recording.info(path)
        assert meta.messages == len(plan) and meta.robot == ROBOT
        assert meta.types[f"follow/{ROBOT}/camera/frame"] == "frame"

        # Replay back to back into a subscriber: same keys, same order, same content, fresh stamps.
        received: list[tuple[str, bytes]] = []
        bus.subscribe_raw(bus.keys.everything, lambda k, p: received.append((k, p)))
        for p in pubs.values():
            p.undeclare()
        replay_start = time.time()
        replay = _follow("replay", str(path), "--rate-unlimited", "--with-commands", "--connect", hub_endpoint, "--robot", ROBOT, "--json")
        result = await _finish(replay)
        for _ in range(100):
            if len(received) >= len(plan):
                break
            await asyncio.sleep(0.05)
        assert result["messages"] == len(plan)
        assert result["frames"] == sum(1 for t, _ in plan if t == "camera/frame")
        assert [k for k, _ in received] == [f"follow/{ROBOT}/{t}" for t, _ in sent]
        for (key, payload), (_, original), logged in zip(received, sent, stored):
            if original == GARBAGE:
                assert payload == GARBAGE
                continue
            got, want = decode_any(payload), decode_any(original)
            assert got.header.seq == want.header.seq
            # restamped to look live: moved by (publish time now - recorded log time), so each message
            # keeps the age it had when the recorder got it (on a loaded machine that can exceed the
            # replay process's start-up, so compare against the start minus that age)
            recorded_age_s = logged.log_time_ns / 1e9 - want.header.stamp
            assert got.header.stamp >= replay_start - recorded_age_s and replay_start > want.header.stamp
            assert got.header.stamp > want.header.stamp
            # the capture-to-stamp lag (what latency accounting measures) is kept
            assert got.header.stamp - got.header.capture_stamp == pytest.approx(want.header.stamp - want.header.capture_stamp, abs=1e-6)
            got.header = want.header
            assert got == want
    finally:
        bus.close()


def test_replay_never_drives_a_live_robot_unless_asked():
    from follow.commands.replay import skipped_topics

    assert skipped_topics([]) == {"controller/cmd_vel", "controller/ptu"}
    assert skipped_topics([], with_commands=True) == set()
    # with --only the replay runs on its own hub: commands reach only the launched services
    assert skipped_topics(["perception", "tracker"]) == {"perception/pose", "tracker/state", "diag/perception", "diag/tracker"}
    assert "controller/cmd_vel" in skipped_topics(["controller"])


def test_schedule_and_retarget():
    assert recording.schedule_s(3_000_000_000, 1_000_000_000, 1.0) == pytest.approx(2.0)
    assert recording.schedule_s(3_000_000_000, 1_000_000_000, 4.0) == pytest.approx(0.5)
    assert recording.schedule_s(3_000_000_000, 1_000_000_000, float("inf")) == 0.0
    assert recording.retarget("follow/a/camera/frame", "b") == "follow/b/camera/frame"
    assert recording.retarget("other/key", "b") == "other/key"


def test_unreadable_files_are_refused(tmp_path, follow_cli):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"this is not mcap")
    with pytest.raises(recording.RecordingError):
        recording.info(bad)
    with pytest.raises(recording.RecordingError):
        list(recording.read(tmp_path / "missing.mcap"))
    proc = follow_cli("replay", str(bad), "--json")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "bad.mcap" in proc.stderr


def test_a_killed_recorders_file_reads_up_to_the_cut(tmp_path):
    """No summary, no footer (SIGKILL): the complete chunks still read, in order."""
    path = tmp_path / "full.mcap"
    rec = recording.Recorder(path, "cut", compression="lz4")
    rng = np.random.default_rng(3)
    for i in range(3000):
        rec.write(f"follow/cut/k{i % 3}", bytes(rng.integers(0, 255, 700, dtype=np.uint8)) + i.to_bytes(4, "big"))
    rec.close()
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    samples = list(recording.read(cut))
    assert 0 < len(samples) < 3000
    assert [int.from_bytes(s.payload[-4:], "big") for s in samples] == list(range(len(samples)))
    meta = recording.info(cut)
    assert meta.messages == len(samples) and meta.robot == "cut"
