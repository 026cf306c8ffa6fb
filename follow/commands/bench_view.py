"""`follow bench view`: what the live view costs the robot.

``--source bus`` (default): this process hosts a hub and publishes what a robot's bus
carries for the view (640x480 camera frames at ``--fps``, with each a pose with a quad, a
tracker state, odometry and a command); `follow view` runs as its own process with its
page open in headless chromium (so images are really encoded and served). Reported: the
view process's CPU (from /proc: user + system time over the window, in % of one core:
CPU time per wall time, which the machine's load does not inflate) and the image rate the
page got. This isolates the view's cost from the sim's, which on a loaded machine swings
by more than the view costs. ``--client http`` replaces the browser by :class:`PageClient`,
which makes the page's requests (the image long-poll, each new frame's JPEG, the state
twice a second) on persistent connections, as a browser does: on a loaded machine a
headless browser fetches fewer images than the view offers, and the cost at the full image
rate is what the target is about; ``--client none`` fetches nothing (the bus alone).

``--source sim``: `follow sim` twice, without and with ``--view`` (page open likewise):
the view's CPU during a real run, and the sim's perception fps and latency both ways.
The machine's load average is part of each result."""
from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import threading
import time
import urllib.parse
import urllib.request

from follow.commands.common import CliError, emit_json, stop_process
from shared.child_python import child_env, module_command

CLOCK_TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """user + system CPU seconds of a process (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except OSError:
        return []


def load_average() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--source", choices=("bus", "sim"), default="bus",
                        help="bus: the view alone on a published stream (default); sim: follow sim without and with --view")
    parser.add_argument("--duration", type=float, default=30.0, help="the measurement (bus) or each sim's walk (default 30 s)")
    parser.add_argument("--fps", type=float, default=10.0, help="camera frame rate (default 10, the view's image rate)")
    parser.add_argument("--image", choices=("detected", "latest"), default="latest",
                        help="the view's --image (default latest: images at the camera's rate, up to 10 Hz, "
                             "whatever perception keeps up with)")
    parser.add_argument("--client", choices=("browser", "http", "none"), default="browser",
                        help="what fetches the page: headless chromium (default), the page's requests made from this "
                             "process (PageClient: the full image rate whatever the load), or nothing (bus source: "
                             "what receiving the bus alone costs the view)")
    parser.add_argument("--screenshot", metavar="FILE.png", help="save the page as the measurement ends")
    parser.add_argument("--json", action="store_true")


def _sim(args, view: bool) -> dict:
    command = module_command("follow", "sim", "--duration", str(args.duration), "--fps", str(args.fps), "--json")
    if view:
        command += ["--view", "--view-port", "0", "--view-image", args.image]
    env = child_env({**os.environ, "FOLLOW_PROGRESS": "0"})
    sim = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: [lines.append(raw.decode(errors="replace")) for raw in iter(sim.stderr.readline, b"")],
                              daemon=True)
    reader.start()
    out: dict = {"load_start": load_average()}
    browser = None
    try:
        if view:
            out.update(_measure_view(sim, lines, args))
            browser = out.pop("_browser")
        stdout, _ = sim.communicate(timeout=args.duration + 600)
    finally:
        if browser is not None:
            browser.close()
        if sim.poll() is None:
            sim.kill()
            sim.wait()
    if sim.returncode not in (0, 1):
        raise CliError(f"follow sim exited {sim.returncode}: {''.join(lines)[-500:]}")
    summary = json.loads(stdout.decode().strip().splitlines()[-1])
    out["load_end"] = load_average()
    out["perception_fps"] = summary.get("perception_fps")
    out["latency_ms"] = summary.get("latency_ms")
    out["frames"] = summary.get("frames")
    out["frames_with_detection"] = summary.get("frames_with_detection")
    return out


def _measure_view(sim: subprocess.Popen, lines: list[str], args) -> dict:
    from follow.headless_browser import Browser

    deadline = time.monotonic() + 300
    url = None
    while url is None:
        match = next((re.search(r"view: (http://\S+)", line) for line in lines if "view: http" in line), None)
        if match:
            url = match.group(1)
        elif sim.poll() is not None or time.monotonic() > deadline:
            raise CliError("the sim's view did not start: " + "".join(lines)[-500:])
        else:
            time.sleep(0.2)
    view_pid = next((p for p in children(sim.pid) if "view" in open(f"/proc/{p}/cmdline").read()), None)
    if view_pid is None:
        raise CliError("cannot find the view's process")
    if args.client == "http":
        browser = client = PageClient(url)
    else:
        browser, client = Browser(), None
        browser.open(url)
    # the walk starts after the first detection; measure from the first tracker state on
    while not (_state_or_none(url) or {}).get("tracker"):
        if sim.poll() is not None:
            raise CliError("the sim ended before the tracker started")
        time.sleep(0.5)
    t0, c0, images0 = time.monotonic(), cpu_seconds(view_pid), client.images if client is not None else 0
    t1, c1, images1 = t0, c0, images0
    window = max(5.0, args.duration * 0.6)
    image_hz = []
    while time.monotonic() - t0 < window and sim.poll() is None:
        time.sleep(5.0)
        try:  # the window ends at the last sample the view answered (the sim stops its view as it ends)
            hz = _state(url).get("image_hz", 0.0)
            t1, c1, images1 = time.monotonic(), cpu_seconds(view_pid), client.images if client is not None else 0
        except (OSError, ValueError):
            break
        image_hz.append(hz)
    if t1 == t0:
        raise CliError("the sim's walk ended before the view was measured: a longer --duration")
    if args.screenshot and client is None:
        _screenshot(browser, args.screenshot, alive=lambda: sim.poll() is None)
    out = {"_browser": browser, "view_cpu_percent_of_one_core": round(100 * (c1 - c0) / (t1 - t0), 2),
           "view_window_s": round(t1 - t0, 1), "image_hz_served": image_hz}
    if client is not None:
        out.update(_client_figures(images1 - images0, client.errors, t1 - t0, c1 - c0))
    return out


def _client_figures(images: int, errors: int, wall_s: float, cpu_s: float) -> dict:
    """What the page client got over the window, and the view's CPU per image it got."""
    return {"client_images_hz": round(images / wall_s, 2), "client_errors": errors,
            "view_cpu_ms_per_image": round(1000 * cpu_s / images, 2) if images else None}


