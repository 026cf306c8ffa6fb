"""follow/commands/view.py: LiveView's image rate cap, the page's JSON, persistent HTTP
connections; and the bench's PageClient (follow/commands/bench_view.py) against it."""
import http.client
import json
import math
import threading
import time

import numpy as np

from follow.commands.bench_view import PageClient
from follow.commands.view import JSON, LiveView, serve
from shared.messages import Frame, TrackerState, header

IMAGE = np.full((48, 64, 3), 90, np.uint8)


def _frame(seq: int) -> Frame:
    return Frame.from_image(IMAGE, header(seq))


def test_a_frame_inside_the_cap_period_is_shown_when_the_period_ends():
    view = LiveView("t", image_hz=2.0, image="latest")  # a 0.5 s period
    view.on_message(_frame(1))
    assert view._image_locked(100.0)["seq"] == 1  # shown at t = 100 s
    view.on_message(_frame(2))  # inside the period: held back ...
    assert view._image_locked(100.1)["seq"] == 1
    assert math.isclose(view._poll_wait(100.1, left=5.0), 0.4)  # ... until the period ends, not the deadline
    assert view._image_locked(100.5)["seq"] == 2  # then shown, with no third frame
    assert view._poll_wait(101.1, left=0.9) == 0.9  # past its period: wait for a new frame until the deadline
    shown = view.image(after=1, wait_s=5.0)
    assert shown is not None and shown["seq"] == 2


def test_the_long_poll_returns_the_shown_frame_when_nothing_new_comes():
    view = LiveView("t", image_hz=10.0, image="latest")
    view.on_message(_frame(7))
    assert view.image(after=7, wait_s=0.2)["seq"] == 7


def test_the_state_is_json_with_non_finite_numbers_as_null():
    view = LiveView("t")
    view.on_message(TrackerState(header(1), status="tracking", tx=0.1, tz=1.5))
    state = view.state()
    state["tracker"]["since_measurement_s"] = math.inf  # a value JSON has no number for
    decoded = json.loads(JSON.encode(state))
    assert decoded["tracker"]["status"] == "tracking" and decoded["tracker"]["since_measurement_s"] is None
    assert decoded["series"]["range_m"] and decoded["robot_name"] == "t"


def _serving(view: LiveView):
    server = serve(view, "127.0.0.1", 0, None)
    return server, server.server_address[1]


def test_one_connection_serves_many_requests():
    view = LiveView("t", image="latest")
    view.on_message(_frame(3))
    server, port = _serving(view)
    try:
        connection = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        for path in ("/image.jpg?after=-1", "/image.json", "/frame.jpg?seq=3", "/state.json"):
            connection.request("GET", path)
            response = connection.getresponse()
            body = response.read()
            assert response.status == 200 and response.version == 11 and not response.will_close, path
            if path.startswith("/image.jpg"):  # one request: the JPEG, and what it is in a header
                assert body[:2] == b"\xff\xd8" and json.loads(response.getheader("X-Frame"))["seq"] == 3
        assert body.startswith(b"{") and connection.sock is not None  # the same socket throughout
        connection.request("GET", "/image.jpg?after=3")  # nothing newer within the long poll: no content
        response = connection.getresponse()
        assert response.status == 204 and response.read() == b""
        connection.request("GET", "/frame.jpg?seq=99")
        response = connection.getresponse()
        assert response.status == 404 and response.read() == b"frame no longer kept\n"
        connection.close()
    finally:
        server.shutdown()
        server.server_close()


def test_the_page_client_gets_each_new_image_and_the_state():
    view = LiveView("t", image_hz=30.0, image="latest")
    server, port = _serving(view)
    stop = threading.Event()

    def camera() -> None:
        seq = 0
        while not stop.wait(0.02):
            seq += 1
            view.on_message(_frame(seq))

    threading.Thread(target=camera, daemon=True).start()
    client = PageClient(f"http://127.0.0.1:{port}/")
    try:
        deadline = time.monotonic() + 60
        while (client.images < 5 or client.states < 2) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert client.images >= 5 and client.states >= 2 and client.errors == 0
        assert client.image_bytes > 0
    finally:
        client.close()
        stop.set()
        server.shutdown()
        server.server_close()


def test_a_frame_wider_than_the_canvas_is_encoded_at_the_canvas_width():
    import cv2

    from follow.commands.view import DISPLAY_WIDTH

    view = LiveView("t", image="latest")
    view.on_message(Frame.from_image(np.full((720, 1280, 3), 120, np.uint8), header(5)))
    shown = view.image()
    assert (shown["width"], shown["height"]) == (1280, 720)  # the detection's pixels are the frame's
    decoded = cv2.imdecode(np.frombuffer(view.jpeg(5), np.uint8), cv2.IMREAD_COLOR)
    assert decoded.shape == (DISPLAY_WIDTH * 720 // 1280, DISPLAY_WIDTH, 3)
    view.on_message(_frame(6))  # 64x48: kept as it is
    assert cv2.imdecode(np.frombuffer(view.jpeg(6), np.uint8), cv2.IMREAD_COLOR).shape == IMAGE.shape
