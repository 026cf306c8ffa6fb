"""`follow view`: the live view of a robot's (or sim's) bus in a browser: the camera with
the detected quad, centroid and tracker state; a top-down plot of robot and person
(estimate, and the truth in the sim) with paths and the other people; range, bearing, v
and omega over time; the follower's search state (``controller/state``) when sent.

Shell around :mod:`follow.view_scene` (what is shown) and follow/view_page.html (how):
the bus in the asyncio loop, a small HTTP server (stdlib ``http.server``, persistent
connections) in its own threads serving the page, ``state.json`` and ``image.jpg?after=SEQ``
(a long poll answered with the next frame's JPEG, its seq, size and detection in the
``X-Frame`` header: one request per image; encoded here, on demand, at most
``--image-hz``, at most the canvas' width; the camera runs at 20-30 Hz). ``image.json`` and
``frame.jpg?seq=N`` give the same in two requests. The page is self-contained (no CDN,
2D canvas): it works offline and in a GPU-less headless browser. docs/operations.md says
why not a WebGL viewer (Rerun) or the Foxglove app, which need a GPU path or the internet
here; ``--foxglove-port`` also serves the same data on Foxglove's WebSocket protocol for
a Foxglove app that the operator has.

Access: 127.0.0.1 by default. ``--host`` elsewhere needs ``--tls-cert``/``--tls-key``
(HTTPS); the view only ever reads the bus (it declares no publisher), and a remote
station can instead run ``follow view`` itself over the TLS bus with read-only access
control (docs/operations.md, remote monitoring).
"""
from __future__ import annotations

import argparse
import asyncio
import logging
import ssl
import sys
import threading
import time
from collections import OrderedDict
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Optional

import cv2
import msgspec

from follow.commands.common import CliError, is_loopback
from follow.config_schema import add_bus_arguments, stop_event, tool_bus_config
from follow.foxglove_schemas import jpeg
from follow.view_scene import ViewScene
from shared.config import ConfigError

log = logging.getLogger("follow.view")

PAGE = Path(__file__).resolve().parent.parent / "view_page.html"
#: The topics the view subscribes to (not the heartbeats, not the PTU commands).
VIEW_TOPICS = ("frame", "pose", "state", "cmd_vel", "odom", "truth", "follower", "sonar")
#: Frames kept so the image shown is the one the latest detection was computed on.
FRAMES_KEPT = 12
#: The width of the page's camera canvas (view_page.html): frames wider are encoded at it.
DISPLAY_WIDTH = 640
#: No message for this long: the page says so.
STALE_S = 2.0
#: The page's JSON: msgspec's encoder (the state with a minute of paths and series: 0.7 ms
#: where json.dumps took 5 ms); non-finite numbers become null, as JSON has none.
JSON = msgspec.json.Encoder()