class PageClient:
    """The page's requests without a browser (follow/view_page.html's two loops): the image
    long poll ``image.jpg?after=SEQ`` (the next frame's JPEG, or 204 when none came),
    ``state.json`` every 0.5 s; each loop on its own persistent HTTP/1.1 connection. Counts
    what it got."""

    def __init__(self, url: str) -> None:
        parsed = urllib.parse.urlsplit(url)
        self.host, self.port = parsed.hostname, parsed.port
        self.images = 0
        self.image_bytes = 0
        self.states = 0
        self.errors = 0
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=loop, daemon=True) for loop in (self._image_loop, self._state_loop)]
        for thread in self._threads:
            thread.start()

    def _get(self, connection, path: str):
        connection.request("GET", path)
        response = connection.getresponse()
        body = response.read()
        if response.status not in (200, 204):
            raise OSError(f"{path}: HTTP {response.status}")
        return response, body

    def _image_loop(self) -> None:
        import http.client

        connection, shown = http.client.HTTPConnection(self.host, self.port, timeout=30), -1
        while not self._stop.is_set():
            try:
                response, body = self._get(connection, f"/image.jpg?after={shown}")
                if response.status == 200:
                    shown = json.loads(response.getheader("X-Frame"))["seq"]
                    self.image_bytes += len(body)
                    self.images += 1
            except (OSError, ValueError, TypeError):
                self.errors += 1
                connection.close()
                self._stop.wait(0.5)

    def _state_loop(self) -> None:
        import http.client

        connection = http.client.HTTPConnection(self.host, self.port, timeout=30)
        while not self._stop.wait(0.5):
            try:
                json.loads(self._get(connection, "/state.json")[1])
                self.states += 1
            except (OSError, ValueError):
                self.errors += 1
                connection.close()

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=35)


