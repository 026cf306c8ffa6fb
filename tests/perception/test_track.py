"""`follow track` as a user runs it: a real clip with ground truth, a rendered clip with known
poses as an image folder, a video file and an MCAP recording; bad sources refused."""
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from experiments.planar_tracking import alignment_error, load_sequence, median_error, precision, template_of
from shared.camera import sim_camera

REPO = Path(__file__).resolve().parents[2]
POT = REPO.parent / "shared" / "data" / "pot-V25_2"
CLIP_FRAMES = 10


def json_lines(stdout):
    return [json.loads(line) for line in stdout.strip().splitlines() if line.startswith("{")]


def clip_pose(k):
    """The known pose of rendered frame k: walking away and across, turning from -20 to +20 deg."""
    s = k / (CLIP_FRAMES - 1)
    return dict(yaw_deg=-20 + 40 * s, tz=1.6 + 0.5 * s, tx=-0.15 + 0.3 * s, ty=0.02)


@pytest.fixture(scope="module")
def clip(tmp_path_factory, enrolment, render):
    """A folder of rendered PNG frames, the same as a video and as an MCAP recording, with
    the template, the camera file and the true poses."""
    from shared.recording import Recorder
    from shared.messages import Frame, header

    d = tmp_path_factory.mktemp("clip")
    (d / "frames").mkdir()
    cv2.imwrite(str(d / "template.png"), enrolment[0])
    sim_camera().save(d / "camera.json")
    truth, images = [], []
    for k in range(CLIP_FRAMES):
        image, R, t = render(**clip_pose(k))
        images.append(image)
        truth.append((R, t))
        cv2.imwrite(str(d / "frames" / f"f{k:03d}.png"), image)
    (d / "frames" / "notes.txt").write_text("not an image: ignored")
    writer = cv2.VideoWriter(str(d / "clip.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (images[0].shape[1], images[0].shape[0]))
    for image in images:
        writer.write(image)
    writer.release()
    recorder = Recorder(d / "clip.mcap", robot="r")
    for k, image in enumerate(images):
        frame = Frame(header(k + 1, 1000.0 + k / 20), width=image.shape[1], height=image.shape[0], encoding="bgr8", data=image.tobytes())
        recorder.write("follow/r/camera/frame", frame.encode(), int((1000.0 + k / 20) * 1e9))
    recorder.close()
    return d, truth, enrolment[1]


def pose_errors(records, truth):
    """(position errors m, rotation errors deg) of the per-frame records against the true poses."""
    pos, rot = [], []
    for record, (R, t) in zip(records, truth):
        assert record["detected"], record["reason"]
        pos.append(float(np.linalg.norm(np.array(record["pose"]["t_m"]) - t)))
        dR = np.array(record["pose"]["R"]).T @ R
        rot.append(math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1) / 2)))))
    return np.array(pos), np.array(rot)


@pytest.mark.parametrize("source,max_pos_m,max_rot_deg", [("frames", 0.03, 1.5), ("clip.avi", 0.04, 2.5), ("clip.mcap", 0.03, 1.5)])
def test_track_reports_the_known_poses_of_a_rendered_clip(follow, clip, source, max_pos_m, max_rot_deg):
    d, truth, width_m = clip
    code, out, err = follow("track", str(d / source), "--template", str(d / "template.png"), "--width-m", str(width_m),
                            "--camera", str(d / "camera.json"), "--json")
    assert code == 0, err
    records = json_lines(out)
    frames, summary = records[:-1], records[-1]
    assert summary["summary"] is True and summary["frames"] == CLIP_FRAMES == len(frames)
    assert summary["detected"] == CLIP_FRAMES and summary["fps"] > 0
    assert summary["processing_ms"]["p50"] <= summary["processing_ms"]["p95"]
    assert [f["frame"] for f in frames] == list(range(CLIP_FRAMES))
    for f in frames:
        for key in ("name", "H", "corners", "inliers", "certainty", "processing_ms", "source"):
            assert key in f
        assert set(f["pose"]) >= {"t_m", "R", "tx_m", "tz_m", "yaw_rad"}
    if source == "frames":
        assert [f["name"] for f in frames] == [f"f{k:03d}.png" for k in range(CLIP_FRAMES)]
    pos, rot = pose_errors(frames, truth)
    assert pos.max() < max_pos_m and rot.max() < max_rot_deg, (pos.round(4).tolist(), rot.round(2).tolist())
    yaw = np.degrees([f["pose"]["yaw_rad"] for f in frames])
    assert np.abs(yaw - [clip_pose(k)["yaw_deg"] for k in range(CLIP_FRAMES)]).max() < max_rot_deg


