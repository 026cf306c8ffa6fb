"""The bus's messages as Foxglove's well-known schemas (foxglove-sdk), for `follow export
--foxglove` and the view's optional Foxglove WebSocket server.

Channels (topic: schema):

- ``/camera/image``: foxglove.CompressedImage (JPEG of each camera frame, ``frame_id`` camera);
- ``/camera/annotations``: foxglove.ImageAnnotations (the detected quad as a closed line,
  its centroid as a circle, the tracker's status and range as text);
- ``/tf``: foxglove.FrameTransforms (odom -> base_link from the odometry, base_link ->
  camera_pan from the PTU's pan; in the sim, world -> odom is the identity, see
  :mod:`follow.view_scene`);
- ``/scene``: foxglove.SceneUpdate in ``odom`` (robot, estimated person, the sim's true
  person and other people, and both paths);
- ``/person/estimate`` and ``/person/truth``: foxglove.PoseInFrame in ``odom``;
- every message of the bus also as JSON on its own topic (``/tracker/state``,
  ``/controller/cmd_vel``, ...) with a JSON schema made from its fields, and
  ``/follow/plots`` (JSON: range, bearing, v, omega), for Foxglove's plot panel.

Pure functions of messages; the only import beyond numpy/OpenCV is the SDK's message types.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any, Optional

import cv2
import numpy as np

from follow.view_scene import ViewScene

JPEG_QUALITY = 80


def timestamp(stamp_s: float):
    from foxglove.messages import Timestamp

    sec = int(math.floor(stamp_s))
    return Timestamp(sec, int(round((stamp_s - sec) * 1e9)) % 1_000_000_000)


def jpeg(image: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """JPEG bytes of a bgr8 or mono8 image."""
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        raise ValueError("JPEG encoding failed")
    return data.tobytes()


def compressed_image(frame, data: Optional[bytes] = None):
    """foxglove.CompressedImage of a Frame (``data``: its JPEG when already encoded)."""
    from foxglove.messages import CompressedImage

    return CompressedImage(timestamp=timestamp(frame.header.capture_stamp), frame_id="camera",
                           data=data if data is not None else jpeg(frame.image()), format="jpeg")


def _color(r: float, g: float, b: float, a: float = 1.0):
    from foxglove.messages import Color

    return Color(r=r, g=g, b=b, a=a)


QUAD_COLOR = (0.1, 1.0, 0.2)
CENTROID_COLOR = (1.0, 0.2, 0.2)


def image_annotations(pose, tracker=None, stamp: Optional[float] = None):
    """foxglove.ImageAnnotations of a PoseMeasurement (quad, centroid) and the tracker's text."""
    from foxglove.messages import (CircleAnnotation, ImageAnnotations, Point2, PointsAnnotation, PointsAnnotationType,
                                   TextAnnotation)

    ts = timestamp(pose.header.capture_stamp if stamp is None else stamp)
    points, circles, texts = [], [], []
    corners = list(getattr(pose, "corners", []) or [])
    if pose.detected and len(corners) == 8:
        points.append(PointsAnnotation(timestamp=ts, type=PointsAnnotationType.LineLoop,
                                       points=[Point2(x=corners[i], y=corners[i + 1]) for i in range(0, 8, 2)],
                                       outline_color=_color(*QUAD_COLOR), thickness=3.0))
    if pose.detected:
        circles.append(CircleAnnotation(timestamp=ts, position=Point2(x=pose.centroid[0], y=pose.centroid[1]),
                                        diameter=12.0, thickness=3.0, fill_color=_color(*CENTROID_COLOR),
                                        outline_color=_color(*CENTROID_COLOR)))
    if tracker is not None:
        text = f"{tracker.status}  range {math.hypot(tracker.tx, tracker.tz):.2f} m  bearing {math.degrees(tracker.bearing_rad):+.0f} deg"
        texts.append(TextAnnotation(timestamp=ts, position=Point2(x=10, y=24), text=text, font_size=18.0,
                                    text_color=_color(1, 1, 1), background_color=_color(0, 0, 0, 0.6)))
    return ImageAnnotations(points=points, circles=circles, texts=texts)


def _quaternion_z(yaw: float):
    from foxglove.messages import Quaternion

    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _pose(x: float, y: float, yaw: float, z: float = 0.0):
    from foxglove.messages import Pose, Vector3

    return Pose(position=Vector3(x=x, y=y, z=z), orientation=_quaternion_z(yaw))


def frame_transforms(stamp: float, odom=None, pan_rad: Optional[float] = None, sim: bool = False):
    """foxglove.FrameTransforms: odom -> base_link, base_link -> camera_pan, world -> odom (sim)."""
    from foxglove.messages import FrameTransform, FrameTransforms, Vector3

    ts = timestamp(stamp)
    out = []
    if sim:
        out.append(FrameTransform(timestamp=ts, parent_frame_id="world", child_frame_id="odom",
                                  translation=Vector3(x=0, y=0, z=0), rotation=_quaternion_z(0.0)))
    if odom is not None:
        out.append(FrameTransform(timestamp=ts, parent_frame_id="odom", child_frame_id="base_link",
                                  translation=Vector3(x=odom.x_m, y=odom.y_m, z=0.0), rotation=_quaternion_z(odom.theta_rad)))
    if pan_rad is not None:
        out.append(FrameTransform(timestamp=ts, parent_frame_id="base_link", child_frame_id="camera_pan",
                                  translation=Vector3(x=0, y=0, z=1.2), rotation=_quaternion_z(pan_rad)))
    return FrameTransforms(transforms=out)


