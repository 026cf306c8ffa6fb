"""The per-frame pipeline on rendered frames of the textured torso plane."""
import math

import numpy as np
import pytest

from services.perception.perception_config import PerceptionConfig
from services.perception.pipeline import Perception, build_template


_TEMPLATES = {}


def make(enrolment, camera, **config):
    """A fresh pipeline; templates (and the features/ferns trained on them) are shared
    between tests so that each is extracted once."""
    image, width = enrolment
    cfg = PerceptionConfig(**config)
    key = (cfg.matcher, cfg.warps)
    if key not in _TEMPLATES:
        _TEMPLATES[key] = build_template(cfg.matcher, image, width, warps=cfg.warps)
    return Perception(_TEMPLATES[key], camera, cfg)


@pytest.mark.parametrize("matcher", ["sift", "orb", "ferns", "klt"])
@pytest.mark.parametrize("method", ["thesis", "best"])
def test_pose_of_a_rendered_view(matcher, method, enrolment, camera, render):
    perception = make(enrolment, camera, matcher=matcher, pose_method=method)
    frame, R, t = render(yaw_deg=30, tz=1.8, tx=0.15, ty=-0.05)
    d = perception.process(frame)
    assert d.detected, d.reason
    roll, pitch, yaw = d.pose.angles
    tolerance = 1.0 if method == "best" else 4.0
    assert abs(math.degrees(yaw) - 30) < tolerance and abs(math.degrees(roll)) < tolerance
    assert abs(d.pose.tz - 1.8) < 0.05 and abs(d.pose.tx - 0.15) < 0.02 and abs(d.pose.ty + 0.05) < 0.02
    assert 0 < d.certainty <= 1 and 0 <= d.weight < 1 and d.inliers <= d.matches
    # the target is right of and above the centre: pan error negative (right), tilt positive (up)
    assert d.pan_error_rad == pytest.approx(-math.atan(0.15 / 1.8), abs=0.01)
    assert d.tilt_error_rad == pytest.approx(math.atan(0.05 / 1.8), abs=0.01)


@pytest.mark.parametrize("yaw", [-70, 70])
def test_sift_with_enrolment_warps_holds_past_60_degrees(yaw, enrolment, camera, render):
    frame, _, _ = render(yaw_deg=yaw, tz=1.5)
    d = make(enrolment, camera, matcher="sift").process(frame)
    assert d.detected, d.reason
    assert abs(math.degrees(d.pose.angles[2]) - yaw) < 2.0
    plain = make(enrolment, camera, matcher="sift", warps="none").process(frame)
    assert not plain.detected or plain.inliers < d.inliers


def test_roi_windowing_follows_the_target_and_resets_after_a_loss(enrolment, camera, render):
    perception = make(enrolment, camera, matcher="sift")
    frame, _, _ = render(yaw_deg=10, tz=2.0, tx=-0.2)
    first = perception.process(frame)
    assert first.detected and first.source == "full" and first.roi == (0, 0, 640, 480)
    second = perception.process(render(yaw_deg=12, tz=2.0, tx=-0.18)[0])
    assert second.detected and second.source == "roi"
    x, y, w, h = second.roi
    quad = first.corners
    box_w, box_h = np.ptp(quad[:, 0]), np.ptp(quad[:, 1])
    assert w == pytest.approx(box_w * 5 / 3, abs=3) and h == pytest.approx(box_h * 5 / 3, abs=3)
    assert x <= quad[:, 0].min() and x + w >= quad[:, 0].max()
    empty = np.full((480, 640, 3), 90, np.uint8)
    lost = perception.process(empty)
    assert not lost.detected and lost.source == "roi"
    # the first search after the loss is where the target was last seen (search.py)
    again = perception.process(frame)
    assert again.detected and again.source == "window"
    assert again.roi[2] * again.roi[3] < 640 * 480


