"""services/perception/camera.py: a frame undistorted box by box holds, in every box asked for,
exactly the whole frame's undistorted pixels, and the pipeline on such frames gives exactly the
results it gives on frames undistorted whole."""
import cv2
import numpy as np
import pytest

from services.perception.camera import Undistorter
from tests.perception.test_pipeline import make


@pytest.fixture(scope="module")
def raw():
    rng = np.random.default_rng(7)
    return cv2.GaussianBlur(rng.integers(0, 256, (480, 640), dtype=np.uint8), (5, 5), 1.0)


def _whole(camera, raw):
    cam = camera.for_size(raw.shape[1], raw.shape[0])
    map1, map2 = cv2.initUndistortRectifyMap(cam.K, cam.dist, None, cam.K, (raw.shape[1], raw.shape[0]), cv2.CV_16SC2)
    return cv2.remap(raw, map1, map2, cv2.INTER_LINEAR)


def test_boxes_hold_the_whole_frames_pixels_and_none_is_remapped_twice(camera, raw):
    assert np.any(camera.dist)  # the sim's lens: there is something to undo
    whole = _whole(camera, raw)
    frame, _ = Undistorter(camera).frame(raw)
    assert not frame.complete and not frame.image.any()
    frame.ensure((100, 50, 300, 200))
    assert np.array_equal(frame.image[50:200, 100:300], whole[50:200, 100:300])
    assert not frame.image[:50].any() and not frame.image[200:].any() and frame.remapped_px == 200 * 150
    frame.ensure((250, 150, 400, 260))  # overlaps: the bounding box of both is done, strip by strip
    assert np.array_equal(frame.image[50:260, 100:400], whole[50:260, 100:400])
    assert frame.remapped_px == 300 * 210 and not frame.image[260:].any()
    frame.ensure((120, 60, 200, 100))  # inside what is done: nothing remapped
    assert frame.remapped_px == 300 * 210
    frame.ensure((-50, -50, 10_000, 10_000))  # clipped to the frame
    assert np.array_equal(frame.image, whole) and frame.remapped_px == 640 * 480
    assert np.array_equal(Undistorter(camera)(raw)[0], whole)  # whole at once, as before


def test_a_warp_reads_only_pixels_made_for_it_also_past_the_frames_edge(camera, raw):
    whole = _whole(camera, raw)
    size = (120, 90)
    for M in (np.array([[1.1, 0.05, 300.0], [-0.03, 0.95, 200.0], [1e-4, 0.0, 1.0]]),  # inside
              np.array([[1.0, 0.0, 580.0], [0.0, 1.0, -40.0], [0.0, 0.0, 1.0]]),  # over the right and top edges
              np.array([[1.0, 0.0, 700.0], [0.0, 1.0, 500.0], [0.0, 0.0, 1.0]])):  # wholly outside: the corner pixel replicated
        frame, _ = Undistorter(camera).frame(raw)
        frame.ensure_warp(M, size)
        assert frame.remapped_px < 640 * 480
        warp = lambda image: cv2.warpPerspective(image, M, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,  # noqa: E731
                                                 borderMode=cv2.BORDER_REPLICATE)
        assert np.array_equal(warp(frame.image), warp(whole))
    frame, _ = Undistorter(camera).frame(raw)
    frame.ensure_warp(np.array([[1.0, 0, 0], [0, 1.0, 0], [-0.02, 0, 1.0]]), size)  # corners beyond the horizon: all of it
    assert frame.remapped_px == 640 * 480


def test_the_pipeline_on_frames_undistorted_box_by_box_is_exactly_the_whole_frames(enrolment, camera, render):
    """Tracking, the template alignment, the reseeding and the searches after a loss, frame by
    frame: the same detections, homographies and poses to the last bit."""
    lazy, whole = make(enrolment, camera, matcher="klt"), make(enrolment, camera, matcher="klt")
    undistort_whole = whole.undistort.frame

    def frame_undistorted_whole(image):
        frame, cam = undistort_whole(image)
        frame.ensure_all()
        return frame, cam

    whole.undistort.frame = frame_undistorted_whole
    frames = [render(yaw_deg=5 + 3 * k, tz=1.7 + 0.05 * k, tx=0.02 * k)[0] for k in range(8)]
    frames += [np.full((480, 640, 3), 90, np.uint8), render(yaw_deg=-20, tz=2.5, tx=-0.4)[0]] * 2
    frames += [render(yaw_deg=-20 + 2 * k, tz=2.5, tx=-0.4 + 0.01 * k)[0] for k in range(6)]
    sources = []
    for image in frames:
        a, b = lazy.process(image), whole.process(image)
        assert (a.detected, a.source, a.reason) == (b.detected, b.source, b.reason)
        if a.detected:
            assert np.array_equal(a.H, b.H) and np.array_equal(a.pose.t, b.pose.t) and np.array_equal(a.pose.R, b.pose.R)
        sources.append(a.source)
        assert lazy._frame.remapped_px <= whole._frame.remapped_px == 640 * 480
    assert "klt" in sources and "full" in sources and any(s in ("window", "coarse", "tile", "centre") for s in sources)
    assert sum(a == "klt" for a in sources) >= 8
    assert lazy._frame.remapped_px < 0.6 * 640 * 480  # tracking: a part of the frame
