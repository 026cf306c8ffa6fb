"""`follow bench codec`: it measures every message type it names, through the messages' own
encode/decode, and refuses bad arguments. No timing is asserted (speed is the bench's own
output, docs/bus.md)."""
import json
import subprocess
import sys
from pathlib import Path

from follow.commands import bench_codec
from shared import messages as m

REPO = Path(__file__).resolve().parents[2]


def test_the_sample_messages_are_one_valid_message_of_every_type():
    msgs = bench_codec.sample_messages()
    assert sorted(msgs) == sorted(cls.TYPE for cls in m.ALL_MESSAGES)
    for name, msg in msgs.items():
        assert type(msg).decode(msg.encode()) == msg, name


def test_bench_codec_reports_each_message_it_was_asked_for():
    out = subprocess.run([sys.executable, "-m", "follow", "bench", "codec", "--samples", "10", "--only", "pose", "state",
                          "--json"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert sorted(result["us"]) == ["pose", "state"] and result["samples"] == 10
    for name, row in result["us"].items():
        assert row["bytes"] == len(bench_codec.sample_messages()[name].encode())
        for what in ("decode", "encode"):
            assert 0 < row[what]["hot_p50"] and 0 < row[what]["cold_p50"] <= row[what]["cold_p95"]


def test_bench_codec_refuses_an_unknown_message_type():
    out = subprocess.run([sys.executable, "-m", "follow", "bench", "codec", "--only", "nope"], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "unknown message type(s) nope" in out.stderr