def test_a_target_that_reappears_elsewhere_is_found_within_one_search_cycle(enrolment, camera, render):
    """Lost on the left, it comes back on the right: not in the last-seen window, found by
    the centre, the coarse frame or a quarter within the plan's cycle, each search cheaper than the frame."""
    perception = make(enrolment, camera, matcher="sift")
    assert perception.process(render(yaw_deg=0, tz=1.8, tx=-0.45)[0]).detected
    assert not perception.process(np.full((480, 640, 3), 90, np.uint8)).detected
    elsewhere = render(yaw_deg=-15, tz=2.2, tx=0.45)[0]
    found = None
    for attempt in range(16):
        d = perception.process(elsewhere)
        assert d.roi[2] * d.roi[3] < 640 * 480 or d.source == "coarse"
        if d.detected:
            found = (attempt, d)
            break
    assert found is not None, "not found again in 16 searches"
    attempt, d = found
    assert d.source in ("centre", "coarse", "tile") and abs(d.pose.tz - 2.2) < 0.1


def test_large_target_roi_is_downsampled(enrolment, camera, render):
    perception = make(enrolment, camera, matcher="sift", roi_max_pixels=120 * 90)
    frame, _, _ = render(yaw_deg=0, tz=0.9)
    assert perception.process(frame).detected
    d = perception.process(frame)
    assert d.detected and d.source == "roi" and d.roi[2] * d.roi[3] > 120 * 90
    assert abs(d.pose.tz - 0.9) < 0.03


def test_klt_tracks_then_reinitialises(enrolment, camera, render):
    perception = make(enrolment, camera, matcher="klt")
    sources = []
    for k in range(6):
        d = perception.process(render(yaw_deg=5 + 2 * k, tz=1.7, tx=0.01 * k)[0])
        assert d.detected, d.reason
        sources.append(d.source)
        assert abs(math.degrees(d.pose.angles[2]) - (5 + 2 * k)) < 1.5
    assert sources[0] == "full" and set(sources[1:]) == {"klt"}
    # the target jumps away: tracks are lost, the descriptor matcher finds it again
    assert not perception.process(np.full((480, 640, 3), 90, np.uint8)).detected
    frame = render(yaw_deg=-20, tz=2.5, tx=-0.4)[0]
    d = next((d for d in (perception.process(frame) for _ in range(16)) if d.detected), None)
    assert d is not None and d.source in ("window", "coarse", "tile")


@pytest.mark.parametrize("frame", [
    None, np.zeros((0, 0, 3), np.uint8), np.full((480, 640, 3), np.nan), np.zeros((8, 8), np.uint8),
    np.zeros((480, 640, 5), np.uint8), "not an image",
])
def test_bad_frames_are_not_detected_never_a_crash(frame, enrolment, camera):
    d = make(enrolment, camera, matcher="sift").process(frame)
    assert not d.detected and d.reason.startswith("bad frame")


@pytest.mark.parametrize("matcher", ["sift", "orb", "ferns"])
def test_scrambled_target_is_not_detected(matcher, enrolment, camera, render):
    """The target's texture cut in 16 px blocks and shuffled: plenty of features, no plane."""
    frame, _, _ = render(yaw_deg=0, tz=1.0)
    blocks = frame.reshape(30, 16, 40, 16, 3).swapaxes(1, 2).reshape(1200, 16, 16, 3)
    shuffled = blocks[np.random.default_rng(0).permutation(1200)]
    scrambled = shuffled.reshape(30, 40, 16, 16, 3).swapaxes(1, 2).reshape(480, 640, 3)
    perception = make(enrolment, camera, matcher=matcher)
    assert not perception.process(scrambled).detected
    assert not perception.process(np.random.default_rng(1).integers(0, 255, (480, 640, 3), dtype=np.uint8)).detected


@pytest.mark.parametrize("yaw", [0, 5, 45])
def test_ecc_refinement_gives_sub_degree_pose(yaw, enrolment, camera, render):
    frame, _, _ = render(yaw_deg=yaw, tz=2.5, tx=0.1)
    d = make(enrolment, camera, matcher="orb", refine="ecc").process(frame)
    assert d.detected, d.reason
    assert abs(math.degrees(d.pose.angles[2]) - yaw) < 0.6
    assert abs(d.pose.tz - 2.5) < 0.005 and abs(d.pose.tx - 0.1) < 0.003


