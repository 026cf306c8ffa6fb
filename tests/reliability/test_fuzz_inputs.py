"""Bad input where it enters, fuzzed with hypothesis: the garbage follow sim injects, bus payloads
of every type, the config loader and section builder, ARCOS SIP bodies, the PTU driver's reply
handling (the real driver on a real pty). Each is refused with its own error type, never a crash.
(Message round trips and raw-bytes decoding: tests/shared/test_messages.py; the ARCOS packet reader
through noise: tests/hardware/test_arcos.py.)"""
import asyncio
import math

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from follow import config_schema
from follow.simulation import GARBAGE_TARGETS, garbage_payloads
from services.hardware import arcos, odometry
from services.hardware.emulators import PtuEmulator, PtyEndpoint
from services.hardware.ptu_d46 import PtuD46, PtuError, PtuLinkError
from services.sim.world import SimConfig
from shared import config as configlib
from shared.messages import ALL_MESSAGES, BY_TYPE, SCHEMA_VERSION, MessageError, ServiceStatus, decode_any


@pytest.mark.parametrize("msg_type", [*GARBAGE_TARGETS.values(), ServiceStatus], ids=lambda t: t.TYPE)
def test_every_garbage_payload_is_refused_by_its_receiver(msg_type):
    payloads = garbage_payloads(msg_type)
    assert len(payloads) >= 12
    for payload in payloads:
        with pytest.raises(MessageError):
            msg_type.decode(payload)
        with pytest.raises(MessageError):
            decode_any(payload)


# -- bus payloads: a known message's map with one field replaced by anything msgpack can carry
_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20) | st.binary(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4), max_leaves=12)


@settings(max_examples=300, deadline=None)
@given(msg_type=st.sampled_from(ALL_MESSAGES), data=st.data())
def test_one_bad_field_is_refused_or_decodes_to_a_checked_message(msg_type, data):
    good = msg_type().to_dict()
    field = data.draw(st.sampled_from(sorted(good)), label="field")
    raw = {**good, field: data.draw(_values, label="value")}
    try:
        payload = msgpack.packb(raw, use_bin_type=True)
    except (OverflowError, TypeError, ValueError):
        return
    try:
        msg = msg_type.decode(payload)
    except MessageError:
        return
    # accepted: then it is a well-typed, finite message that encodes again
    assert raw["v"] == SCHEMA_VERSION and BY_TYPE[raw["t"]] is msg_type
    for value in msg.to_dict().values():
        if isinstance(value, float):
            assert math.isfinite(value)
    msg_type.decode(msg.encode())


# -- config files and sections
@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=200))
def test_config_file_text_is_loaded_or_refused(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("cfg") / "robot.toml"
    path.write_text(text)
    try:
        raw = configlib.load_file(path)
    except configlib.ConfigError as error:
        assert str(path) in str(error)
        return
    assert isinstance(raw, dict)
    try:
        config_schema.validate(raw, str(path))
    except configlib.ConfigError:
        pass


_SECTIONS = {**config_schema.section_classes(), "sim": SimConfig}
_toml_values = st.recursive(
    st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=8), inner, max_size=3), max_leaves=8)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(_SECTIONS)), data=st.data())
def test_config_sections_refuse_bad_values_by_key(name, data):
    cls = _SECTIONS[name]
    keys = sorted(configlib.field_names(cls))
    raw = data.draw(st.dictionaries(st.sampled_from(keys) | st.text(max_size=6), _toml_values, max_size=4), label="raw")
    try:
        obj = configlib.section(cls, raw, name)
    except configlib.ConfigError as error:
        assert str(error).startswith(name)
        return
    for key in raw:  # accepted: every given key landed, finite where numeric
        value = getattr(obj, key)
        if isinstance(value, float):
            assert math.isfinite(value)


# -- ARCOS server information packets
@settings(max_examples=500, deadline=None)
@given(body=st.binary(max_size=80))
def test_arcos_sip_bodies_parse_or_raise_packet_error(body):
    try:
        sip = arcos.parse_sip(body)
    except arcos.PacketError:
        return
    state = odometry.sip_state(sip, odometry.Odometer(arcos.params_for("p3at")))
    assert all(math.isfinite(v) for v in (state.x_m, state.y_m, state.theta_rad, state.v_m_s, state.battery_v))


@settings(max_examples=300, deadline=None)
@given(body=st.binary(max_size=40))
def test_arcos_command_and_sync_bodies_decode_or_raise_packet_error(body):
    for parse in (arcos.decode_command, arcos.parse_sync2):
        try:
            parse(body)
        except arcos.PacketError:
            pass


@settings(max_examples=300, deadline=None)
@given(body=st.one_of(st.binary(max_size=120), st.binary(max_size=120).map(lambda b: bytes([arcos.CONFIG_PACKET]) + b)))
def test_arcos_config_bodies_parse_or_raise_packet_error(body):
    try:
        config = arcos.parse_config(body)
    except arcos.PacketError:
        return
    assert 0 <= config.watchdog_ms <= 0xFFFF and config.watchdog_s == config.watchdog_ms / 1000.0


# -- the PTU driver against a unit that answers one command with anything
class _LyingUnit:
    """A PTU-D46 emulator whose reply to the ``lie_at``-th command is replaced by ``reply``."""

    def __init__(self, lie_at: int, reply: bytes):
        self.core = PtuEmulator()
        self.lie_at, self.reply = lie_at, reply
        self.commands = 0
        self._pending = b""

    def feed(self, data: bytes) -> None:
        before = self.core.poll_output()
        self.core.feed(data)
        out = self.core.poll_output()
        for byte in data:
            if byte == 0x20:
                self.commands += 1
                if self.commands == self.lie_at:
                    out = self.reply
        self._pending += before + out

    def advance(self, dt_s: float) -> None:
        self.core.advance(dt_s)

    def poll_output(self) -> bytes:
        out, self._pending = self._pending + self.core.poll_output(), b""
        return out


_replies = st.one_of(st.binary(max_size=60), st.sampled_from(
    [b"* 99999999999999999999\r\n", b"* nan\r\n", b"* -inf\r\n", b"* 0\r\n", b"! Illegal command\r\n",
     b"*\r\n", b"\xff\xfe*\r\n", b"* 1e400\r\n", b"!* 5\r\n", b"*" * 2000]))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(lie_at=st.integers(1, 16), reply=_replies)
def test_ptu_driver_refuses_what_a_lying_unit_says(tmp_path, lie_at, reply):
    async def scenario():
        unit = _LyingUnit(lie_at, reply)
        link = str(tmp_path / f"ptu-{lie_at}")
        async with PtyEndpoint(unit, link):
            ptu = PtuD46(link, timeout_s=0.3)
            try:
                await ptu.open()
                pan, tilt = await ptu.get_position()
                assert math.isfinite(pan) and math.isfinite(tilt)
                for axis in (ptu.pan, ptu.tilt):
                    assert axis.resolution_arcsec > 0 and axis.min_counts < axis.max_counts
            except (PtuError, PtuLinkError):
                pass
            finally:
                await ptu.close()

    asyncio.run(scenario())