def pose_in_frame(stamp: float, x: float, y: float, yaw: float = 0.0, frame_id: str = "odom"):
    from foxglove.messages import PoseInFrame

    return PoseInFrame(timestamp=timestamp(stamp), frame_id=frame_id, pose=_pose(x, y, yaw))


def scene_update(scene: ViewScene, stamp: float):
    """foxglove.SceneUpdate of the top-down scene: robot, person (estimate and truth), other
    people, paths."""
    from foxglove.messages import (ArrowPrimitive, CylinderPrimitive, LinePrimitive, LinePrimitiveLineType, Point3,
                                   SceneEntity, SceneUpdate, Vector3)

    ts = timestamp(stamp)
    entities = []

    def path(name: str, points, color) -> None:
        if len(points) >= 2:
            entities.append(SceneEntity(timestamp=ts, frame_id="odom", id=f"{name}_path", lines=[LinePrimitive(
                type=LinePrimitiveLineType.LineStrip, thickness=0.03, points=[Point3(x=x, y=y, z=0.0) for x, y in points],
                color=_color(*color))]))

    def body(name: str, x: float, y: float, heading: Optional[float], color, radius: float = 0.25) -> None:
        arrows = [] if heading is None else [ArrowPrimitive(pose=_pose(x, y, heading, 0.05), shaft_length=0.4,
                                                            shaft_diameter=0.05, head_length=0.15, head_diameter=0.12,
                                                            color=_color(*color))]
        entities.append(SceneEntity(timestamp=ts, frame_id="odom", id=name, arrows=arrows, cylinders=[CylinderPrimitive(
            pose=_pose(x, y, 0.0, 0.5), size=Vector3(x=2 * radius, y=2 * radius, z=1.0), bottom_scale=1.0, top_scale=1.0,
            color=_color(*color, 0.6))]))

    if scene.odom is not None:
        body("robot", scene.odom.x_m, scene.odom.y_m, scene.odom.theta_rad, (0.2, 0.4, 1.0), 0.3)
    est = scene.estimate()
    if est is not None:
        body("person_estimate", est[0], est[1], None, (1.0, 0.6, 0.0))
    truth = scene.truth
    if truth is not None:
        body("person_truth", truth.person_x_m, truth.person_y_m, truth.person_heading_rad, (0.0, 0.8, 0.3))
        for i, person in enumerate(getattr(truth, "people", []) or []):
            body(f"people/{i}", person[0], person[1], person[2] if len(person) > 2 else None, (0.5, 0.5, 0.5))
    path("robot", list(scene.robot_path), (0.2, 0.4, 1.0))  # [x, y] lists
    path("person_estimate", list(scene.person_path), (1.0, 0.6, 0.0))
    path("person_truth", list(scene.truth_person_path), (0.0, 0.8, 0.3))
    return SceneUpdate(entities=entities)


def plots(scene: ViewScene) -> Optional[dict]:
    """The latest range, bearing, v and omega as one JSON object (None before any)."""
    out = {}
    for name in ("range_m", "bearing_rad", "v_m_s", "omega_rad_s"):
        points = scene.series[name].points
        if points:
            out[name] = points[-1][1]
    return out or None


PLOTS_SCHEMA = {"type": "object", "title": "FollowPlots", "properties": {name: {"type": "number"} for name in
                                                   ("range_m", "bearing_rad", "v_m_s", "omega_rad_s")}}


def _json_type(hint: Any) -> dict:
    origin = typing.get_origin(hint)
    if hint is bool:
        return {"type": "boolean"}
    if hint is int:
        return {"type": "integer"}
    if hint is float:
        return {"type": "number"}
    if hint is str:
        return {"type": "string"}
    if origin is list:
        return {"type": "array", "items": _json_type(typing.get_args(hint)[0])}
    if origin is dict:
        return {"type": "object"}
    if origin is typing.Union:
        inner = [a for a in typing.get_args(hint) if a is not type(None)]
        return _json_type(inner[0])
    return {}


def _field_names(cls_or_msg) -> list[str]:
    """A message class's field names (dataclass or msgspec Struct)."""
    if dataclasses.is_dataclass(cls_or_msg):
        return [f.name for f in dataclasses.fields(cls_or_msg)]
    return list(getattr(cls_or_msg, "__struct_fields__", ()))


def json_schema(cls: type) -> dict:
    """A JSON schema of a message class's fields (header as seq, stamp, capture_stamp)."""
    hints = typing.get_type_hints(cls)
    props: dict = {}
    for name in _field_names(cls):
        if name == "header":
            props["header"] = {"type": "object", "properties": {k: {"type": "number"} for k in ("seq", "stamp", "capture_stamp")}}
        elif hints.get(name) is not bytes:
            props[name] = _json_type(hints[name])
    return {"type": "object", "title": cls.__name__, "properties": props}


def json_message(msg) -> dict:
    """The message as JSON types (bytes fields left out)."""
    out = {}
    for name in _field_names(msg):
        value = getattr(msg, name)
        if name == "header":
            value = {"seq": value.seq, "stamp": value.stamp, "capture_stamp": value.capture_stamp}
        elif isinstance(value, (bytes, bytearray, memoryview)):
            continue
        elif isinstance(value, float) and not math.isfinite(value):
            value = None  # JSON has no inf/nan
        out[name] = value
    return out