class LiveView:
    """The view's server-side state, shared by the bus (asyncio loop) and the HTTP threads."""

    def __init__(self, robot: str, image_hz: float = 10.0, jpeg_quality: int = 75, image: str = "detected") -> None:
        self.robot = robot
        self.image_mode = image
        self.scene = ViewScene()
        self.lock = threading.Lock()
        self.new_frame = threading.Condition(self.lock)  # the image long-poll waits on it
        self.frames: OrderedDict[int, object] = OrderedDict()  # seq -> Frame
        self.jpegs: OrderedDict[int, bytes] = OrderedDict()
        self.image_period_s = 1.0 / image_hz
        self.jpeg_quality = jpeg_quality
        self.rejected = 0
        self.last_message = 0.0
        self.served_images: list[float] = []
        self._image_seq: Optional[int] = None
        self._image_frame = None
        self._image_at = 0.0

    # -- bus side (the asyncio loop) ----------------------------------------------------------
    def on_message(self, msg) -> None:
        with self.lock:
            self.last_message = time.monotonic()
            self.scene.on_message(msg)
            if msg.TYPE == "frame":
                self.frames[msg.header.seq] = msg
                while len(self.frames) > FRAMES_KEPT:
                    self.frames.popitem(last=False)
                self.new_frame.notify_all()

    def on_rejected(self) -> None:
        with self.lock:
            self.rejected += 1

    # -- HTTP side -------------------------------------------------------------------------------
    def _pick_image(self, now: float) -> Optional[int]:
        """The frame to show, a new one at most every ``image_period_s``: with ``image_mode``
        ``detected``, the one the latest detection was made on when it is still kept (the
        quad sits on the pixels it came from; images come at perception's rate), else the
        newest; with ``latest`` always the newest (the overlay only on its own frame)."""
        if self._image_seq is not None and now - self._image_at < self.image_period_s:
            return self._image_seq
        if not self.frames:
            return None
        pose = self.scene.pose
        newest = next(reversed(self.frames))
        seq = pose.frame_seq if self.image_mode == "detected" and pose is not None and pose.frame_seq in self.frames else newest
        if seq != self._image_seq:
            self._image_seq, self._image_at = seq, now
            self._image_frame = self.frames[seq]  # kept until the next pick, however slow the page is
        return self._image_seq

    def image(self, after: Optional[int] = None, wait_s: float = 1.0) -> Optional[dict]:
        """The frame to show and, when it has one, its detection (the page's image loop).
        With ``after``, waits up to ``wait_s`` for a frame other than that one (a long poll:
        the page asks once per image, not in a busy loop)."""
        deadline = time.monotonic() + wait_s
        with self.lock:
            shown = self._image_locked(time.monotonic())
            while after is not None and (shown is None or shown["seq"] == after):
                now = time.monotonic()
                left = deadline - now
                if left <= 0:
                    break
                self.new_frame.wait(self._poll_wait(now, left))
                shown = self._image_locked(time.monotonic())
            return shown

    def _poll_wait(self, now: float, left: float) -> float:
        """How long the long poll waits before it looks again: for a new frame until its
        deadline (``left`` seconds), but while the rate cap holds the shown image, only until
        the cap's period ends: a frame that came inside the period is shown then, not dropped
        for the frame after it (at a camera rate near the cap, that halved the image rate)."""
        cap_ends_in = self._image_at + self.image_period_s - now
        return min(left, cap_ends_in) if cap_ends_in > 0 else left

    def _image_locked(self, now: float) -> Optional[dict]:
        seq = self._pick_image(now)
        if seq is None:
            return None
        pose = self.scene.pose
        detection = None
        if pose is not None and pose.frame_seq == seq:
            detection = {"detected": pose.detected, "corners": list(pose.corners),
                         "centroid": list(pose.centroid) if pose.detected else None}
        frame = self._image_frame  # the frame picked: its size is the detection's pixels' (the JPEG may be smaller)
        return {"seq": seq, "detection": detection, "width": frame.width, "height": frame.height}

    def next_image(self, after: Optional[int], wait_s: float = 1.0) -> Optional[tuple[dict, bytes]]:
        """(what :meth:`image` says, its JPEG) of the next frame to show after ``after``, or
        None when none came within ``wait_s``: the page's one request per image."""
        shown = self.image(after, wait_s)
        if shown is None or shown["seq"] == after:
            return None
        data = self.jpeg(shown["seq"])
        return None if data is None else (shown, data)

    def state(self) -> dict:
        """Everything the page draws besides the image (the page's slower state loop)."""
        now = time.monotonic()
        with self.lock:
            snap = self.scene.snapshot()
            snap["image"] = self._image_locked(now)
            snap["rejected"] = self.rejected
            snap["robot_name"] = self.robot
            snap["stale"] = self.last_message == 0.0 or now - self.last_message > STALE_S
            recent = [t for t in self.served_images if now - t < 5.0]
            self.served_images = recent
            snap["image_hz"] = len(recent) / 5.0
        return snap

    def jpeg(self, seq: int) -> Optional[bytes]:
        with self.lock:
            data = self.jpegs.get(seq)
            frame = None
            if data is None:
                frame = self._image_frame if seq == self._image_seq else self.frames.get(seq)
        if data is None and frame is not None:
            data = jpeg(display_size(frame.image()), self.jpeg_quality)  # outside the lock: the bus keeps flowing
            with self.lock:
                self.jpegs[seq] = data
                while len(self.jpegs) > 4:
                    self.jpegs.popitem(last=False)
        if data is not None:
            with self.lock:
                self.served_images.append(time.monotonic())
        return data