async def _bus_source(args) -> dict:
    """The view alone on a hub this process publishes to (see the module docstring)."""
    import asyncio

    import cv2
    import numpy as np

    from follow.headless_browser import Browser
    from follow.supervisor import free_port
    from shared.bus import Bus, BusConfig
    from shared.messages import Frame, Odometry, PoseMeasurement, TrackerState, VelocityCommand, header

    hub = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus.open(BusConfig(robot="bench", connect=[], listen=[hub]))
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur(rng.integers(0, 255, (480, 640, 3), dtype=np.uint8), (0, 0), 3)  # a textured scene
    frames_pub = bus.publisher(bus.keys.frame, shared_memory=True)
    pubs = {k: bus.publisher(getattr(bus.keys, k)) for k in ("pose", "state", "odom", "cmd_vel")}
    view = subprocess.Popen(module_command("follow", "view", "--connect", hub, "--robot", "bench", "--port", "0", "--image", "latest"),
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=child_env({**os.environ, "FOLLOW_PROGRESS": "0"}))
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(r.decode(errors="replace")) for r in iter(view.stderr.readline, b"")],
                     daemon=True).start()
    browser = client = None
    out: dict = {"load_start": load_average()}
    try:
        deadline = time.monotonic() + 120
        while not any("view: http" in line for line in lines):
            if view.poll() is not None or time.monotonic() > deadline:
                raise CliError("follow view did not start: " + "".join(lines)[-500:])
            await asyncio.sleep(0.1)
        url = re.search(r"view: (http://\S+)", "".join(lines)).group(1)
        if args.client == "http":
            client = PageClient(url)
        elif args.client == "browser":
            browser = Browser()
            browser.open(url)
        period = 1.0 / args.fps
        t_start = time.monotonic()
        c0 = t0 = None
        image_hz = []
        i = 0
        while True:
            now = time.monotonic()
            if t0 is None and now - t_start > 5.0:  # the page and the view are warm
                t0, c0 = now, cpu_seconds(view.pid)
                images0 = client.images if client is not None else 0
            if t0 is not None and now - t0 >= args.duration:
                break
            shift = (i * 7) % 640
            frames_pub.put(Frame.from_image(np.roll(base, shift, axis=1), header(i)))
            pubs["pose"].put(PoseMeasurement(header(i), detected=True, tz=1.5, centroid=[320.0, 240.0], frame_seq=i,
                                             corners=[250, 150, 390, 150, 390, 330, 250, 330], inliers=80, matches=120))
            pubs["state"].put(TrackerState(header(i), status="tracking", tx=0.1, tz=1.5, bearing_rad=-0.07))
            pubs["odom"].put(Odometry(header(i), x_m=0.05 * i))
            pubs["cmd_vel"].put(VelocityCommand(header(i), v_m_s=0.5, omega_rad_s=0.1))
            if t0 is not None and i % max(1, int(5 * args.fps)) == 0:
                image_hz.append((_state_or_none(url) or {}).get("image_hz", 0.0))
            i += 1
            await asyncio.sleep(max(0.0, t_start + i * period - time.monotonic()))
        t1, c1 = time.monotonic(), cpu_seconds(view.pid)
        if args.screenshot and browser is not None:
            _screenshot(browser, args.screenshot, alive=lambda: view.poll() is None)
        out.update({"view_cpu_percent_of_one_core": round(100 * (c1 - c0) / (t1 - t0), 2), "view_window_s": round(t1 - t0, 1),
                    "image_hz_served": image_hz, "frames_published": i, "client": args.client})
        if client is not None:
            out.update(_client_figures(client.images - images0, client.errors, t1 - t0, c1 - c0))
    finally:
        if client is not None:
            client.close()
        if browser is not None:
            browser.close()
        stop_process(view)
        bus.close()
    out["load_end"] = load_average()
    return out


def _screenshot(browser, path: str, alive) -> None:
    """Save the page, preferably while it shows a frame with a detection (up to 10 s; the
    page as it is otherwise: the picture says what the run was)."""
    import cv2

    from follow.headless_browser import BrowserError

    try:
        browser.wait_for("window.followView && followView.shownDetected", 10, "a detected frame", alive=alive)
    except BrowserError:
        pass
    cv2.imwrite(path, browser.screenshot())


def _state(url: str) -> dict:
    with urllib.request.urlopen(url + "state.json", timeout=30) as r:
        return json.load(r)


def _state_or_none(url: str):
    """The view's state, or None when it cannot be had now (the view starting, busy or gone)."""
    try:
        return _state(url)
    except (OSError, ValueError):
        return None


def run(args: argparse.Namespace) -> int:
    if not 5 <= args.duration <= 600:
        raise CliError("--duration must be between 5 and 600 s")
    if not 1 <= args.fps <= 30:
        raise CliError("--fps must be between 1 and 30")
    if args.source == "sim" and args.client == "none":
        raise CliError("--client none is for --source bus (the sim's view is measured with its page open)")
    result = {"source": args.source, "duration_s": args.duration, "fps": args.fps, "cpus": os.cpu_count()}
    if args.source == "bus":
        import asyncio

        result.update(asyncio.run(_bus_source(args)))
        if args.json:
            emit_json(result)
        else:
            print(f"view: {result['view_cpu_percent_of_one_core']:.1f} % of one core over {result['view_window_s']} s, "
                  f"images served {result['image_hz_served']} Hz, load {result['load_start']} -> {result['load_end']}")
            if args.client == "http":
                print(f"page client: {result['client_images_hz']} images/s, {result['view_cpu_ms_per_image']} ms of view CPU "
                      f"per image, {result['client_errors']} errors")
        return 0
    result["without_view"] = _sim(args, view=False)
    result["with_view"] = _sim(args, view=True)
    if args.json:
        emit_json(result)
    else:
        w, v = result["without_view"], result["with_view"]
        print(f"view: {v['view_cpu_percent_of_one_core']:.1f} % of one core over {v['view_window_s']} s, "
              f"images served {v['image_hz_served']} Hz")
        if args.client == "http":
            print(f"page client: {v['client_images_hz']} images/s, {v['view_cpu_ms_per_image']} ms of view CPU per image")
        for name, r in (("without --view", w), ("with --view", v)):
            lat = r["latency_ms"] or {}
            print(f"{name}: perception {r['perception_fps']} fps, latency p50 {lat.get('p50')} p95 {lat.get('p95')} ms, "
                  f"load {r['load_start']} -> {r['load_end']}")
    return 0