def test_track_writes_an_annotated_video_and_says_there_is_no_pose_without_a_camera(follow, clip, tmp_path):
    d, _, width_m = clip
    code, out, err = follow("track", str(d / "frames"), "--template", str(d / "template.png"), "--width-m", str(width_m),
                            "--out", str(tmp_path / "annotated.avi"))
    assert code == 0, err
    assert "no pose" in err and f"{CLIP_FRAMES} frames" in out
    video = cv2.VideoCapture(str(tmp_path / "annotated.avi"))
    assert int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == CLIP_FRAMES
    ok, first = video.read()
    video.release()
    assert ok and first.shape[:2] == (480, 640)


def test_track_on_the_real_clip_meets_the_measured_precision_floor(follow, tmp_path):
    """pot-V25_2, template rectified from frame 1's annotated corners, every frame in order
    through the default pipeline. Measured: 100 % within 5 px, median 1.59 px, worst 2.5 px (commit 29ed368)
    (follow bench track); the floor leaves room for other CPUs' floating point, not for misses."""
    assert POT.is_dir(), f"the real clip is missing: {POT} (../shared/data/pot-V25_2 next to the repo)"
    sequence = load_sequence(POT)
    cv2.imwrite(str(tmp_path / "template.png"), template_of(sequence))
    code, out, err = follow("track", str(POT / "frames"), "--template", str(tmp_path / "template.png"), "--width-m", "0.5", "--json")
    assert code == 0, err
    frames = json_lines(out)[:-1]
    assert len(frames) == len(sequence.frames)
    errors = [alignment_error(np.array(f["corners"]) if f["detected"] else None, sequence.corners[k])
              for k, f in enumerate(frames) if sequence.clean[k] and k > 0]
    assert len(errors) == 25
    assert precision(errors) == 1.0 and median_error(errors) < 2.0 and max(errors) < 4.0, errors


@pytest.mark.parametrize("make,message", [
    (lambda d: d / "missing.mp4", "not found"),
    (lambda d: d / "empty", "no image files"),
    (lambda d: d / "junk.mp4", "cannot decode"),
    (lambda d: d / "junk.mcap", "MCAP"),
])
def test_bad_sources_are_refused_in_one_line(clip, tmp_path, make, message, follow_cli):
    d, _, _ = clip
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("no images here")
    (tmp_path / "junk.mp4").write_bytes(b"\x00" * 100)
    (tmp_path / "junk.mcap").write_text("not a recording")
    refused = follow_cli("track", str(make(tmp_path)), "--template", str(d / "template.png"), "--width-m", "0.4")
    code, err = refused.returncode, refused.stderr
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("extra,message", [
    (["--template", "{d}/missing.png"], "not found"),
    (["--template", "{d}/camera.json"], "not a readable image"),
    (["--template", "{d}/template.png", "--camera", "{d}/missing.json"], "not found"),
    (["--template", "{d}/template.png", "--camera", "{d}/wide.json"], "aspect"),
])
def test_bad_template_or_camera_is_refused_in_one_line(clip, extra, message, follow_cli):
    d, _, _ = clip
    sim_camera(1280, 720).save(d / "wide.json")  # 16:9 calibration for 4:3 frames
    refused = follow_cli("track", str(d / "frames"), "--width-m", "0.4", *[a.format(d=d) for a in extra])
    code, err = refused.returncode, refused.stderr
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
