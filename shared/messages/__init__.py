"""The bus's messages: schemas (one msgspec Struct each) and their strict msgpack codec.

- :mod:`shared.messages.codec`: the wire format, :class:`Header`, :class:`Message`
  (``encode``/``decode``), :class:`MessageError`, the ``Finite`` float type;
- :mod:`shared.messages.schemas`: the messages themselves, :data:`ALL_MESSAGES`, :func:`decode_any`.

The frame descriptor (:class:`FrameRef`, a fixed ``struct``, not msgpack) lives beside the
frame ring in :mod:`shared.frame_ref`; it can still be imported from here.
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
    FollowerState,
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


def __getattr__(name: str):
    """``FrameRef`` and ``FRAME_REF_MAGIC`` from :mod:`shared.frame_ref`, for code that imported
    them from here (looked up on use: frame_ref itself imports this package)."""
    if name in ("FrameRef", "FRAME_REF_MAGIC"):
        from shared import frame_ref

        return getattr(frame_ref, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ALL_MESSAGES", "BY_TYPE", "FRAME_ENCODINGS", "FRAME_REF_MAGIC", "MAX_PAYLOAD_BYTES", "MAX_SMALL_PAYLOAD_BYTES",
    "SCHEMA_VERSION", "Finite", "FollowerState", "Frame", "FrameRef", "Header", "Message", "MessageError", "Odometry",
    "PlatformStatus", "PoseMeasurement", "PtuCommand", "PtuState", "ServiceStatus", "SimControl", "SimTruth", "Sonar",
    "TrackerState", "VelocityCommand", "decode_any", "frame_shape", "header", "now",
]
