"""The bus codec: message Structs (msgspec) encoded as msgpack maps and decoded strictly.

Wire format (schema version 1, unchanged from the hand-written codec it replaced): a
msgpack map ``{"v": 1, "t": <type>, "header": [seq, stamp, capture_stamp], <field>: ...}``
with every field of the message, in declaration order.

Decoding is strict: anything that is not exactly a message of the expected type and
schema version, with every field present, of the right type, finite and in range, raises
:class:`MessageError`; services catch it, count it and drop the payload. msgspec checks
the types, lengths and single-field ranges (``Annotated[..., msgspec.Meta(...)]`` on the
fields; :data:`Finite` for floats). What it cannot say is left to two small steps here:
a message's fields have defaults (so that code can build one field by field) while a
payload must carry them all, so each message decodes through a generated *wire* Struct
with no defaults; and checks across fields (``detected`` needs ``tz > 0``, a frame's byte
count) are each message's ``validate()``. Encoding runs the receiver's decode on the
payload: the sender obeys the same rules.
"""
from __future__ import annotations

import re
import sys
from typing import Annotated, Any, ClassVar, Literal

import msgspec

SCHEMA_VERSION = 1

#: Largest payload accepted for any message (a 1280x960 BGR frame fits).
MAX_PAYLOAD_BYTES = 4 * 1024 * 1024
#: Largest payload accepted for messages that are not frames.
MAX_SMALL_PAYLOAD_BYTES = 64 * 1024

#: A finite float: nan and both infinities fail one of the two bounds.
Finite = Annotated[float, msgspec.Meta(ge=-sys.float_info.max, le=sys.float_info.max)]
_FINITE_BOUND = repr(sys.float_info.max)  # how msgspec prints the bound it failed


class MessageError(ValueError):
    """A payload that is not a valid message of the expected type."""


class Header(msgspec.Struct, array_like=True):
    """``seq`` (per publisher), ``stamp`` (wall-clock ``time.time()`` when the message was
    made) and ``capture_stamp`` (the capture time of the frame it descends from); on the
    wire ``[seq, stamp, capture_stamp]``, all three required."""

    seq: int
    stamp: Finite
    capture_stamp: Finite


def _empty_header() -> Header:
    return Header(0, 0.0, 0.0)


def _enc_hook(obj: Any) -> Any:
    """numpy float64 is a float and goes as one (as before msgspec); other foreign types are refused."""
    if isinstance(obj, float):
        return float(obj)
    raise TypeError(f"cannot encode a {type(obj).__name__}")


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_enc_hook)


class Message(msgspec.Struct):
    """Base of all messages. Subclasses set ``TYPE`` and add fields (with defaults) after ``header``."""

    TYPE: ClassVar[str] = "message"
    MAX_BYTES: ClassVar[int] = MAX_SMALL_PAYLOAD_BYTES

    header: Header = msgspec.field(default_factory=_empty_header)

    def validate(self) -> None:
        """Checks across fields, beyond what the field types say; raise MessageError."""

    def to_dict(self) -> dict:
        """The wire map as plain values (``header`` as a list): for tools and tests that forge payloads."""
        out: dict[str, Any] = {"v": SCHEMA_VERSION, "t": self.TYPE}
        for name in self.__struct_fields__:
            value = getattr(self, name)
            out[name] = [value.seq, value.stamp, value.capture_stamp] if name == "header" else value
        return out

    def encode(self) -> bytes:
        wire, _ = _wire(type(self))
        try:
            payload = _ENCODER.encode(wire(SCHEMA_VERSION, self.TYPE, *msgspec.structs.astuple(self)))
        except (OverflowError, TypeError, ValueError) as error:
            raise MessageError(f"{self.TYPE}: cannot encode: {error}") from None
        type(self).decode(payload)  # the sender obeys the same rules as the receiver
        return payload

    @classmethod
    def decode(cls, payload: bytes | bytearray | memoryview):
        """Strictly decode ``payload`` as a ``cls`` message, or raise MessageError."""
        if not isinstance(payload, (bytes, bytearray, memoryview)):
            raise MessageError(f"payload is {type(payload).__name__}, not bytes")
        if len(payload) > cls.MAX_BYTES:
            raise MessageError(f"{cls.TYPE}: payload of {len(payload)} bytes exceeds {cls.MAX_BYTES}")
        _, decoder = _wire(cls)
        try:
            wire = decoder.decode(payload)
        except msgspec.DecodeError as error:  # ValidationError is one
            raise refusal(cls.TYPE, error) from None
        msg = cls(*msgspec.structs.astuple(wire)[2:])
        msg.validate()
        return msg


_WIRES: dict[type, tuple[type, msgspec.msgpack.Decoder]] = {}


def _wire(cls: type[Message]) -> tuple[type, msgspec.msgpack.Decoder]:
    """The wire Struct of ``cls`` (``v``, ``t``, then its fields, none with a default,
    unknown fields refused) and its decoder; made once per message type."""
    found = _WIRES.get(cls)
    if found is None:
        fields = [("v", Literal[SCHEMA_VERSION]), ("t", Literal[cls.TYPE])]
        fields += [(f.name, f.type) for f in msgspec.structs.fields(cls)]
        wire = msgspec.defstruct(f"{cls.__name__}Wire", fields, forbid_unknown_fields=True, module=__name__)
        found = _WIRES[cls] = (wire, msgspec.msgpack.Decoder(wire))
    return found


_AT = re.compile(r"^(?P<text>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.S)


def refusal(mtype: str, error: Exception) -> MessageError:
    """msgspec's error in this codec's words, naming the field: ``pose.tz: not finite``."""
    parsed = _AT.match(str(error))
    text, path = parsed["text"], parsed["path"] or ""
    if not isinstance(error, msgspec.ValidationError):
        return MessageError(f"{mtype}: not msgpack: {text}")
    if path == ".v":
        return MessageError(f"{mtype}: schema version: {text}, expected {SCHEMA_VERSION}")
    if path == ".t":
        return MessageError(f"expected a {mtype} message: {text}")
    words = text.replace("`", "")
    missing = re.match(r"Object missing required field (\S+)", words)
    unknown = re.match(r"Object contains unknown field (\S+)", words)
    if missing:
        return MessageError(f"{mtype}{path}: missing field {missing[1]!r}")
    if unknown:
        return MessageError(f"{mtype}{path}: unknown fields (first: {unknown[1]!r})")
    if _FINITE_BOUND in text:
        return MessageError(f"{mtype}{path}: not finite")
    return MessageError(f"{mtype}{path}: {words[:1].lower()}{words[1:]}")


class _Envelope(msgspec.Struct):
    t: str = ""


_ENVELOPE = msgspec.msgpack.Decoder(_Envelope)


def message_type(payload: bytes | bytearray | memoryview) -> str:
    """The ``t`` of a payload that is a msgpack map ("" when it has none); MessageError if not msgpack."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        return _ENVELOPE.decode(payload).t
    except msgspec.DecodeError as error:
        raise MessageError(f"not a message map: {error}") from None
