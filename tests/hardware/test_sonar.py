"""services/hardware/sonar.py: SIP sonar readings from byte vectors, the P3-AT ring, the latest ranges."""
import math

import pytest

from services.hardware import arcos, sonar
from shared.messages import MessageError, Sonar, header

#: A standard SIP body written out by hand (protocols.md offsets, from the packet start):
#: type 0x32 | XPOS YPOS THPOS L R (all 0) | battery 0x7F | stall/bumpers 0 | CONTROL 0 |
#: FLAGS 0x0001 | compass 0 | sonar count 2 | (3, 500 mm) | (12, 5000 mm)
SIP_BODY_HEX = "32 0000 0000 0000 0000 0000 7F 0000 0000 0100 00 02 03F401 0C8813"


def test_sonar_readings_decode_from_a_hand_written_sip():
    packet = arcos.frame(bytes.fromhex(SIP_BODY_HEX))
    assert packet[22] == 2  # the count byte at offset 22 from the packet start
    assert packet[23:26] == bytes([3, 0xF4, 0x01])  # number, range u16 little-endian
    [body] = arcos.PacketReader(arcos.server_body_fault).feed(packet)
    sip = arcos.parse_sip(body)
    assert sip.sonars == [(3, 500), (12, 5000)]
    assert sonar.readings_m(sip.sonars, arcos.params_for("p3at").range_conv) == [(3, 0.5), (12, 5.0)]


def test_a_sip_claiming_more_readings_than_it_holds_is_refused():
    body = bytearray.fromhex(SIP_BODY_HEX)
    body[19] = 3  # three claimed, two present
    assert arcos.server_body_fault(bytes(body)) is not None
    with pytest.raises(arcos.PacketError):
        arcos.parse_sip(bytes(body))


def test_the_p3at_ring_is_8_front_and_8_rear_as_params_p3at_says():
    ring = sonar.P3AT_RING
    assert len(ring) == 16
    assert all(t.x_m > 0 for t in ring[:8]) and all(t.x_m < 0 for t in ring[8:])
    assert math.degrees(ring[0].heading_rad) == pytest.approx(90) and math.degrees(ring[7].heading_rad) == pytest.approx(-90)
    assert (ring[3].x_m, ring[3].y_m, math.degrees(ring[3].heading_rad)) == pytest.approx((0.245, 0.027, 10))
    assert math.degrees(ring[11].heading_rad) == pytest.approx(-170) and math.degrees(ring[12].heading_rad) == pytest.approx(170)
    # left-right mirror symmetry of the ring (y -> -y, heading -> -heading)
    for i, j in zip(range(8), range(7, -1, -1)):
        assert (ring[i].x_m, ring[i].y_m, ring[i].heading_rad) == pytest.approx((ring[j].x_m, -ring[j].y_m, -ring[j].heading_rad))


def test_the_ring_keeps_each_transducers_latest_range_and_its_age():
    ring = sonar.SonarRing()
    ring.start(10.0)
    assert ring.ranges_m == [sonar.P3AT_SONAR_MAX_RANGE_M] * 16
    assert ring.update([(3, 0.5), (12, 5.0)], 10.1) == 0
    assert ring.update([(4, 0.0), (16, 1.0), (200, 1.0)], 10.3) == 2  # 0 = no echo; 16, 200 not on a P3-AT
    assert ring.ranges_m[3] == 0.5 and ring.ranges_m[12] == sonar.P3AT_SONAR_MAX_RANGE_M  # beyond reach: the cap
    assert ring.ranges_m[4] == sonar.P3AT_SONAR_MAX_RANGE_M
    ages = ring.ages_s(10.5)
    assert ages[3] == pytest.approx(0.4) and ages[4] == pytest.approx(0.2) and ages[0] == pytest.approx(0.5)
    assert ring.readings == 3 and ring.refused == 2
    assert ring.capped(float("nan")) == ring.capped(float("inf")) == ring.capped(-1.0) == ring.max_range_m


def test_the_sonar_message_round_trips_and_refuses_what_cannot_be():
    ring = sonar.P3AT_RING
    msg = Sonar(header(0), max_range_m=4.335, ranges_m=[1.0] * 16, ages_s=[0.1] * 16,
                x_m=[t.x_m for t in ring], y_m=[t.y_m for t in ring], heading_rad=[t.heading_rad for t in ring])
    assert Sonar.decode(msg.encode()) == msg
    for bad in (dict(ranges_m=[1.0] * 15), dict(ranges_m=[5.0] * 16), dict(ranges_m=[float("nan")] * 16),
                dict(ranges_m=[-0.1] * 16), dict(ages_s=[float("inf")] * 16)):
        raw = msg.to_dict() | bad
        with pytest.raises(MessageError):
            Sonar(msg.header, **{k: v for k, v in raw.items() if k not in ("v", "t", "header")}).encode()
