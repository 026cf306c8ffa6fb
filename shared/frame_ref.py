"""The frame descriptor: a fixed 116-byte ``struct`` naming a frame's pixels in a publisher's ring.

A frame publisher (shared/bus) sends one of these instead of the pixels, which wait in
its shared-memory ring (:mod:`shared.frame_ring`); a subscriber reads the pixels from
``ring`` slot ``slot`` if it still holds write ``generation`` and hands the service a
:class:`~shared.messages.Frame`. It is not msgpack: on the frame path at 30 Hz every
Python step runs on cold caches, and one ``struct`` call costs far less there than an
encode or a strict decode of a map (docs/bus.md). Same schema version, header and
strictness as the messages.
"""
from __future__ import annotations

import functools
import math
import struct
from typing import ClassVar

import msgspec

from shared import frame_ring
from shared.messages.codec import SCHEMA_VERSION, Header, MessageError
from shared.messages.schemas import FRAME_ENCODINGS, Frame

#: A frame ref starts with a byte msgpack never uses (0xc1), so it is never mistaken for a message.
FRAME_REF_MAGIC = b"\xc1FRF"
_FRAME_REF = struct.Struct("<4sBBHHBBQddddQQ16s32s")
_ENCODING_NAMES = tuple(FRAME_ENCODINGS)


def _finite_numbers(*values) -> bool:
    try:
        return math.isfinite(sum(values))  # nan or inf in any makes the sum so
    except TypeError:
        return False


@functools.lru_cache(maxsize=16)
def _ring_id(ring: str) -> tuple[int, bytes]:
    """(pid, token) of a ring name (cached: one publisher's ring for many frames); MessageError
    if ``ring`` is not one."""
    parsed = frame_ring.parse_ring_name(ring)
    if parsed is None:
        raise MessageError(f"frame_ref: not a ring name: {str(ring)[:80]!r}")
    return parsed


_ring_name = functools.lru_cache(maxsize=16)(frame_ring.ring_name)


class FrameRef(msgspec.Struct):
    """A :class:`Frame` whose pixels wait in a local shared-memory ring (shared/frame_ring.py).

    Only :mod:`shared.bus` makes and reads these: a frame publisher sends one instead of
    the pixels, a subscriber reads the pixels from ``ring`` slot ``slot`` if it still holds
    write ``generation``, and hands the service a :class:`Frame`.

    Unlike the other messages it is a fixed 116-byte little-endian struct, not msgpack: on
    the frame path at 30 Hz every Python step runs on cold caches, and the msgpack encode
    and strict decode cost about 200 us each there, against about 30 us for one
    ``struct`` call (docs/bus.md). Layout: magic ``c1 'FRF'``, u8 schema version, u8
    encoding (index in FRAME_ENCODINGS), u16 width, u16 height, u8 slot, u8 zero, u64 seq,
    f64 stamp, capture_stamp, pan_rad, tilt_rad, u64 generation, u64 ring pid, 16 bytes ring
    token, 32 bytes source (UTF-8, zero-padded). Decoding is as strict as for the others:
    exact size, magic, version, ranges, finite floats, UTF-8 source; anything else raises
    :class:`MessageError`. The ring name is rebuilt from pid and token, so a ref cannot
    name any other file.
    """

    TYPE: ClassVar[str] = "frame_ref"

    header: Header = msgspec.field(default_factory=lambda: Header(0, 0.0, 0.0))
    width: int = 0
    height: int = 0
    encoding: str = "bgr8"
    pan_rad: float = 0.0
    tilt_rad: float = 0.0
    source: str = ""
    ring: str = ""
    slot: int = 0
    generation: int = 0

    @property
    def nbytes(self) -> int:
        return self.width * self.height * FRAME_ENCODINGS[self.encoding]

    def validate(self) -> None:
        h = self.header  # one condition, the message formatted only on failure (see Frame.validate)
        if not (self.encoding in FRAME_ENCODINGS and 0 < self.width <= 4096 and 0 < self.height <= 4096
                and 0 <= self.slot < 64 and 0 < self.generation < 2**63 and not self.generation & 1
                and _finite_numbers(h.stamp, h.capture_stamp, self.pan_rad, self.tilt_rad)):
            raise MessageError(f"frame_ref: a field is out of range (sizes 1-4096, slot 0-63, even generation, "
                               f"finite stamps and angles): {self}")

    def encode(self) -> bytes:
        h = self.header
        ints = (self.width, self.height, self.slot, self.generation, h.seq)
        numbers = (h.stamp, h.capture_stamp, self.pan_rad, self.tilt_rad)
        if not (all(isinstance(v, int) and not isinstance(v, bool) for v in ints)
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in numbers)
                and isinstance(self.source, str) and "\0" not in self.source and isinstance(self.ring, str)):
            raise MessageError(f"frame_ref: sizes, slot, generation and seq must be ints, stamps and angles "
                               f"numbers, source and ring str: {self}")
        self.validate()
        pid, token = _ring_id(self.ring)
        source = self.source.encode()
        if len(source) > 32:  # struct would cut it short silently
            raise MessageError(f"frame_ref.source: {len(source)} bytes, at most 32")
        try:
            return _FRAME_REF.pack(FRAME_REF_MAGIC, SCHEMA_VERSION, _ENCODING_NAMES.index(self.encoding), self.width,
                                   self.height, self.slot, 0, h.seq, *map(float, numbers), self.generation, pid, token,
                                   source)
        except (struct.error, OverflowError) as error:  # seq or a stamp out of range
            raise MessageError(f"frame_ref: cannot encode: {error}") from None

    @classmethod
    def decode(cls, payload) -> "FrameRef":
        if not isinstance(payload, (bytes, bytearray, memoryview)) or len(payload) != _FRAME_REF.size:
            raise MessageError(f"frame_ref: expected {_FRAME_REF.size} bytes")
        (magic, version, encoding, width, height, slot, pad, seq, stamp, capture_stamp, pan, tilt, generation, pid,
         token, source) = _FRAME_REF.unpack(payload)
        if magic != FRAME_REF_MAGIC or version != SCHEMA_VERSION or pad:
            raise MessageError(f"frame_ref: bad magic, schema version {version} or padding")
        if encoding >= len(_ENCODING_NAMES) or not 0 < pid < 10**10:
            raise MessageError(f"frame_ref: bad encoding {encoding} or ring pid {pid}")
        source = source.rstrip(b"\0")
        try:
            source = source.decode()
        except UnicodeDecodeError:
            raise MessageError("frame_ref: source is not UTF-8") from None
        if "\0" in source:
            raise MessageError("frame_ref: a NUL inside the source")
        msg = cls(Header(seq, stamp, capture_stamp), width, height, _ENCODING_NAMES[encoding], pan, tilt, source,
                  _ring_name(pid, token), slot, generation)
        msg.validate()
        return msg

    @classmethod
    def of(cls, frame: Frame, ring: str, slot: int, generation: int) -> "FrameRef":
        return cls(frame.header, frame.width, frame.height, frame.encoding, frame.pan_rad, frame.tilt_rad, frame.source,
                   ring, slot, generation)

    def frame(self, data, intact=None) -> Frame:
        """The frame this refers to, with its pixels ``data`` (validated). ``intact``: for
        ``data`` read in place from the ring, a callable telling whether the slot still holds
        them (``Frame.intact``)."""
        frame = Frame(self.header, self.width, self.height, self.encoding, data, self.pan_rad, self.tilt_rad, self.source)
        frame.validate()
        if intact is not None:
            frame._intact = intact
        return frame