@pytest.mark.parametrize("encoding", ["bgr8", "mono8"])
def test_a_frame_read_in_place_is_copied_out_then_checked(encoding, enrolment, camera, render):
    """The service reads frames in place from capture's ring (process_in_place): it works on a
    gray copy of its own, and drops a frame whose slot was rewritten while it was copied."""
    import cv2

    from services.perception.service import process_in_place
    from shared.messages import FrameRef, Header

    image, _, _ = render(yaw_deg=20, tz=1.8)
    if encoding == "mono8":
        image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    slot = bytearray(image.tobytes())  # stands for the ring slot the frame is read from
    ref = FrameRef(Header(1, 5.0, 4.9), image.shape[1], image.shape[0], encoding, 0.0, 0.0, "sim",
                   "follow-frames-1-" + "0" * 32, 0, 2)
    seen = []

    def process(gray, stamp):
        seen.append(gray)
        return Perception.process(perception, gray, stamp)

    perception = make(enrolment, camera, matcher="sift")
    perception.process = process
    intact = [True]
    frame = ref.frame(memoryview(slot), lambda: intact[0])
    detection = process_in_place(perception, frame, frame.image())
    assert detection.detected and detection.timestamp == 4.9 and detection.extra["thread_cpu_s"] > 0
    assert not np.shares_memory(seen[-1], np.frombuffer(slot, np.uint8))  # a copy of its own
    slot[:] = bytes(len(slot))  # the publisher rewrites the slot: the copy already taken is unchanged
    assert seen[-1].any()
    intact[0] = False
    assert process_in_place(perception, frame, frame.image()) is None and len(seen) == 1


def test_klt_re_detects_when_the_template_stops_confirming_the_tracks(enrolment, camera, render, monkeypatch):
    """Tracks follow the last frame; when the template alignment confirms none of
    klt_max_unanchored + 1 tracked frames in a row, the descriptors re-anchor (no silent drift)."""
    import services.perception.pipeline as pipeline

    perception = make(enrolment, camera, matcher="klt", klt_max_unanchored=2)
    frames = [render(yaw_deg=5 + k, tz=1.7, tx=0.005 * k)[0] for k in range(7)]
    assert perception.process(frames[0]).source == "full"
    monkeypatch.setattr(pipeline, "align_to_template", lambda *args, **kwargs: None)  # the template never agrees
    sources = [perception.process(f).source for f in frames[1:]]
    assert sources == ["klt", "klt", "roi", "klt", "klt", "roi"], sources


def test_klt_reseeds_when_its_tracks_cover_too_little_of_the_template(enrolment, camera, render):
    perception = make(enrolment, camera, matcher="klt", klt_min_tracks=8)
    frame = render(yaw_deg=5, tz=1.7)[0]
    perception.process(frame)
    klt = perception.klt
    coverage = klt.seeded_coverage
    assert coverage >= 0.75 and klt.seeded >= 50
    w, h = perception.template.size
    left = klt.template_pts[:, 0] < 0.25 * w  # many tracks survive, all on one side of the target
    klt.keep(left)
    klt.seeded = len(klt.points)  # as if these were many: the count alone asks for no new tracks
    assert klt.coverage((w, h)) < 0.5 * coverage
    d = perception.process(frame)
    assert d.detected and d.source == "klt" and klt.coverage((w, h)) >= 0.75  # re-seeded over the whole target