def display_size(image):
    """``image`` no wider than the page's camera canvas (``DISPLAY_WIDTH``): a larger frame is
    encoded at the size it is shown (a 1280x720 JPEG cost 6.4 ms here, resized to 640x360 2.3 ms)."""
    height, width = image.shape[:2]
    if width <= DISPLAY_WIDTH:
        return image
    return cv2.resize(image, (DISPLAY_WIDTH, max(1, round(height * DISPLAY_WIDTH / width))), interpolation=cv2.INTER_AREA)


def make_handler(view: LiveView, page: bytes):
    class Handler(BaseHTTPRequestHandler):
        server_version = "follow-view"
        #: persistent connections: the page's two loops each reuse theirs (one handler thread
        #: each) instead of a connection and a thread per request, 20-30 a second at 10 images/s
        protocol_version = "HTTP/1.1"
        timeout = 60  # s: a connection the page left is closed (it asks at least twice a second)

        def log_message(self, fmt: str, *args) -> None:  # requests are not worth a log line each
            log.debug("%s " + fmt, self.address_string(), *args)

        def _send(self, status: int, body: bytes, ctype: str, headers: Optional[dict] = None) -> None:
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            for name, value in (headers or {}).items():
                self.send_header(name, value)
            self.end_headers()
            self.wfile.write(body)

        def _no_content(self) -> None:
            self.send_response(204)
            self.send_header("Cache-Control", "no-store")
            self.end_headers()

        def do_GET(self) -> None:  # noqa: N802 - the stdlib's name
            path, _, query = self.path.partition("?")
            if path in ("/", "/index.html"):
                self._send(200, page, "text/html; charset=utf-8")
            elif path == "/image.jpg":  # the page's image loop: a long poll answered with the JPEG itself
                got = view.next_image(_int_param(query, "after"))
                if got is None:
                    self._no_content()
                else:
                    self._send(200, got[1], "image/jpeg", {"X-Frame": JSON.encode(got[0]).decode()})
            elif path == "/image.json":
                after = _int_param(query, "after")
                self._send(200, JSON.encode(view.image(after)), "application/json")
            elif path == "/state.json":
                self._send(200, JSON.encode(view.state()), "application/json")
            elif path == "/frame.jpg":
                seq = _int_param(query, "seq")
                if seq is None:
                    self._send(400, b"seq must be an integer\n", "text/plain")
                    return
                data = view.jpeg(seq)
                if data is None:
                    self._send(404, b"frame no longer kept\n", "text/plain")
                else:
                    self._send(200, data, "image/jpeg")
            else:
                self._send(404, b"not found\n", "text/plain")

        def do_POST(self) -> None:  # noqa: N802 - read-only: nothing is ever accepted
            self._send(405, b"the view is read-only\n", "text/plain")

        do_PUT = do_DELETE = do_POST

    return Handler


def _int_param(query: str, name: str) -> Optional[int]:
    """An integer query parameter, None when absent or not an integer."""
    value = dict(p.partition("=")[::2] for p in query.split("&") if p).get(name, "")
    try:
        return int(value)
    except ValueError:
        return None


def serve(view: LiveView, host: str, port: int, tls: Optional[ssl.SSLContext]) -> ThreadingHTTPServer:
    """Start the HTTP server in a daemon thread; returns it (``server_address`` has the port)."""
    page = PAGE.read_bytes()
    server = ThreadingHTTPServer((host, port), make_handler(view, page))
    server.daemon_threads = True
    if tls is not None:
        server.socket = tls.wrap_socket(server.socket, server_side=True)
    threading.Thread(target=server.serve_forever, name="view-http", daemon=True).start()
    return server


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1; "
                        "anything else needs --tls-cert and --tls-key)")
    parser.add_argument("--port", type=int, default=8765, help="HTTP port (default 8765; 0: a free one)")
    parser.add_argument("--image-hz", type=float, default=10.0, help="camera images per second at most (default 10)")
    parser.add_argument("--image", choices=("detected", "latest"), default="detected",
                        help="show the frame of the latest detection (default: the quad on its own pixels, at "
                             "perception's rate) or the latest frame (at --image-hz; the quad only on its own frame)")
    parser.add_argument("--tls-cert", type=Path, help="PEM certificate: serve HTTPS")
    parser.add_argument("--tls-key", type=Path, help="PEM private key of --tls-cert")
    parser.add_argument("--foxglove-port", type=int, help="also serve Foxglove's WebSocket protocol on this port "
                        "(same host and TLS), for a Foxglove app")
    parser.add_argument("--duration", type=float, help="stop after S seconds")
    add_bus_arguments(parser)


