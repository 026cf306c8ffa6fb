"""Capture sources: refusal of bad images, files and folders, the sim source's blur."""
import math

import cv2
import msgspec
import numpy as np
import pytest

from services.capture import render
from services.capture.sources import (CameraSource, ImagesSource, ReplaySource, SimSource, SourceError, VideoSource,
                                      check_image)
from services.capture.service import CaptureConfig
from shared.camera import sim_camera
from shared.geometry import project_plane_points
from shared.messages import Header, SimTruth


@pytest.mark.parametrize("image,reason", [
    (None, "empty"),
    ("a string", "not an image array"),
    (np.zeros((0, 640, 3), np.uint8), "empty"),
    (np.zeros((480, 640, 3), np.uint16), "pixel type"),
    (np.zeros((480, 640, 4), np.uint8), "shape"),
    (np.zeros((480, 640, 3, 2), np.uint8), "shape"),
    (np.zeros((240, 320, 3), np.uint8), "size 320x240"),
    (np.zeros((640, 480), np.uint8), "size 480x640"),
])
def test_bad_images_are_refused_with_a_reason(image, reason):
    assert reason in check_image(image, 640, 480)


@pytest.mark.parametrize("image", [np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640), np.uint8), np.zeros((480, 640, 1), np.uint8)])
def test_good_images_pass(image):
    assert check_image(image, 640, 480) is None


def test_images_folder_in_name_order_with_unreadable_files(tmp_path):
    cv2.imwrite(str(tmp_path / "b.png"), np.full((480, 640, 3), 7, np.uint8))
    cv2.imwrite(str(tmp_path / "a.png"), np.full((480, 640, 3), 3, np.uint8))
    (tmp_path / "c.jpg").write_bytes(b"not a jpeg")
    (tmp_path / "notes.txt").write_text("ignored")
    source = ImagesSource(str(tmp_path))
    got = [source.read() for _ in range(4)]
    assert [g.name for g in got[:3]] == ["a.png", "b.png", "c.jpg"] and got[3] is None
    assert got[0].image[0, 0, 0] == 3 and check_image(got[2].image, 640, 480).startswith("empty")
    looping = ImagesSource(str(tmp_path), loop=True)
    assert [looping.read().name for _ in range(4)][-1] == "a.png"


