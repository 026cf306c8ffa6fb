"""ARCOS framing, checksum, commands and SIPs: byte-exact against the worked examples."""
import math

import pytest
from hypothesis import example, given, settings, strategies as st

from services.hardware import arcos, odometry
from services.hardware.emulators import PioneerEmulator


def test_worked_examples_byte_exact():
    assert arcos.command(arcos.ENABLE, 1) == bytes.fromhex("FA FB 06 04 3B 01 00 05 3B")
    assert arcos.command(arcos.VEL, 300) == bytes.fromhex("FA FB 06 0B 3B 2C 01 37 3C")
    assert arcos.command(arcos.SYNC0) == bytes.fromhex("FA FB 03 00 00 00")


def test_checksum_even_and_odd_bodies():
    # even: 0x0B3B + 0x2C01 = 0x373C ; odd: pairs then XOR of the last byte
    assert arcos.checksum(bytes([0x0B, 0x3B, 0x2C, 0x01])) == 0x373C
    assert arcos.checksum(bytes([0x04, 0x3B, 0x01])) == 0x043B ^ 0x01
    # the sum is masked to 16 bits
    assert arcos.checksum(b"\xff\xff\xff\xff") == 0xFFFE


def test_argument_types():
    assert arcos.command(arcos.VEL, -300)[3:7] == bytes([0x0B, 0x1B, 0x2C, 0x01])
    assert arcos.command(arcos.RVEL, 0)[4] == 0x3B
    packet = arcos.command(0x10, "hi")
    assert packet[3:8] == bytes([0x10, 0x2B, 2]) + b"hi"
    assert arcos.decode_command(packet[3:-2]) == (0x10, b"hi")
    assert arcos.decode_command(arcos.command(arcos.VEL, -1234)[3:-2]) == (arcos.VEL, -1234)
    assert arcos.decode_command(arcos.command(arcos.PULSE)[3:-2]) == (arcos.PULSE, None)
    with pytest.raises(ValueError):
        arcos.command(arcos.VEL, 70000)
    with pytest.raises(arcos.PacketError):
        arcos.decode_command(bytes([arcos.VEL, 0x3B, 0x01]))  # truncated integer
    with pytest.raises(arcos.PacketError):
        arcos.decode_command(bytes([arcos.VEL, 0x99, 0, 0]))  # unknown argument type


def test_vel2_packs_left_high_right_low():
    packet = arcos.vel2_command(10, -5)
    assert packet[3:5] == bytes([arcos.VEL2, 0x3B])
    number, packed = arcos.decode_command(packet[3:-2])
    assert packed == (10 << 8) | (0xFB)
    assert arcos.split_vel2(packed) == (10, -5)


def test_velocity_commands_convert_si_to_mm_s_and_deg_s():
    data = arcos.velocity_commands(0.3, math.radians(-15.0))
    assert data == arcos.command(arcos.VEL, 300) + arcos.command(arcos.RVEL, -15)


def _config() -> arcos.RobotConfig:
    return PioneerEmulator().robot_config()


def _sip(**kw) -> arcos.RawSip:
    base = dict(moving=True, xpos=1234, ypos=0x7FF0, thpos=1024, left_vel=-250, right_vel=310, battery_decivolts=127,
                stall_bumpers=0x0100 | (0b10101 << 9) | 0x0001 | (0b11 << 1), control=1000, flags=0x0021, compass=45,
                sonars=[(0, 500), (7, 4000)])
    base.update(kw)
    return arcos.RawSip(**base)


