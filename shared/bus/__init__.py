"""The Zenoh bus: session and config, latest-value slots, frame transport (one module each).

Security defaults (see README, threat model): peer mode, listening on 127.0.0.1
only, multicast scouting off. A robot or a fleet overrides endpoints from the
``[bus]`` config section or the ``FOLLOW_ZENOH_*`` environment variables.

Topology: one process listens on the hub endpoint (``tcp/127.0.0.1:7447`` by
default: the supervisor of ``follow sim``/``follow run``, or the ``follow-bus``
systemd unit); every service listens on a random loopback port and connects to
the hub. Zenoh's gossip then links the peers directly. A peer started before the
hub keeps retrying, so start order does not matter.

Zenoh calls subscriber callbacks on its own threads. :class:`Bus` decodes the
payload there (cheap, and a malformed payload is rejected before it costs the
loop anything) and hands the message to the asyncio loop with
``loop.call_soon_threadsafe``. Decoding failures raise no further: they are
counted in :attr:`Bus.rejected` and logged (rate-limited).

Frames (``publisher(key, shared_memory=True)``) between processes of one host do not
travel through Zenoh: the pixels go into the publisher's shared-memory ring
(:mod:`shared.frame_ring`; written there directly through :meth:`Publisher.loan_frame`, or
copied in by ``put``) and the key carries a 116-byte :class:`~shared.frame_ref.FrameRef`; a
subscriber's callback copies the pixels out (refusing a slot that was rewritten meanwhile),
or with ``copy=False`` hands the service a view of the slot whose ``frame.intact()`` it
checks after reading. Peers that
cannot open the ring (another host) get whole frames on :func:`full_frames_key`; raw
subscribers (recorders, monitors) get whole frames' payloads. Measurements and the
reasons for this design: docs/bus.md.

Modules: :mod:`shared.bus.session` (:class:`BusConfig`, opening Zenoh, :class:`Bus`),
:mod:`shared.bus.latest` (:class:`Latest`), :mod:`shared.bus.frames` (frame publishers,
loans, descriptors resolved into frames, whole frames for remote peers).
"""
from shared.bus.frames import SLOT_WAIT_S, FrameLoan, Publisher, full_frames_key
from shared.bus.latest import Latest
from shared.bus.session import DEFAULT_HUB, Bus, BusConfig, open_session, zenoh_config

__all__ = ["DEFAULT_HUB", "SLOT_WAIT_S", "Bus", "BusConfig", "FrameLoan", "Latest", "Publisher", "full_frames_key",
           "open_session", "zenoh_config"]
