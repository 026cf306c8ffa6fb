"""The recording (or the live bus) as Foxglove channels: :class:`FoxgloveLogger` takes
decoded bus messages in order and logs them with foxglove-sdk to whatever sinks its
context has (an MCAP file for `follow export --foxglove`, a WebSocket server for
`follow view --foxglove-port`). Channels and schemas: :mod:`follow.foxglove_schemas`.

Why convert after recording rather than record these channels too: the recording stays
the bus byte for byte (replay re-publishes it, malformed payloads included), the robot
does not pay for JPEG encoding and the derived scene while it runs (at 20-30 Hz frames
that is 3-5 ms a frame on its CPU), and one converter serves both the file and the live
server.
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Iterable, Optional

from follow import foxglove_schemas as fx
from follow.view_scene import ViewScene

log = logging.getLogger("follow.foxglove")


class FoxgloveLogger:
    """Logs decoded messages to Foxglove channels of ``context`` (None: the default)."""

    def __init__(self, context=None, sim: Optional[bool] = None, image_period_s: float = 0.0) -> None:
        import foxglove
        from foxglove.channels import (CompressedImageChannel, FrameTransformsChannel, ImageAnnotationsChannel,
                                       PoseInFrameChannel, SceneUpdateChannel)

        self._foxglove = foxglove
        self.context = context
        kw = {} if context is None else {"context": context}
        self.image = CompressedImageChannel("/camera/image", **kw)
        self.annotations = ImageAnnotationsChannel("/camera/annotations", **kw)
        self.tf = FrameTransformsChannel("/tf", **kw)
        self.scene_channel = SceneUpdateChannel("/scene", **kw)
        self.estimate = PoseInFrameChannel("/person/estimate", **kw)
        self.truth = PoseInFrameChannel("/person/truth", **kw)
        self.plots = foxglove.Channel("/follow/plots", schema=fx.PLOTS_SCHEMA, **kw)
        self._json: dict[str, object] = {}
        self._kw = kw
        self.scene = ViewScene()
        self.sim = sim
        self.image_period_s = image_period_s
        self._last_image = -1e18
        self.counts: dict[str, int] = {}

    def _count(self, topic: str) -> None:
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _json_channel(self, topic: str, msg):
        channel = self._json.get(topic)
        if channel is None:
            channel = self._foxglove.Channel(f"/{topic}", schema=fx.json_schema(type(msg)), **self._kw)
            self._json[topic] = channel
        return channel

    def on_message(self, topic: str, msg, log_time_ns: int) -> None:
        """One decoded message of bus topic ``topic`` (``camera/frame``, ...)."""
        scene = self.scene
        scene.on_message(msg)
        kind = msg.TYPE
        stamp = msg.header.stamp
        if kind == "truth" and self.sim is None:
            self.sim = True
        if kind == "frame":
            if stamp - self._last_image >= self.image_period_s:
                self._last_image = stamp
                self.image.log(fx.compressed_image(msg), log_time=log_time_ns)
                self._count("/camera/image")
            return  # the pixels are not JSON
        self._json_channel(topic, msg).log(fx.json_message(msg), log_time=log_time_ns)
        self._count(f"/{topic}")
        if kind == "pose":
            self.annotations.log(fx.image_annotations(msg, scene.tracker), log_time=log_time_ns)
            self._count("/camera/annotations")
        elif kind == "odom":
            pan = None if scene.truth is None else scene.truth.pan_rad
            self.tf.log(fx.frame_transforms(stamp, msg, pan, sim=bool(self.sim)), log_time=log_time_ns)
            self.scene_channel.log(fx.scene_update(scene, stamp), log_time=log_time_ns)
            self._count("/tf")
            self._count("/scene")
        elif kind == "state":
            est = scene.estimate()
            if est is not None:
                self.estimate.log(fx.pose_in_frame(stamp, *est), log_time=log_time_ns)
                self._count("/person/estimate")
            values = fx.plots(scene)
            if values:
                self.plots.log(values, log_time=log_time_ns)
                self._count("/follow/plots")
        elif kind == "cmd_vel":
            values = fx.plots(scene)
            if values:
                self.plots.log(values, log_time=log_time_ns)
                self._count("/follow/plots")
        elif kind == "truth":
            self.truth.log(fx.pose_in_frame(stamp, msg.person_x_m, msg.person_y_m, msg.person_heading_rad),
                           log_time=log_time_ns)
            self._count("/person/truth")


def export(recording: Path, out: Path, samples: Iterable = None, progress=None) -> dict:
    """Convert a recording (shared/recording.py format) to ``out`` with Foxglove schemas.
    Returns {messages_in, rejected, channels: {topic: count}}."""
    import foxglove

    from shared import recording as rec
    from shared.messages import MessageError, decode_any

    context = foxglove.Context()
    writer = foxglove.open_mcap(str(out), allow_overwrite=True, context=context)
    logger = FoxgloveLogger(context)
    read = 0
    rejected = 0
    try:
        for sample in (samples if samples is not None else rec.read(recording)):
            read += 1
            if progress is not None:
                progress.update(1)
            parts = sample.key.split("/", 2)
            topic = parts[2] if len(parts) == 3 and parts[0] == "follow" else sample.key
            try:
                msg = decode_any(sample.payload)
            except MessageError as error:
                rejected += 1
                log.debug("%s: refused: %s", sample.key, error)
                continue
            logger.on_message(topic, msg, sample.log_time_ns)
    finally:
        writer.close()
    return {"messages_in": read, "rejected": rejected, "channels": dict(sorted(logger.counts.items()))}
