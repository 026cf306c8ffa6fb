"""Schema round trips (hypothesis) and strict refusal of malformed payloads."""
import math
import typing

import msgpack
import msgspec
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from shared import messages as m

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _strategy(hint):
    """Values of annotation ``hint`` that its msgspec constraints allow (ranges, lengths, choices)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is typing.Annotated:
        meta = next(a for a in args[1:] if isinstance(a, msgspec.Meta))
        if args[0] is float:
            low = meta.gt if meta.gt is not None else (-1e300 if meta.ge is None else meta.ge)
            high = 1e300 if meta.le is None else meta.le
            return st.floats(min_value=max(low, -1e300), max_value=min(high, 1e300), exclude_min=meta.gt is not None)
        if args[0] is int:
            return st.integers(min_value=meta.ge, max_value=2**63 - 1)
        inner = typing.get_args(args[0])[0]
        return st.lists(_strategy(inner), min_size=meta.min_length or 0, max_size=meta.max_length)
    if origin is typing.Literal:
        return st.sampled_from(args)
    if hint is bool:
        return st.booleans()
    if hint is int:
        return st.integers(min_value=-(2**63), max_value=2**63 - 1)
    if hint is float:
        return finite
    if hint is str:
        return st.text(max_size=20)
    if hint is bytes:
        return st.binary(max_size=64)
    if origin is list:
        return st.lists(_strategy(args[0]), max_size=8)
    if origin is dict:
        return st.dictionaries(st.text(max_size=8), _strategy(args[1]), max_size=5)
    raise AssertionError(hint)


def message_strategy(cls):
    fields = {f.name: _strategy(f.type) for f in msgspec.structs.fields(cls) if f.name != "header"}
    head = st.builds(m.Header, st.integers(0, 2**62), finite, finite)
    return st.builds(cls, header=head, **fields)


def _valid(msg) -> bool:
    try:
        msg.validate()
        return True
    except m.MessageError:
        return False


@pytest.mark.parametrize("cls", [c for c in m.ALL_MESSAGES if c is not m.Frame])
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_round_trip(cls, data):
    msg = data.draw(message_strategy(cls))
    if not _valid(msg):
        with pytest.raises(m.MessageError):
            msg.encode()
        return
    back = cls.decode(msg.encode())
    assert back == msg
    assert m.decode_any(msg.encode()) == msg


@settings(max_examples=30, deadline=None)
@given(w=st.integers(1, 64), h=st.integers(1, 48), mono=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_frame_round_trip(w, h, mono, seed):
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (h, w) if mono else (h, w, 3), dtype=np.uint8)
    frame = m.Frame.from_image(image, m.header(3), pan_rad=0.1, tilt_rad=-0.2, source="test")
    back = m.Frame.decode(frame.encode())
    assert np.array_equal(back.image(), image)
    assert back.pan_rad == 0.1 and back.encoding == ("mono8" if mono else "bgr8")


@settings(max_examples=300, deadline=None)
@given(payload=st.binary(max_size=512))
def test_random_bytes_never_escape_as_other_errors(payload):
    for cls in m.ALL_MESSAGES:
        try:
            cls.decode(payload)
        except m.MessageError:
            pass


@settings(max_examples=200, deadline=None)
@given(raw=st.dictionaries(st.sampled_from(["v", "t", "header", "tz", "detected", "roi", "x"]),
                           st.one_of(st.integers(-(2**63), 2**64 - 1), st.floats(), st.text(max_size=5), st.none(),
                                     st.lists(st.integers(-(2**63), 2**63 - 1), max_size=4)), max_size=7))
def test_random_maps_are_refused_cleanly(raw):
    try:
        m.PoseMeasurement.decode(msgpack.packb(raw))
    except m.MessageError:
        pass


def _raw(msg) -> dict:
    return msgpack.unpackb(msg.encode())


@pytest.mark.parametrize("mutate, why", [
    (lambda d: d.update(v=2), "schema version"),
    (lambda d: d.update(t="state"), "expected a pose"),
    (lambda d: d.pop("tz"), "missing field"),
    (lambda d: d.update(extra=1), "unknown fields"),
    (lambda d: d.update(tz="1.0"), "expected float"),
    (lambda d: d.update(tz=math.nan), "not finite"),
    (lambda d: d.update(tz=math.inf), "not finite"),
    (lambda d: d.update(inliers=True), "expected int"),
    (lambda d: d.update(detected=1), "expected bool"),
    (lambda d: d.update(header=[1, 2]), "header"),
    (lambda d: d.update(roi=[1, 2, 3]), "roi"),
    (lambda d: d.update(tz=-1.0), "in front of the camera"),
    (lambda d: d.update(weight=1.5), "weight"),
])
def test_pose_refusals_name_the_problem(mutate, why):
    raw = _raw(m.PoseMeasurement(m.header(1), detected=True, tz=1.0))
    mutate(raw)
    with pytest.raises(m.MessageError, match=why):
        m.PoseMeasurement.decode(msgpack.packb(raw))


def test_frame_with_wrong_byte_count_is_refused():
    frame = m.Frame.from_image(np.zeros((4, 4, 3), np.uint8), m.header(1))
    raw = _raw(frame)
    raw["data"] = raw["data"][:-1]
    with pytest.raises(m.MessageError, match="bytes for 4x4"):
        m.Frame.decode(msgpack.packb(raw))
    raw["data"] = b"\0" * 48
    raw["encoding"] = "rgb16"
    with pytest.raises(m.MessageError, match="encoding"):
        m.Frame.decode(msgpack.packb(raw))


def test_non_finite_values_cannot_be_sent():
    with pytest.raises(m.MessageError, match="not finite"):
        m.VelocityCommand(m.header(1), v_m_s=math.nan).encode()


def test_the_wire_format_is_the_map_of_schema_version_1():
    """Byte for byte what the hand-written codec before msgspec sent (docs/bus.md)."""
    msg = m.VelocityCommand(m.Header(7, 10.5, 10.25), v_m_s=0.5, omega_rad_s=-0.25, reason="track", law="hybrid")
    assert msg.encode() == msgpack.packb({"v": 1, "t": "cmd_vel", "header": [7, 10.5, 10.25], "v_m_s": 0.5,
                                          "omega_rad_s": -0.25, "reason": "track", "law": "hybrid"}, use_bin_type=True)


def test_numpy_float64_is_a_float_and_other_numpy_scalars_are_refused():
    sent = m.VelocityCommand(m.header(1), v_m_s=np.float64(0.5))
    assert m.VelocityCommand.decode(sent.encode()).v_m_s == 0.5
    for value in (np.float32(0.5), np.int64(1)):
        with pytest.raises(m.MessageError, match="cannot encode"):
            m.VelocityCommand(m.header(1), v_m_s=value).encode()