def test_when_the_tracks_die_the_template_is_aligned_from_the_last_homography(enrolment, camera, render):
    """No tracks left (a blur that changes direction every frame kills them) and the target
    moved a little: the template aligned from the last frame's H finds it (no search), with
    the pose of the new view; a frame the template does not align on falls back to the search."""
    perception = make(enrolment, camera, matcher="klt")
    assert perception.process(render(yaw_deg=10, tz=1.7)[0]).source == "full"
    perception.klt.reset()
    frame, R, t = render(yaw_deg=12, tz=1.72, tx=0.01)
    d = perception.process(frame)
    assert d.detected and d.source == "aligned", (d.source, d.reason)
    assert abs(math.degrees(d.pose.angles[2]) - 12) < 1.0 and abs(d.pose.tz - 1.72) < 0.03
    assert perception.klt.active  # tracks seeded again from the aligned view
    perception.klt.reset()
    blank = np.full_like(frame, 90)
    assert perception.process(blank).source != "aligned"


@pytest.mark.parametrize("level", [-1, 6])
def test_the_fitted_alignment_pyramid_out_of_range_is_refused(level):
    with pytest.raises(ValueError, match="align_fitted_max_level"):
        PerceptionConfig(align_fitted_max_level=level).validate()


def test_fewer_klt_tracks_than_their_floor_are_refused():
    with pytest.raises(ValueError, match="klt_max_tracks"):
        PerceptionConfig(klt_max_tracks=10, klt_min_tracks=20).validate()
    PerceptionConfig(klt_max_tracks=50).validate()


def test_a_target_mostly_hidden_is_placed_but_its_yaw_is_not_measured(enrolment, camera, render):
    """A flat occluder over the right 60 % of the target: the points left carry only an affine
    change of the last frame's homography (support.py), whose perspective (the yaw) is that
    frame's; the detections place the target and say the yaw is not measured."""
    perception = make(enrolment, camera, matcher="klt")
    first = perception.process(render(yaw_deg=10, tz=1.7)[0])
    assert first.detected and first.yaw_measured and 0 < first.yaw_sigma_rad < math.radians(5)
    left, right = first.corners[:, 0].min(), first.corners[:, 0].max()
    for k in range(1, 4):
        frame, _, _ = render(yaw_deg=10 + 0.3 * k, tz=1.7, tx=0.005 * k)
        frame = frame.copy()
        frame[:, int(left + 0.4 * (right - left)):] = 90
        d = perception.process(frame)
        assert d.detected and d.extra["model"] != "homography", (d.reason, d.extra.get("model"))
        assert not d.yaw_measured
        assert abs(d.pose.tz - 1.7) < 0.05 and abs(d.pose.tx - 0.005 * k) < 0.02


def test_tracks_the_template_does_not_confirm_measure_the_yaw_only_over_the_whole_target(enrolment, camera, render, monkeypatch):
    """Frame-to-frame tracks follow whatever they sit on (an occluder's edge drags them): a
    homography of tracks the template did not confirm measures the yaw while they cover the
    target (yaw_track_coverage), not once they are left on a part of it. The descriptors'
    detections (matched to the template) measure it."""
    import services.perception.pipeline as pipeline

    perception = make(enrolment, camera, matcher="klt", klt_max_unanchored=2, klt_min_tracks=8)
    frames = [render(yaw_deg=5 + k, tz=1.7, tx=0.005 * k)[0] for k in range(4)]
    assert perception.process(frames[0]).yaw_measured
    monkeypatch.setattr(pipeline, "align_to_template", lambda *args, **kwargs: None)  # the template never agrees
    whole = perception.process(frames[1])
    assert whole.source == "klt" and whole.extra["coverage"] >= 0.75 and whole.yaw_measured
    klt = perception.klt
    klt.keep(klt.template_pts[:, 0] < 0.4 * perception.template.size[0])  # tracks on the left 40 % only
    part = perception.process(frames[2])
    assert part.source == "klt" and part.extra["coverage"] < 0.75 and not part.yaw_measured
    anchored = perception.process(frames[3])
    assert anchored.source == "roi" and anchored.yaw_measured


def test_the_yaw_coverage_out_of_range_is_refused():
    with pytest.raises(ValueError, match="yaw_track_coverage"):
        PerceptionConfig(yaw_track_coverage=1.5).validate()