def test_sip_round_trip_every_field():
    raw = _sip(battery_x10=128, rotvel_deci_deg_s=-123, fault_flags=0x0004)
    packet = arcos.build_sip(raw)
    [body] = arcos.PacketReader(arcos.server_body_fault).feed(packet)
    # offsets from the packet start, as protocols.md gives them
    assert packet[3] == arcos.SIP_MOVING
    assert int.from_bytes(packet[4:6], "little") == 1234
    assert int.from_bytes(packet[14:15], "little") == 127
    assert int.from_bytes(packet[19:21], "little") == 0x0021
    assert packet[22] == 2
    parsed = arcos.parse_sip(body)
    assert parsed == raw
    assert parsed.left_stall and parsed.right_stall
    assert parsed.rear_bumpers == 0b11 and parsed.front_bumpers == 0b10101
    assert parsed.motors_enabled and parsed.estop

    state = odometry.sip_state(parsed, odometry.Odometer(arcos.params_for("p3at")))
    assert state.x_m == pytest.approx(1234 * 0.465 / 1000)
    assert state.y_m == pytest.approx((0x7FF0 - 0x8000) * 0.465 / 1000)  # first reading is signed
    assert state.theta_rad == pytest.approx(-math.pi / 2 + math.pi)  # 1024 units = 90 deg
    assert state.left_m_s == pytest.approx(-0.25) and state.right_m_s == pytest.approx(0.31)
    assert state.v_m_s == pytest.approx(0.03)
    assert state.omega_rad_s == pytest.approx(math.radians(-12.3))  # optional rotvel field wins
    assert state.battery_v == pytest.approx(12.8)  # optional battery x10 wins
    assert state.stalled and state.estop and state.motors_enabled and state.moving
    assert state.bumpers == (0b10101 << 8) | 0b11


def test_sip_without_optional_fields_uses_diffconv_and_u8_battery():
    raw = _sip(moving=False, sonars=[])
    parsed = arcos.parse_sip(arcos.PacketReader(arcos.server_body_fault).feed(arcos.build_sip(raw))[0])
    assert parsed.rotvel_deci_deg_s is None and not parsed.moving
    state = odometry.sip_state(parsed, odometry.Odometer(arcos.params_for("p3at")))
    assert state.omega_rad_s == pytest.approx((310 - -250) / 2 * 0.0034)
    assert state.battery_v == pytest.approx(12.7)


def test_malformed_sips_are_refused():
    good = arcos.PacketReader(arcos.server_body_fault).feed(arcos.build_sip(_sip()))[0]
    with pytest.raises(arcos.PacketError):
        arcos.parse_sip(good[:15])  # too short
    with pytest.raises(arcos.PacketError):
        arcos.parse_sip(good[:-3])  # sonar count larger than the data
    with pytest.raises(arcos.PacketError):
        arcos.parse_sip(b"\x20" + good[1:])  # not a SIP type


def test_distconv_follows_the_subclass():
    assert arcos.params_for("p3at").dist_conv == 0.465
    assert arcos.params_for("P3AT-SH").dist_conv == 1.0
    with pytest.raises(KeyError):
        arcos.params_for("p3dx")


def test_sync2_strings():
    body = arcos.PacketReader(arcos.server_body_fault).feed(arcos.sync2_reply("bob", "Pioneer", "p3at"))[0]
    assert arcos.parse_sync2(body) == ("bob", "Pioneer", "p3at")
    with pytest.raises(arcos.PacketError):
        arcos.parse_sync2(b"\x02bob\x00Pioneer")


def test_reader_counts_bad_checksum_and_bad_length():
    reader = arcos.PacketReader(arcos.command_body_fault)
    bad = bytearray(arcos.command(arcos.VEL, 300))
    bad[-1] ^= 0xFF
    good = arcos.command(arcos.RVEL, 5)
    out = reader.feed(bytes(bad) + b"\xFA\xFB\x01" + b"\xFA\xFB\xF0" + good)
    assert out == [good[3:-2]]
    assert reader.rejected_by_reason == {"checksum": 1, "length": 2}
    assert reader.rejected == 3


def test_reader_truncated_packet_does_not_hide_the_next():
    reader = arcos.PacketReader(arcos.server_body_fault)
    sip = arcos.build_sip(_sip())
    echo = arcos.frame(bytes([arcos.SYNC1]))
    # The truncated SIP's LEN claims bytes that belong to the packets after it: the reader
    # holds them until the claim is complete (more SIPs arrive), sees the checksum fail,
    # and finds the packets inside the claimed span.
    out = reader.feed(sip[:12] + echo + arcos.frame(b"\x00"))
    out += reader.feed(sip + sip)
    assert out[:2] == [b"\x01", b"\x00"]
    assert out[2:] == [sip[3:-2]] * 2
    assert reader.rejected_by_reason == {"checksum": 1}


