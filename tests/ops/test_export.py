"""`follow export --foxglove`: a recording with hand-made messages converted, then read back
with the mcap library: every Foxglove schema present, with messages, each decodable by
its encoding (protobuf for Foxglove's schemas, JSON for the rest)."""
import json

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from shared import recording
from shared.messages import (Frame, Odometry, PoseMeasurement, SimTruth, TrackerState, VelocityCommand, header)

ROOT = "follow/exp"
FOXGLOVE_SCHEMAS = {
    "/camera/image": "foxglove.CompressedImage",
    "/camera/annotations": "foxglove.ImageAnnotations",
    "/tf": "foxglove.FrameTransforms",
    "/scene": "foxglove.SceneUpdate",
    "/person/estimate": "foxglove.PoseInFrame",
    "/person/truth": "foxglove.PoseInFrame",
}
CORNERS = [200.0, 100.0, 420.0, 110.0, 410.0, 330.0, 210.0, 320.0]


def _image(i: int) -> np.ndarray:
    img = np.full((120, 160, 3), 40, np.uint8)
    img[:, (i * 10) % 160:(i * 10) % 160 + 20] = (0, 200, 255)
    return img


def _recording(path, n: int = 10) -> None:
    rec = recording.Recorder(path, robot="exp", keys=[f"{ROOT}/**"])
    t0 = 1_700_000_000.0
    for i in range(n):
        t = t0 + 0.1 * i
        hdr = header(i, t)
        hdr.stamp = t
        rec.write(f"{ROOT}/camera/frame", Frame.from_image(_image(i), hdr).encode(), int(t * 1e9))
        pose = PoseMeasurement(header(i, t), detected=True, tx=0.1, ty=0.0, tz=2.0, centroid=[310.0, 215.0],
                               corners=CORNERS, frame_seq=i, inliers=40, matches=60)
        rec.write(f"{ROOT}/perception/pose", pose.encode(), int(t * 1e9) + 1000)
        rec.write(f"{ROOT}/tracker/state", TrackerState(header(i, t), status="tracking", tx=0.1, tz=2.0).encode(), int(t * 1e9) + 2000)
        rec.write(f"{ROOT}/hardware/odom", Odometry(header(i, t), x_m=0.05 * i, theta_rad=0.01 * i).encode(), int(t * 1e9) + 3000)
        rec.write(f"{ROOT}/controller/cmd_vel", VelocityCommand(header(i, t), v_m_s=0.5, omega_rad_s=0.1).encode(), int(t * 1e9) + 4000)
        rec.write(f"{ROOT}/sim/truth", SimTruth(header(i, t), person_x_m=2.0 + 0.05 * i, robot_x_m=0.05 * i).encode(), int(t * 1e9) + 5000)
    rec.write(f"{ROOT}/tracker/state", b"\xc1 garbage", int((t0 + 5) * 1e9))
    rec.close()


def _read_back(path) -> tuple[dict, dict]:
    """topic -> schema name, topic -> list of decoded messages."""
    schemas, decoded = {}, {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        for channel in summary.channels.values():
            schemas[channel.topic] = summary.schemas[channel.schema_id].name
        stream.seek(0)
        for schema, channel, message in make_reader(stream).iter_messages():
            if channel.message_encoding == "json":
                value = json.loads(message.data)
            else:
                assert channel.message_encoding == "protobuf", channel
                value = None
            decoded.setdefault(channel.topic, []).append(value)
        stream.seek(0)
        for schema, channel, message, proto in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=list(FOXGLOVE_SCHEMAS)):
            decoded[channel.topic][decoded[channel.topic].index(None)] = proto
    return schemas, decoded


def test_export_has_each_foxglove_schema_with_decodable_messages(tmp_path, follow_cli):
    src, out = tmp_path / "run.mcap", tmp_path / "fox.mcap"
    _recording(src)
    result = follow_cli("export", str(src), "--foxglove", str(out), "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout.strip().splitlines()[-1])
    assert summary["rejected"] == 1 and summary["messages_in"] == 61
    schemas, decoded = _read_back(out)
    for topic, name in FOXGLOVE_SCHEMAS.items():
        assert schemas.get(topic) == name, (topic, schemas.get(topic))
        assert decoded[topic] and all(m is not None for m in decoded[topic]), topic
    image = decoded["/camera/image"][3]
    assert image.format == "jpeg" and image.frame_id == "camera"
    import cv2

    pixels = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
    assert pixels.shape == (120, 160, 3)
    assert np.abs(pixels.astype(int) - _image(3)).mean() < 6  # the frame itself, JPEG-compressed
    quad = decoded["/camera/annotations"][0].points[0]
    assert [round(p.x) for p in quad.points] == CORNERS[0::2] and [round(p.y) for p in quad.points] == CORNERS[1::2]
    assert decoded["/camera/annotations"][0].circles[0].position.x == pytest.approx(310.0)
    tf = decoded["/tf"][-1]
    base = [t for t in tf.transforms if t.child_frame_id == "base_link"][0]
    assert base.parent_frame_id == "odom" and base.translation.x == pytest.approx(0.45)
    ids = {e.id for e in decoded["/scene"][-1].entities}
    assert {"robot", "person_estimate", "person_truth", "robot_path", "person_estimate_path", "person_truth_path"} <= ids
    # the last estimate: 2 m ahead (tz), 0.1 m right (tx) of the odometry received before it
    # (x 0.40 m, turned 0.08 rad; each step's odometry is written after its tracker state)
    est = decoded["/person/estimate"][-1].pose.position
    assert est.x == pytest.approx(0.40 + 2.0 * np.cos(0.08) + 0.1 * np.sin(0.08), abs=1e-6)
    assert est.y == pytest.approx(2.0 * np.sin(0.08) - 0.1 * np.cos(0.08), abs=1e-6)
    # the rest as JSON with a JSON schema
    assert schemas["/tracker/state"] == "TrackerState" and decoded["/tracker/state"][0]["status"] == "tracking"
    assert len(decoded["/tracker/state"]) == 10  # the garbage payload was refused, not exported
    assert decoded["/controller/cmd_vel"][0]["v_m_s"] == 0.5
    assert schemas["/follow/plots"] == "FollowPlots" and "range_m" in decoded["/follow/plots"][-1]


def test_export_refuses_bad_input(tmp_path, follow_cli):
    missing = follow_cli("export", str(tmp_path / "none.mcap"), "--foxglove", str(tmp_path / "o.mcap"))
    assert missing.returncode == 2 and "not found" in missing.stderr
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    bad = follow_cli("export", str(junk), "--foxglove", str(tmp_path / "o.mcap"))
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
    src = tmp_path / "run.mcap"
    _recording(src, 1)
    same = follow_cli("export", str(src), "--foxglove", str(src))
    assert same.returncode == 2 and "overwrite" in same.stderr
