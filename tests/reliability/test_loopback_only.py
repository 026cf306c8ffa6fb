"""Security default: a bus opened with the default configuration listens on loopback only and
holds no UDP socket (multicast scouting off). The whole `follow sim` process tree is checked the
same way during a fault run (tests/reliability/test_fault_runs.py)."""
import os

from sockets import sockets_of

from shared.bus import Bus, BusConfig


async def test_default_bus_listens_on_loopback_only_and_has_no_udp(hub_endpoint):
    before = {(s.proto, s.port) for s in sockets_of([os.getpid()])}
    hub = Bus.open(BusConfig(robot="sec", connect=[], listen=[hub_endpoint]))
    peer = Bus.open(BusConfig(robot="sec", connect=[hub_endpoint]))  # the defaults a service gets
    try:
        mine = [s for s in sockets_of([os.getpid()]) if (s.proto, s.port) not in before]
        listening = [s for s in mine if s.listening]
        assert any(s.port == int(hub_endpoint.rsplit(":", 1)[1]) for s in listening)
        assert len([s for s in listening if s.proto.startswith("tcp")]) >= 2  # the hub's and the peer's
        assert all(s.loopback for s in listening), listening
        assert not [s for s in mine if s.proto.startswith("udp")], "a UDP socket: scouting is not off"
    finally:
        peer.close()
        hub.close()