def test_reader_byte_by_byte():
    robot = arcos.PacketReader(arcos.server_body_fault)
    host = arcos.PacketReader(arcos.command_body_fault)
    out = []
    for b in arcos.build_sip(_sip()) + arcos.frame(b"\x00") + arcos.sync2_reply("a", "b", "p3at"):
        out += robot.feed(bytes([b]))
    for b in arcos.command(arcos.VEL, 300) + arcos.command(arcos.SYNC0) + arcos.command(0x10, "hi"):
        out += host.feed(bytes([b]))
    assert len(out) == 6 and robot.rejected == host.rejected == 0


#: the falsifying example CI met (issue 16): noise FA FB 03 FA 00 in front of a packet that
#: starts with FA forms a checksum-valid one-byte packet [FA] (its checksum is 00 FA), which
#: swallowed the next packet's first byte
FA_NOISE = b"\xFA\xFB\x03\xFA\x00"


def test_one_byte_fa_noise_is_refused_as_a_body_no_peer_sends():
    for fault, packet in ((arcos.server_body_fault, arcos.build_sip(_sip())), (arcos.command_body_fault, arcos.command(arcos.VEL, 300))):
        reader = arcos.PacketReader(fault)
        assert reader.feed(FA_NOISE + packet) == [packet[3:-2]]
        assert reader.rejected_by_reason == {"body": 1}


def test_server_body_fault_accepts_what_a_robot_sends_and_refuses_the_rest():
    accepted = [b"\x00", b"\x01", arcos.sync2_reply("a", "b", "p3at")[3:-2], arcos.build_sip(_sip())[3:-2],
                arcos.build_config(_config())[3:-2], bytes([arcos.ENCODER_PACKET, 1, 2]), bytes([arcos.IO_PACKET])]
    assert [arcos.server_body_fault(b) for b in accepted] == [None] * len(accepted)
    sip = arcos.build_sip(_sip())[3:-2]
    refused = [b"\xFA", b"\x00\x00", b"\x02abc\x00", bytes([0x31]) + sip[1:], sip[:19], sip[:-1], b""]
    assert all(arcos.server_body_fault(b) for b in refused)


def test_command_body_fault_checks_argument_type_and_length():
    accepted = [arcos.command(n)[3:-2] for n in sorted(arcos.NO_ARGUMENT)]
    accepted += [arcos.command(arcos.VEL, -3)[3:-2], arcos.command(7, "abc")[3:-2], arcos.command(7, "")[3:-2],
                 arcos.vel2_command(3, -3)[3:-2]]
    assert [arcos.command_body_fault(b) for b in accepted] == [None] * len(accepted)
    refused = [b"\xFA", bytes([arcos.VEL]), bytes([arcos.VEL, 0x3B, 1]), bytes([arcos.VEL, 0x3B, 1, 0, 0]),
               bytes([arcos.VEL, 0x99, 1, 0]), bytes([7, 0x2B, 3]) + b"ab", bytes([7, 0x2B, 1]) + b"ab", b""]
    assert all(arcos.command_body_fault(b) for b in refused)
    for body in refused:
        with pytest.raises(arcos.PacketError):
            arcos.decode_command(body)


def _impostors(stream: bytes, starts: list[int], body_fault) -> set[int]:
    """Starts of the valid packets that noise may honestly hide: those overlapped by a
    checksum-valid body the peer could send that begins before them (at a position that is
    not a valid packet's start). Such a forgery needs noise to match a 16-bit checksum and
    the body rules; the reader cannot tell it from a packet, and what it covers is lost."""
    real = set(starts)
    hidden: set[int] = set()
    for i in range(len(stream) - 2):
        if i in real or stream[i : i + 2] != arcos.HEADER:
            continue
        length = stream[i + 2]
        end = i + 3 + length
        if not arcos.MIN_LEN <= length <= arcos.MAX_LEN or end > len(stream):
            continue
        body = stream[i + 3 : end - 2]
        if int.from_bytes(stream[end - 2 : end], "big") != arcos.checksum(body) or body_fault(body) is not None:
            continue
        hidden.update(p for p in starts if i < p < end)
    return hidden


