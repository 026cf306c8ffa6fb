"""`follow view` as its own process on a hub this test publishes to: the page's state over
HTTPS (a self-signed certificate) and not over plain HTTP, nothing accepted but GET, and
the Foxglove WebSocket server advertising the Foxglove channels."""
import asyncio
import json
import re
import ssl
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np

from follow.supervisor import free_port
from shared.bus import Bus, BusConfig
from shared.messages import Frame, Odometry, PoseMeasurement, TrackerState, header

REPO = Path(__file__).resolve().parents[2]


def _cert(tmp_path: Path) -> tuple[Path, Path]:
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1",
                    "-keyout", str(key), "-out", str(cert)], check=True, capture_output=True)
    return cert, key


def _view(hub: str, *extra: str) -> tuple[subprocess.Popen, str, list[str]]:
    proc = subprocess.Popen([sys.executable, "-m", "follow", "view", "--connect", hub, "--robot", "srv", "--port", "0",
                             *extra], cwd=REPO, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin", "FOLLOW_PROGRESS": "0"})
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(r.decode()) for r in iter(proc.stderr.readline, b"")], daemon=True).start()
    deadline = time.monotonic() + 60
    while not any("view: http" in line for line in lines):
        assert proc.poll() is None and time.monotonic() < deadline, "".join(lines)
        time.sleep(0.1)
    url = re.search(r"view: (https?://\S+)", "".join(lines)).group(1)
    return proc, url, lines


async def _publish(bus: Bus, until, seconds: float = 60.0) -> None:
    frames, states, odom, poses = (bus.publisher(k) for k in (bus.keys.frame, bus.keys.state, bus.keys.odom, bus.keys.pose))
    image = np.full((48, 64, 3), 90, np.uint8)
    deadline = time.monotonic() + seconds
    i = 0
    while not until() and time.monotonic() < deadline:
        frames.put(Frame.from_image(image, header(i)))
        poses.put(PoseMeasurement(header(i), detected=True, tz=1.5, centroid=[32.0, 24.0], frame_seq=i,
                                  corners=[10, 10, 50, 10, 50, 40, 10, 40]))
        states.put(TrackerState(header(i), status="tracking", tx=0.2, tz=1.5))
        odom.put(Odometry(header(i), x_m=0.01 * i))
        i += 1
        await asyncio.sleep(0.05)


async def test_view_over_https_only_and_read_only(tmp_path):
    cert, key = _cert(tmp_path)
    hub = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus.open(BusConfig(robot="srv", connect=[], listen=[hub]))
    proc, url, lines = _view(hub, "--host", "127.0.0.1", "--tls-cert", str(cert), "--tls-key", str(key))
    context = ssl.create_default_context(cafile=str(cert))
    got: dict = {}

    def fetch() -> bool:
        try:
            with urllib.request.urlopen(url + "state.json", context=context, timeout=10) as r:
                got.update(json.load(r))
        except OSError:
            return False
        return bool(got.get("tracker")) and bool(got.get("image"))

    try:
        assert url.startswith("https://127.0.0.1:")
        await _publish(bus, fetch)
        assert got["tracker"]["status"] == "tracking" and got["robot_name"] == "srv"
        with urllib.request.urlopen(f"{url}frame.jpg?seq={got['image']['seq']}", context=context, timeout=10) as r:
            assert r.headers["Content-Type"] == "image/jpeg" and r.read(2) == b"\xff\xd8"
        plain = url.replace("https://", "http://")
        try:
            urllib.request.urlopen(plain + "state.json", timeout=10)
            raise AssertionError("plain HTTP answered")
        except (urllib.error.URLError, ConnectionError, OSError):
            pass
        request = urllib.request.Request(url + "state.json", data=b"{}", method="POST")
        try:
            urllib.request.urlopen(request, context=context, timeout=10)
            raise AssertionError("a POST was accepted")
        except urllib.error.HTTPError as error:
            assert error.code == 405
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        bus.close()


async def test_foxglove_websocket_advertises_the_foxglove_channels():
    import websocket

    hub = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    bus = Bus.open(BusConfig(robot="srv", connect=[], listen=[hub]))
    proc, url, lines = _view(hub, "--foxglove-port", str(port))
    advertised: dict = {}
    try:
        ws = websocket.create_connection(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], timeout=30)
        stop = threading.Event()

        def read() -> None:
            while not stop.is_set():
                try:
                    data = ws.recv()
                except Exception:
                    return
                if isinstance(data, str):
                    op = json.loads(data)
                    if op.get("op") == "advertise":
                        advertised.update({c["topic"]: c["schemaName"] for c in op["channels"]})

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        wanted = {"/camera/image": "foxglove.CompressedImage", "/camera/annotations": "foxglove.ImageAnnotations",
                  "/tf": "foxglove.FrameTransforms", "/scene": "foxglove.SceneUpdate", "/tracker/state": "TrackerState"}
        await _publish(bus, lambda: all(advertised.get(t) == n for t, n in wanted.items()))
        stop.set()
        ws.close()
        for topic, name in wanted.items():
            assert advertised.get(topic) == name, (topic, advertised)
    finally:
        proc.terminate()
        proc.wait(timeout=20)
        bus.close()