def test_video_file_frames_then_end(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    assert writer.isOpened()
    for i in range(5):
        writer.write(np.full((480, 640, 3), 40 * i, np.uint8))
    writer.release()
    source = VideoSource(str(path))
    frames = [source.read() for _ in range(6)]
    assert frames[5] is None and all(check_image(f.image, 640, 480) is None for f in frames[:5])
    assert [int(f.image.mean() / 40 + 0.5) for f in frames[:5]] == [0, 1, 2, 3, 4]
    source.close()


@pytest.mark.parametrize("make", [lambda p: VideoSource(str(p / "missing.mp4")), lambda p: ImagesSource(str(p / "nowhere")),
                                  lambda p: ImagesSource(str(p)), lambda p: VideoSource(str(p / "junk.mp4")),
                                  lambda p: CameraSource("/dev/no-such-camera", 640, 480, 20), lambda p: ReplaySource(str(p / "x.mcap")),
                                  lambda p: ReplaySource(str(p / "junk.mp4"))])
def test_unusable_sources_raise_one_clear_error(tmp_path, make):
    (tmp_path / "junk.mp4").write_bytes(b"\x00" * 100)
    with pytest.raises(SourceError) as info:
        make(tmp_path)
    assert "\n" not in str(info.value)


def record(path, items):
    from shared.recording import Recorder

    recorder = Recorder(path, robot="r")
    for key, payload, t_ns in items:
        recorder.write(key, payload, t_ns)
    recorder.close()


class FakeClock:
    """Stands in for the ``time`` module: time passes only when someone sleeps."""

    def __init__(self):
        self.now, self.sleeps = 1000.0, []

    def monotonic(self):
        return self.now

    def time(self):
        return self.now

    def sleep(self, seconds):
        self.sleeps.append(seconds)
        self.now += seconds


def test_replay_gives_the_recorded_frames_at_their_pace_with_their_ptu_angles(tmp_path, monkeypatch):
    from services.capture import sources
    from shared.messages import Frame, PoseMeasurement

    key = "follow/r/camera/frame"
    frames = [Frame.from_image(np.full((480, 640, 3), 10 * i, np.uint8), Header(i + 1, 100.0 + i, 100.0 + i), 0.1 * i, -0.05)
              for i in range(3)]
    base = 1_000_000_000_000
    record(tmp_path / "run.mcap", [(key, frames[0].encode(), base), ("follow/r/perception/pose", PoseMeasurement(Header(1, 1.0, 1.0)).encode(), base + 1),
                                   (key, b"\xc1 not a frame", base + 50_000_000), (key, frames[1].encode(), base + 100_000_000),
                                   (key, frames[2].encode(), base + 200_000_000)])
    clock = FakeClock()
    monkeypatch.setattr(sources, "time", clock)
    source = ReplaySource(str(tmp_path / "run.mcap"))
    got = [source.read() for _ in range(5)]
    assert got[4] is None and got[1].image is None  # the garbage payload: refused downstream
    good = [got[0], got[2], got[3]]
    assert [int(g.image[0, 0, 0]) for g in good] == [0, 10, 20]
    assert [g.pan_rad for g in good] == pytest.approx([0.0, 0.1, 0.2]) and good[0].tilt_rad == pytest.approx(-0.05)
    assert clock.sleeps == pytest.approx([0.05, 0.05, 0.1])  # the recorded pace
    record(tmp_path / "poses.mcap", [("follow/r/perception/pose", PoseMeasurement(Header(1, 1.0, 1.0)).encode(), base)])
    with pytest.raises(SourceError, match="no camera frames"):
        ReplaySource(str(tmp_path / "poses.mcap"))


@pytest.mark.parametrize("overrides", [dict(source="webcam"), dict(fps=0.0), dict(width=8), dict(source="video"), dict(noise_std=-1.0)])
def test_bad_capture_config_is_refused(overrides):
    with pytest.raises(ValueError):
        CaptureConfig(**overrides).validate()


def truth_at(t: float, person_x: float, person_y: float, heading: float = 0.0, pan: float = 0.0) -> SimTruth:
    return SimTruth(Header(1, 1.0, 1.0), t_s=t, person_x_m=person_x, person_y_m=person_y, person_heading_rad=heading, pan_rad=pan,
                    tilt_rad=math.atan2(0.1, 1.5))


def test_sim_source_agrees_with_the_truth_and_blurs_with_relative_motion():
    source = SimSource(sim_camera(), noise_std=0.0)
    still, blur = source.render(truth_at(1.0, 1.5, 0.0), truth_at(0.98, 1.5, 0.0))
    assert blur == (0.0, 0.0)
    # The torso centre lands where the truth projects it (the image is mostly the shirt there).
    _, R, t = source.view(truth_at(1.0, 1.5, 0.0))
    centre = project_plane_points(sim_camera(), R, t, np.zeros((1, 2)))[0]
    assert np.allclose(centre, [319.5, 239.5], atol=1.0)
    # The person stepping sideways at 1.5 m/s: smear = fx * (1.5 / 1.5 rad/s) * exposure, to the right
    # (moving to the robot's right is +x in the image).
    _, blur = source.render(truth_at(1.0, 1.5, -0.03), truth_at(0.98, 1.5, 0.0))
    assert blur[0] == pytest.approx(525.0 * 1.0 * render.DEFAULT_EXPOSURE_S, rel=0.05) and abs(blur[1]) < 0.5
    # The PTU tracking the same motion exactly: the target is sharp again.
    pan = math.atan2(-0.03, 1.5)
    _, blur = source.render(truth_at(1.0, 1.5, -0.03, pan=pan), truth_at(0.98, 1.5, 0.0))
    assert math.hypot(*blur) < 0.5


def test_camera_source_opens_a_url_and_its_frames_are_checked(tmp_path):
    """A 'camera' given as a URL OpenCV can open (a file here; RTSP/HTTP on a robot) that
    delivers another size than configured: every frame is refused by check_image."""
    path = tmp_path / "cam.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 240))
    for i in range(3):
        writer.write(np.full((240, 320, 3), 60, np.uint8))
    writer.release()
    source = CameraSource(str(path), 640, 480, 20, reopen_after=2)
    first = source.read()
    assert first.image.shape == (240, 320, 3) and "size 320x240" in check_image(first.image, 640, 480)
    for _ in range(2):
        source.read()
    assert source.read().image is None and source.read().image is None  # end of the "stream": failed reads
    assert source.reopens == 1  # after reopen_after failures in a row it reopened the device
    source.close()


def test_the_realistic_sim_source_draws_people_light_and_cloth():
    from shared.world import world_preset

    ideal = SimSource(sim_camera(), noise_std=0.0, world=world_preset("ideal"))
    realistic = SimSource(sim_camera(), noise_std=0.0, world=world_preset("realistic"))
    truth = truth_at(1.0, 1.5, 0.0)
    crowded = msgspec.structs.replace(truth, people=[[0.75, 0.0, 1.5]])  # someone right in front of the lens
    plain, _ = ideal.render(crowded)
    hidden, _ = realistic.render(crowded)
    centre = (slice(200, 280), slice(280, 360))
    assert np.abs(plain[centre].astype(int) - hidden[centre].astype(int)).mean() > 20  # the person covers the print
    brightness = [realistic.render(truth_at(t, 1.5, 0.0))[0].mean() for t in np.arange(1.0, 9.0, 0.5)]
    assert max(brightness) - min(brightness) > 10  # light changes and the exposure lags it