def _tls(args) -> Optional[ssl.SSLContext]:
    if (args.tls_cert is None) != (args.tls_key is None):
        raise CliError("--tls-cert and --tls-key go together")
    if args.tls_cert is None:
        if not is_loopback(args.host):
            raise CliError(f"--host {args.host}: serving beyond this machine needs --tls-cert and --tls-key "
                           "(or run follow view on the station over the TLS bus: docs/operations.md)")
        return None
    for path in (args.tls_cert, args.tls_key):
        if not path.is_file():
            raise CliError(f"TLS file not found: {path}")
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    try:
        context.load_cert_chain(str(args.tls_cert), str(args.tls_key))
    except (ssl.SSLError, OSError) as error:
        raise CliError(f"TLS: cannot load {args.tls_cert} / {args.tls_key}: {error}") from None
    return context


def _start_foxglove(args, tls_files) -> tuple:
    import foxglove

    from follow.foxglove_export import FoxgloveLogger

    context = foxglove.Context()
    kw = {}
    if tls_files is not None:
        kw = {"tls_cert": tls_files[0].read_bytes(), "tls_key": tls_files[1].read_bytes()}
    try:
        server = foxglove.start_server(name="follow", host=args.host, port=args.foxglove_port, context=context, **kw)
    except Exception as error:  # the SDK raises its own error types for a port in use
        raise CliError(f"--foxglove-port {args.foxglove_port}: cannot serve: {error}") from None
    return server, FoxgloveLogger(context, image_period_s=1.0 / args.image_hz)


async def _main(args: argparse.Namespace, tls: Optional[ssl.SSLContext]) -> int:
    from shared.bus import Bus
    from shared.messages import Frame, MessageError, decode_any  # noqa: F401 - Frame: typed frame subscription

    cfg = tool_bus_config(args)
    view = LiveView(cfg.robot, image_hz=args.image_hz, image=args.image)
    try:
        server = serve(view, args.host, args.port, tls)
    except OSError as error:
        raise CliError(f"cannot serve on {args.host}:{args.port}: {error.strerror}") from None
    fox_server, fox = (None, None)
    if args.foxglove_port is not None:
        fox_server, fox = _start_foxglove(args, None if tls is None else (args.tls_cert, args.tls_key))
    bus = Bus.open(cfg)
    stop = stop_event(args.duration)
    try:
        def on_frame(frame) -> None:
            view.on_message(frame)
            if fox is not None:
                fox.on_message("camera/frame", frame, time.time_ns())

        bus.subscribe(bus.keys.frame, Frame, on_frame)

        def on_sample(key: str, payload: bytes) -> None:
            try:
                msg = decode_any(payload)
            except MessageError:
                view.on_rejected()
                return
            view.on_message(msg)
            if fox is not None:
                fox.on_message(key[len(bus.keys.root) + 1:], msg, time.time_ns())

        for name in VIEW_TOPICS[1:]:
            bus.subscribe_raw(bus.keys.topic(name), on_sample)
        scheme = "https" if tls is not None else "http"
        host, port = server.server_address[:2]
        print(f"view: {scheme}://{host}:{port}/  (robot {cfg.robot}, bus {','.join(cfg.connect) or 'listen ' + ','.join(cfg.listen)})",
              file=sys.stderr, flush=True)
        if fox_server is not None:
            print(f"view: Foxglove WebSocket {'wss' if tls else 'ws'}://{host}:{fox_server.port}", file=sys.stderr, flush=True)
        await stop.wait()
    finally:
        server.shutdown()
        server.server_close()
        if fox_server is not None:
            fox_server.stop()
        bus.close()
    return 0


def run(args: argparse.Namespace) -> int:
    if not 0 <= args.port < 65536:
        raise CliError("--port must be in [0, 65535]")
    if not 0.5 <= args.image_hz <= 30:
        raise CliError("--image-hz must be between 0.5 and 30")
    if args.duration is not None and not args.duration > 0:
        raise CliError("--duration must be positive")
    tls = _tls(args)
    cv2.setNumThreads(1)  # one JPEG at a time, on a core the robot's services share
    try:
        return asyncio.run(_main(args, tls))
    except ConfigError as error:
        raise CliError(str(error)) from None