def _feed_in_chunks(reader, stream: bytes, chunk: int) -> list[bytes]:
    out = []
    for i in range(0, len(stream), chunk):
        out += reader.feed(bytes(stream[i : i + chunk]))
    return out


def _check_noise_loses_no_valid_packet(packets, noises, chunk, body_fault):
    stream = bytearray(noises[0])
    starts = []
    for i, packet in enumerate(packets):
        starts.append(len(stream))
        stream += packet + noises[i + 1]
    stream += b"\xFA\xFB" + bytes([arcos.MAX_LEN]) + bytes(arcos.MAX_LEN)  # complete a dangling claim
    out = _feed_in_chunks(arcos.PacketReader(body_fault), bytes(stream), chunk)
    hidden = _impostors(bytes(stream), starts, body_fault)
    wanted = [p[3:-2] for p, start in zip(packets, starts) if start not in hidden]
    it = iter(out)
    assert all(any(got == w for got in it) for w in wanted), (wanted, out)
    return hidden


def _robot_packet():
    return st.one_of(
        st.builds(lambda raw, n: arcos.build_sip(_sip(xpos=raw, sonars=[(i, 100 * i) for i in range(n)])),
                  st.integers(0, 0x7FFF), st.integers(0, 16)),
        st.sampled_from([arcos.frame(b"\x00"), arcos.frame(b"\x01"), arcos.sync2_reply("r", "Pioneer", "p3at"),
                         arcos.build_config(_config())]),
    )


def _client_packet():
    return st.one_of(
        st.builds(lambda n, v: arcos.command(n, v), st.integers(0, 255), st.integers(-65535, 65535)),
        st.builds(lambda n, text: arcos.command(n, text), st.integers(0, 255), st.text("abcFA", max_size=8)),
        st.builds(lambda n: arcos.command(n), st.sampled_from(sorted(arcos.NO_ARGUMENT))),
    )


_noise = st.binary(max_size=60) | st.lists(st.sampled_from([0xFA, 0xFB, 0x03, 0x00, 0xC8, 0x33]), max_size=40).map(bytes)
_noises = st.lists(_noise, min_size=9, max_size=9)


@settings(max_examples=200, deadline=None)
@given(packets=st.lists(_robot_packet(), min_size=1, max_size=8), noises=_noises, chunk=st.integers(1, 64))
@example(packets=[arcos.frame(b"\x00")], noises=[FA_NOISE] + [b""] * 8, chunk=64)
def test_noise_between_robot_packets_loses_no_valid_packet(packets, noises, chunk):
    """Hypothesis puts noise (random bytes, and header-like byte soup) before, between and
    after what a robot sends and feeds the stream in arbitrary chunk sizes: every valid
    packet comes out, in order, except one that noise covers with a forged packet a robot
    could send (see :func:`_impostors`; the pinned example was one before bodies were
    checked, and is none now). Extra packets formed by noise may appear."""
    hidden = _check_noise_loses_no_valid_packet(packets, noises, chunk, arcos.server_body_fault)
    if noises[0] == FA_NOISE:
        assert not hidden


@settings(max_examples=200, deadline=None)
@given(packets=st.lists(_client_packet(), min_size=1, max_size=8), noises=_noises, chunk=st.integers(1, 64))
@example(packets=[arcos.command(arcos.PULSE)], noises=[FA_NOISE] + [b""] * 8, chunk=64)
def test_noise_between_client_commands_loses_no_valid_packet(packets, noises, chunk):
    """The same for what a client sends (the emulator's reader). A forgery is easier here
    (any command number takes an integer argument), and still needs the checksum to match."""
    hidden = _check_noise_loses_no_valid_packet(packets, noises, chunk, arcos.command_body_fault)
    if noises[0] == FA_NOISE:
        assert not hidden
