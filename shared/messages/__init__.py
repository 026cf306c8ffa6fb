"""The bus's messages: schemas (one msgspec Struct each) and their strict msgpack codec.

- :mod:`shared.messages.codec`: the wire format, :class:`Header`, :class:`Message`
  (``encode``/``decode``), :class:`MessageError`, the ``Finite`` float type;
- :mod:`shared.messages.schemas`: the messages themselves, :data:`ALL_MESSAGES`, :func:`decode_any`.

The frame descriptor (:class:`FrameRef`, a fixed ``struct``, not msgpack) lives beside the
frame ring in :mod:`shared.frame_ref`; it is re-exported here for the code that imported
it from here.
"""
from shared.messages.codec import (
    MAX_PAYLOAD_BYTES,
    MAX_SMALL_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    Finite,
    Header,
    Message,
    MessageError,
)
from shared.messages.schemas import (
    ALL_MESSAGES,
    BY_TYPE,
    FRAME_ENCODINGS,
    Frame,
    Odometry,
    PlatformStatus,
    PoseMeasurement,
    PtuCommand,
    PtuState,
    ServiceStatus,
    SimControl,
    SimTruth,
    Sonar,
    TrackerState,
    VelocityCommand,
    decode_any,
    frame_shape,
    header,
    now,
)
from shared.frame_ref import FRAME_REF_MAGIC, FrameRef  # noqa: E402  (after the schemas it uses)

__all__ = [
    "ALL_MESSAGES", "BY_TYPE", "FRAME_ENCODINGS", "FRAME_REF_MAGIC", "MAX_PAYLOAD_BYTES", "MAX_SMALL_PAYLOAD_BYTES",
    "SCHEMA_VERSION", "Finite", "Frame", "FrameRef", "Header", "Message", "MessageError", "Odometry",
    "PlatformStatus", "PoseMeasurement", "PtuCommand", "PtuState", "ServiceStatus", "SimControl", "SimTruth", "Sonar",
    "TrackerState", "VelocityCommand", "decode_any", "frame_shape", "header", "now",
]
