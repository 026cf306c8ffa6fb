"""Issue 18.5: `follow record` and `follow monitor` on the wrong robot name or with no hub say
so, naming the keys, the endpoint and the robots that are there (real Zenoh, real processes)."""
import asyncio
import json
import os
import re
import subprocess
import sys
from pathlib import Path

from follow.bus_presence import nothing_seen
from follow.supervisor import free_port
from shared.bus import Bus, BusConfig
from shared.messages import ServiceStatus, header

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}


async def run_tool(*args: str) -> subprocess.CompletedProcess:
    argv = [sys.executable, "-m", "follow", *args]
    proc = await asyncio.create_subprocess_exec(*argv, env=ENV, cwd=REPO, stdin=subprocess.DEVNULL,
                                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 60)
    return subprocess.CompletedProcess(argv, proc.returncode, out.decode(), err.decode())


async def test_wrong_robot_name_lists_the_robots_seen(hub_endpoint, tmp_path):
    hub = Bus.open(BusConfig(robot="realbot", connect=[], listen=[hub_endpoint]))
    hub.liveliness_token(hub.keys.alive("tracker"))
    beats = hub.publisher(hub.keys.diag("tracker"))
    other = Bus.open(BusConfig(robot="otherbot", connect=[hub_endpoint], listen=["tcp/127.0.0.1:0"]))
    other.liveliness_token(other.keys.alive("capture"))

    async def heartbeat():
        while True:
            beats.put(ServiceStatus(header(0), service="tracker", pid=os.getpid()))
            await asyncio.sleep(0.2)

    beating = asyncio.create_task(heartbeat())
    try:
        record, monitor = await asyncio.gather(  # side by side on the same hub
            run_tool("record", str(tmp_path / "x.mcap"), "--robot", "wrongbot", "--connect", hub_endpoint, "--duration", "2", "--json"),
            run_tool("monitor", "--robot", "wrongbot", "--connect", hub_endpoint, "--duration", "2", "--json"))
    finally:
        beating.cancel()
        other.close()
        hub.close()
    expected = f"nothing seen on follow/wrongbot/** at {hub_endpoint}; robots seen there: otherbot, realbot (--robot NAME)"
    assert record.returncode == 0, record.stderr
    assert json.loads(record.stdout.strip().splitlines()[-1])["nothing_seen"] == expected
    assert f"follow record: {expected}" in record.stderr
    assert monitor.returncode == 0, monitor.stderr
    final = json.loads(monitor.stdout.strip().splitlines()[-1])
    assert final["final"] and final["nothing_seen"] == expected
    assert f"follow monitor: {expected}" in monitor.stderr


async def test_no_hub_says_no_peer_answers(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nobody listens there
    record = await run_tool("record", str(tmp_path / "x.mcap"), "--robot", "r", "--connect", endpoint, "--duration", "1",
                            "--keys", "camera/frame")
    assert record.returncode == 0, record.stderr
    assert "recorded 0 messages" in record.stdout
    assert (f"follow record: nothing seen on follow/r/camera/frame at {endpoint}: no Zenoh peer answers there "
            "(is `follow run` or `follow sim` running? --connect ENDPOINT)") in record.stderr
    monitor = await run_tool("monitor", "--robot", "r", "--connect", endpoint, "--duration", "1.5")
    assert monitor.returncode == 0, monitor.stderr
    assert f"nothing seen on follow/r/** at {endpoint}: no Zenoh peer answers there" in monitor.stdout  # in the table
    # it ran its 1.5 s (its span starts before its deadline is set; a loaded machine ends it later)
    monitored = re.search(r"monitored (\d+\.\d) s: no messages", monitor.stdout)
    assert monitored and float(monitored.group(1)) >= 1.5, monitor.stdout


async def test_the_right_robot_gets_no_hint(hub_endpoint, tmp_path):
    hub = Bus.open(BusConfig(robot="rightbot", connect=[], listen=[hub_endpoint]))
    hub.liveliness_token(hub.keys.alive("tracker"))
    try:
        monitor = await run_tool("monitor", "--robot", "rightbot", "--connect", hub_endpoint, "--duration", "1.5", "--json")
    finally:
        hub.close()
    final = json.loads(monitor.stdout.strip().splitlines()[-1])
    assert final["services"] == {"tracker": True} and final["nothing_seen"] is None
    assert "nothing seen" not in monitor.stderr


def test_hint_wording():
    assert nothing_seen("a", ["tcp/h:1"], ["a"], peers=1) == "nothing seen on follow/a/** at tcp/h:1; no robot seen there either (a hub without services?)"
    assert nothing_seen("a", [], [], peers=0).startswith("nothing seen on follow/a/** at the configured Zenoh endpoints: no Zenoh peer")
    assert nothing_seen("a", ["e"], ["b", "a"], peers=1, keys=["follow/a/x"]) == "nothing seen on follow/a/x at e; robots seen there: b (--robot NAME)"


async def test_calibrate_and_enrol_from_the_bus_say_what_was_there_instead(hub_endpoint, tmp_path):
    hub = Bus.open(BusConfig(robot="realbot", connect=[], listen=[hub_endpoint]))
    hub.liveliness_token(hub.keys.alive("capture"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"  # nobody listens there
    try:
        calibrate, enrol = await asyncio.gather(  # side by side: calibrate at the hub, enrol where nobody is
            run_tool("calibrate", "--from-bus", "--robot", "wrongbot", "--connect", hub_endpoint, "--timeout", "2",
                     "--out", str(tmp_path / "camera.json")),
            run_tool("enrol", "--from-bus", "--robot", "r", "--connect", endpoint, "--width-m", "0.3", "--timeout", "2",
                     "--out", str(tmp_path / "t.png")))
    finally:
        hub.close()
    assert calibrate.returncode == 2
    assert calibrate.stderr.strip() == ("follow calibrate: error: no camera frames in 2 s: nothing seen on follow/wrongbot/camera/frame "
                                        f"at {hub_endpoint}; robots seen there: realbot (--robot NAME)")
    assert enrol.returncode == 2
    assert enrol.stderr.strip().startswith(f"follow enrol: error: no camera frames in 2 s: nothing seen on follow/r/camera/frame at {endpoint}: "
                                           "no Zenoh peer answers there")
