"""The Zenoh bus: session factory and the bridge from Zenoh's threads into asyncio.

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
copied in by ``put``) and the key carries a 116-byte :class:`~shared.messages.FrameRef`; a
subscriber's callback copies the pixels out (refusing a slot that was rewritten meanwhile),
or with ``copy=False`` hands the service a view of the slot whose ``frame.intact()`` it
checks after reading. Peers that
cannot open the ring (another host) get whole frames on :func:`full_frames_key`; raw
subscribers (recorders, monitors) get whole frames' payloads. Measurements and the
reasons for this design: docs/bus.md.
"""
from __future__ import annotations

import asyncio
import functools
import json
import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Generic, Optional, TypeVar

import zenoh

from shared.cpus import pin_this_thread
from shared.frame_ring import FrameRing, RingError, RingMissing, RingReaders, SlotOverwritten
from shared.messages import FRAME_ENCODINGS, FRAME_REF_MAGIC, Frame, FrameRef, Message, MessageError, frame_shape

log = logging.getLogger("follow.bus")

DEFAULT_HUB = "tcp/127.0.0.1:7447"

M = TypeVar("M", bound=Message)


@dataclass
class BusConfig:
    """Where the bus lives. ``connect``/``listen`` are Zenoh endpoint strings."""

    robot: str = "robot"
    connect: list[str] = field(default_factory=lambda: [DEFAULT_HUB])
    listen: list[str] = field(default_factory=lambda: ["tcp/127.0.0.1:0"])
    mode: str = "peer"
    multicast_scouting: bool = False
    shared_memory: bool = True  # large payloads (frames) between local processes skip the TCP copy
    zenoh_config_file: str = ""  # a full Zenoh JSON5 config (TLS, access control) replaces the above
    cpus: str = "auto"  # the CPUs of this process's bus threads: auto, none or "0,1" (shared/cpus.py)

    @classmethod
    def from_env(cls, base: Optional["BusConfig"] = None) -> "BusConfig":
        """Apply FOLLOW_ROBOT, FOLLOW_ZENOH_CONNECT, FOLLOW_ZENOH_LISTEN (comma-separated),
        FOLLOW_ZENOH_CONFIG (a Zenoh config file), FOLLOW_BUS_CPUS (as ``cpus``) on top of ``base``."""
        cfg = base or cls()
        env = os.environ
        if env.get("FOLLOW_ROBOT"):
            cfg.robot = env["FOLLOW_ROBOT"]
        if env.get("FOLLOW_ZENOH_CONNECT") is not None:
            cfg.connect = [e for e in env["FOLLOW_ZENOH_CONNECT"].split(",") if e]
        if env.get("FOLLOW_ZENOH_LISTEN") is not None:
            cfg.listen = [e for e in env["FOLLOW_ZENOH_LISTEN"].split(",") if e]
        if env.get("FOLLOW_ZENOH_CONFIG"):
            cfg.zenoh_config_file = env["FOLLOW_ZENOH_CONFIG"]
        if env.get("FOLLOW_BUS_CPUS") is not None:
            cfg.cpus = env["FOLLOW_BUS_CPUS"]  # checked where it is used (cpus.pin_this_thread)
        return cfg

    def env(self) -> dict[str, str]:
        """The environment variables that give a child process this same bus."""
        out = {
            "FOLLOW_ROBOT": self.robot,
            "FOLLOW_ZENOH_CONNECT": ",".join(self.connect),
            "FOLLOW_ZENOH_LISTEN": ",".join(self.listen),
        }
        if self.zenoh_config_file:
            out["FOLLOW_ZENOH_CONFIG"] = self.zenoh_config_file
        out["FOLLOW_BUS_CPUS"] = self.cpus
        return out


def zenoh_config(cfg: BusConfig) -> zenoh.Config:
    if cfg.zenoh_config_file:
        return zenoh.Config.from_file(cfg.zenoh_config_file)
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(cfg.multicast_scouting)))
    conf.insert_json5("transport/shared_memory/enabled", json.dumps(bool(cfg.shared_memory)))
    return conf


def open_session(cfg: BusConfig) -> zenoh.Session:
    """Open a Zenoh session in *this* process (sessions do not survive fork). The calling
    thread (the asyncio loop's) and the threads Zenoh starts are pinned to ``cfg.cpus``
    first (shared/cpus.py: why). Zenoh starts its runtime threads with the first session of
    a process, so a later session's ``cpus`` does not move them."""
    pin_this_thread(cfg.cpus)
    return zenoh.open(zenoh_config(cfg))


class Latest(Generic[M]):
    """Latest-value-wins slot: older values are overwritten, never queued.

    ``value`` is the newest message (or None), ``received_at`` the monotonic time it
    arrived, ``count`` how many arrived. ``await wait_new()`` returns the next value
    newer than the one last taken with ``take()``/``wait_new()``.
    """

    def __init__(self) -> None:
        self.value: Optional[M] = None
        self.received_at: float = 0.0
        self.count = 0
        self._taken = 0
        self._event = asyncio.Event()

    def _set(self, msg: M) -> None:
        self.value = msg
        self.received_at = time.monotonic()
        self.count += 1
        self._event.set()

    def age(self) -> float:
        """Seconds since the newest value arrived (inf when none has)."""
        return time.monotonic() - self.received_at if self.count else float("inf")

    def take(self) -> Optional[M]:
        """The newest value if it was not taken yet, else None."""
        if self.count == self._taken:
            return None
        self._taken = self.count
        self._event.clear()
        return self.value

    @property
    def dropped(self) -> int:
        """Values overwritten before anyone took them is not tracked per value; this is the
        number of arrivals not taken since the last take."""
        return self.count - self._taken

    async def wait_new(self, timeout: Optional[float] = None) -> Optional[M]:
        if self.count == self._taken:
            self._event.clear()
            try:
                await asyncio.wait_for(self._event.wait(), timeout)
            except asyncio.TimeoutError:
                return None
        return self.take()


def full_frames_key(key: str) -> str:
    """Where a frame publisher also puts whole frames while some subscriber cannot read its
    ring (a remote peer). A verbatim ``@`` chunk: wildcard subscriptions (``follow/robot/**``)
    never match it, so recorders and monitors do not make the publisher send frames twice."""
    return f"{key}/@full"


class Publisher:
    """Encodes and puts messages on one key, stamping ``header.seq`` when it is 0.

    With ``shared_memory`` (frames), the pixels of a :class:`Frame` go into this process's
    shared-memory ring (:mod:`shared.frame_ring`) and the key carries only a
    :class:`FrameRef`; :class:`Bus` subscribers on this host copy the pixels out and get a
    plain :class:`Frame`. Subscribers that cannot open the ring (another host) subscribe to
    :func:`full_frames_key`, and while one does, every frame is also put there whole.
    Without a usable ``/dev/shm`` the publisher puts whole frames on the key.

    The descriptor is put before the pixels are copied into the claimed slot, so that the
    subscriber's wake-up overlaps the copy; the subscriber waits for the slot to be
    complete (at most :data:`SLOT_WAIT_S`).
    """

    def __init__(self, bus: "Bus", key: str, shared_memory: bool = False) -> None:
        self._bus = bus
        self.key = key
        self._pub = bus.session.declare_publisher(key)
        self.seq = 0
        self.count = 0
        self._ring: Optional[FrameRing] = None
        self._full = None
        self._full_listener = None
        self._full_wanted = False
        self._warned_whole = False
        if shared_memory and bus.shared_memory:
            self._full = bus.session.declare_publisher(full_frames_key(key))
            self._full_listener = self._full.declare_matching_listener(self._on_full_matching)
            self._full_wanted = self._full.matching_status.matching

    def _on_full_matching(self, status: "zenoh.MatchingStatus") -> None:  # a zenoh thread
        self._full_wanted = status.matching

    def put(self, msg: Message) -> None:
        self.seq += 1
        if msg.header.seq == 0:
            msg.header.seq = self.seq
        if msg.header.stamp == 0.0:
            msg.header.stamp = time.time()
        if msg.header.capture_stamp == 0.0:
            msg.header.capture_stamp = msg.header.stamp
        loan = getattr(msg, "_loan", None)  # only frames of FrameLoan.frame have one
        if loan is not None and loan.publisher is self and loan.is_pending():
            # The pixels are in the slot already (the loan sized them): complete it before the
            # descriptor leaves, so that a subscriber never waits for them.
            self._ring.finish()
            claimed, copy_in = (loan.slot, loan.generation), None
        else:
            claimed = self._claim_slot(msg) if self._full is not None and isinstance(msg, Frame) else None
            copy_in = None if claimed is None else msg.data
        ref = None if claimed is None else self._ref_payload(msg, *claimed)
        if ref is None:  # no ring, not a frame, or a frame no descriptor can carry: whole
            self._pub.put(msg.encode())
        else:
            self._pub.put(ref)
            if copy_in is not None:
                # The descriptor left before the pixels are copied in: the subscriber's wake-up
                # overlaps the copy (it waits for the announced slot, FrameRing.begin).
                self._ring.finish(copy_in)
            self._put_full(msg)
        self.count += 1

    def _ref_payload(self, frame: Frame, slot: int, generation: int) -> Optional[bytes]:
        """The encoded descriptor of ``frame`` in ``slot``, or None (logged) when a descriptor
        cannot carry it (e.g. a source over 32 bytes): the frame then goes whole."""
        try:
            return FrameRef.of(frame, self._ring.name, slot, generation).encode()
        except MessageError as error:
            if not self._warned_whole:
                self._warned_whole = True
                log.warning("frame on %s sent whole, not by reference: %s", self.key, error)
            return None

    def _put_full(self, frame: Frame) -> None:
        if self._full_wanted:  # a subscriber on another host
            self._full.put(frame.encode())

    def loan_frame(self, width: int, height: int, encoding: str = "bgr8") -> "FrameLoan":
        """A frame's worth of pixels to write into, then publish with ``put(loan.frame(...))``.

        With a shared-memory ring, ``loan.image`` is the next slot itself: a producer that
        writes its pixels there (``cv2.VideoCapture.read(loan.image)``, ``dst=loan.image``)
        saves the 900 KB copy ``put`` makes of an ordinary frame, which is on the latency
        path (docs/bus.md). Without a ring it is an ordinary array. Taking a new loan
        abandons an unpublished one (its slot reads as being written; nothing refers to it).
        """
        import numpy as np

        if encoding not in FRAME_ENCODINGS or not (0 < width <= 4096 and 0 < height <= 4096):
            raise MessageError(f"frame loan: bad size or encoding {width}x{height} {encoding!r}")
        shape = frame_shape(width, height, encoding)
        nbytes = math.prod(shape)
        if self._full is None or not self._ensure_ring(nbytes):
            return FrameLoan(self, None, 0, 0, np.empty(shape, np.uint8), encoding)
        slot, generation = self._ring.begin(nbytes)
        image = np.frombuffer(self._ring.view(), np.uint8).reshape(shape)
        return FrameLoan(self, self._ring, slot, generation, image, encoding)

    def _claim_slot(self, frame: Frame) -> Optional[tuple[int, int]]:
        """A ring slot (slot, generation) for the frame's pixels, announced (its descriptor
        leaves before the copy), or None to send it whole."""
        frame.validate()
        if not isinstance(frame.data, (bytes, bytearray, memoryview)):
            raise MessageError(f"frame.data: expected bytes, got {type(frame.data).__name__}")
        nbytes = len(frame.data)
        if not self._ensure_ring(nbytes):
            return None
        return self._ring.begin(nbytes, announced=True)

    def _ensure_ring(self, nbytes: int) -> bool:
        """A ring with slots of at least ``nbytes``; False (whole frames from now on) if none
        can be had."""
        if self._ring is not None and nbytes <= self._ring.slot_bytes:
            return True
        old = self._ring
        try:
            self._ring = FrameRing(nbytes)
        except (OSError, RingError) as error:  # no /dev/shm (or full): whole frames from now on
            log.warning("no shared-memory ring for %s (%s): sending whole frames", self.key, error)
            self._undeclare_full()
            self._ring = old
            return False
        if old is not None:
            old.close()
        return True

    def put_raw(self, payload: bytes) -> None:
        """Put bytes as they are (recording replay and fault injection only)."""
        self._pub.put(payload)

    def _undeclare_full(self) -> None:
        for entity in (self._full_listener, self._full):
            try:
                if entity is not None:
                    entity.undeclare()
            except Exception:  # already closed with the session
                pass
        self._full = self._full_listener = None
        self._full_wanted = False

    def undeclare(self) -> None:
        self._undeclare_full()
        try:
            self._pub.undeclare()
        except Exception:  # already closed with the session
            pass
        if self._ring is not None:
            self._ring.close()
            self._ring = None


class FrameLoan:
    """Pixels lent by :meth:`Publisher.loan_frame`: write ``image``, then
    ``publisher.put(loan.frame(header, ...))``. ``slot``/``generation`` name the ring slot
    (``ring`` None: an ordinary array, put copies it like any frame)."""

    def __init__(self, publisher: Publisher, ring: Optional[FrameRing], slot: int, generation: int, image, encoding: str) -> None:
        self.publisher, self.ring, self.slot, self.generation = publisher, ring, slot, generation
        self.image = image
        self.encoding = encoding

    def is_pending(self) -> bool:
        """Whether this loan's slot is still the claimed, unpublished slot of its ring."""
        ring = self.ring
        return ring is not None and ring is self.publisher._ring and ring.claimed(self.slot, self.generation)

    def frame(self, header, pan_rad: float = 0.0, tilt_rad: float = 0.0, source: str = "") -> Frame:
        """The frame of the pixels written into ``image`` (publish it with the lending publisher)."""
        frame = Frame(header, int(self.image.shape[1]), int(self.image.shape[0]), self.encoding,
                      memoryview(self.image).cast("B").toreadonly(), pan_rad, tilt_rad, source)
        frame._loan = self
        return frame


SLOT_WAIT_S = 0.02  # a descriptor that arrives before its pixels: wait this long for the copy
_NOT_A_REF = object()


def _wake() -> None:
    """Nothing: scheduling it wakes the loop."""


def _unfull(key: str) -> str:
    return key[: -len("/@full")] if key.endswith("/@full") else key


class _WholeFrames:
    """One subscription's fallback: while the frame refs on a key name a ring this host
    cannot open, also subscribe to :func:`full_frames_key` of it (``on_whole`` gets those
    samples); once a ref on that key can be read again, stop. Declared from the loop."""

    def __init__(self, bus: "Bus", on_whole: Callable[[zenoh.Sample], None]) -> None:
        self.bus = bus
        self.on_whole = on_whole
        self.subscribers: dict[str, object] = {}

    def want(self, key: str, wanted: bool) -> None:
        if wanted != (key in self.subscribers):
            try:
                self.bus.loop.call_soon_threadsafe(self._set, key, wanted)
            except RuntimeError:
                pass

    def _set(self, key: str, wanted: bool) -> None:
        if self.bus._closed or wanted == (key in self.subscribers):
            return
        if wanted:
            log.info("frames on %s come from another host: receiving them whole", key)
            self.subscribers[key] = self.bus.session.declare_subscriber(full_frames_key(key), self.on_whole)
        else:
            log.info("frames on %s readable from shared memory again", key)
            self.subscribers.pop(key).undeclare()

    def undeclare(self) -> None:
        for subscriber in self.subscribers.values():
            try:
                subscriber.undeclare()
            except Exception:
                pass
        self.subscribers.clear()


class Bus:
    """An open Zenoh session bound to an asyncio loop.

    Create it inside the running loop (``Bus.open(cfg)``) and ``close()`` it before the
    loop ends.
    """

    def __init__(self, session: zenoh.Session, robot: str, loop: asyncio.AbstractEventLoop, shared_memory: bool = True) -> None:
        from shared.keys import keys as make_keys

        self.session = session
        self.shared_memory = shared_memory
        self.keys = make_keys(robot)
        self.loop = loop
        self.rejected = 0
        self.rejected_by_key: dict[str, int] = {}
        self._last_reject_log = 0.0
        self._declared: list = []
        self.frames_overwritten = 0  # frame refs whose ring slot was rewritten before we read it
        self.frame_refs_unreadable = 0  # frame refs naming a ring not on this host
        self._readers = RingReaders()
        self._lock = threading.Lock()
        self._closed = False

    @classmethod
    def open(cls, cfg: BusConfig, loop: Optional[asyncio.AbstractEventLoop] = None) -> "Bus":
        loop = loop or asyncio.get_running_loop()
        return cls(open_session(cfg), cfg.robot, loop, cfg.shared_memory)

    # -- publishing ---------------------------------------------------------
    def publisher(self, key: str, shared_memory: bool = False) -> Publisher:
        pub = Publisher(self, key, shared_memory)
        self._declared.append(pub)
        return pub

    # -- subscribing --------------------------------------------------------
    def _reject(self, key: str, error: Exception) -> None:
        with self._lock:
            self.rejected += 1
            self.rejected_by_key[key] = self.rejected_by_key.get(key, 0) + 1
            now = time.monotonic()
            should_log = now - self._last_reject_log > 1.0
            if should_log:
                self._last_reject_log = now
        if should_log:
            log.warning("rejected payload on %s: %s (total rejected %d)", key, error, self.rejected)

    def subscribe(self, key: str, msg_type: type[M], callback: Callable[[M], None], copy: bool = True) -> None:
        """Call ``callback(msg)`` in the asyncio loop for every valid ``msg_type`` on ``key``.

        Invalid payloads are counted in ``rejected`` and dropped. For :class:`Frame`, a
        :class:`FrameRef` is resolved here and the callback gets the frame; see
        :class:`Publisher`. Its pixels are copied out of the publisher's ring, or with
        ``copy=False`` read in place: ``frame.data`` is then a read-only view of the ring
        slot, which the publisher rewrites ``slots - 1`` frames later, so whoever reads it
        checks ``frame.intact()`` afterwards and discards what it read if False.
        """
        frames = msg_type is Frame
        last = [None]  # (seq, stamp) of the last frame delivered: once by ref, never again whole

        def deliver(msg: M) -> None:
            if frames:
                ident = (msg.header.seq, msg.header.stamp)
                if ident == last[0]:
                    return
                last[0] = ident
            try:
                self.loop.call_soon_threadsafe(callback, msg)
            except RuntimeError:  # loop closed during shutdown
                pass

        def on_sample(sample: zenoh.Sample) -> None:
            if self._closed:
                return
            sample_key, payload = str(sample.key_expr), sample.payload.to_bytes()
            try:
                msg = self._frame_from_ref(sample_key, payload, whole, copy) if frames else _NOT_A_REF
                if msg is _NOT_A_REF:
                    msg = msg_type.decode(payload)
            except MessageError as error:
                self._reject(sample_key, error)
                return
            if msg is not None:
                deliver(msg)

        def on_whole(sample: zenoh.Sample) -> None:
            if self._closed:
                return
            try:
                msg = msg_type.decode(sample.payload.to_bytes())
            except MessageError as error:
                self._reject(_unfull(str(sample.key_expr)), error)
                return
            deliver(msg)

        whole = _WholeFrames(self, on_whole) if frames else None
        if whole is not None:
            self._declared.append(whole)
        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def subscribe_raw(self, key: str, callback: Callable[[str, bytes], None]) -> None:
        """``callback(key, payload)`` in the loop for every sample, undecoded (recorders, monitors).

        A :class:`FrameRef` is the one exception: the callback gets the whole frame's
        payload, as if it had been put whole."""

        def deliver(sample_key: str, payload: bytes) -> None:
            try:
                self.loop.call_soon_threadsafe(callback, sample_key, payload)
            except RuntimeError:
                pass

        def on_sample(sample: zenoh.Sample) -> None:
            if self._closed:
                return
            sample_key, payload = str(sample.key_expr), sample.payload.to_bytes()
            try:
                frame = self._frame_from_ref(sample_key, payload, whole)
            except MessageError:  # a malformed ref: raw consumers get it as it is
                frame = _NOT_A_REF
            if frame is not None:
                deliver(sample_key, payload if frame is _NOT_A_REF else frame.encode())

        def on_whole(sample: zenoh.Sample) -> None:
            if not self._closed:
                deliver(_unfull(str(sample.key_expr)), sample.payload.to_bytes())

        whole = _WholeFrames(self, on_whole)
        self._declared.append(whole)
        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def _frame_from_ref(self, sample_key: str, payload: bytes, whole: "_WholeFrames", copy: bool = True):
        """The :class:`Frame` a :class:`FrameRef` payload names (its pixels copied, or with
        ``copy=False`` in place); None when it cannot be had here (counted; ``whole`` then
        asks for whole frames); ``_NOT_A_REF`` for any other payload. A ref that does not fit
        its ring raises MessageError."""
        if not payload.startswith(FRAME_REF_MAGIC):  # no msgpack payload starts so
            return _NOT_A_REF
        ref = FrameRef.decode(payload)
        if copy:
            try:  # wake the loop now: its wake-up (~0.1-0.3 ms here) overlaps the copy below
                self.loop.call_soon_threadsafe(_wake)
            except RuntimeError:  # loop closed during shutdown
                pass
        try:
            with self._lock:
                reader = self._readers.reader(ref.ring)
            if copy:
                data = reader.read(ref.slot, ref.generation, ref.nbytes, wait_s=SLOT_WAIT_S)
            else:
                data = reader.view(ref.slot, ref.generation, ref.nbytes, wait_s=SLOT_WAIT_S)
        except RingMissing:  # the publisher is on another host (or gone)
            with self._lock:
                self.frame_refs_unreadable += 1
            whole.want(sample_key, True)
            return None
        except SlotOverwritten:  # we came too late: a newer frame is on its way anyway
            with self._lock:
                self.frames_overwritten += 1
            return None
        except RingError as error:
            raise MessageError(f"frame_ref: {error}") from None
        whole.want(sample_key, False)
        return ref.frame(data, None if copy else functools.partial(reader.holds, ref.slot, ref.generation))

    def latest(self, key: str, msg_type: type[M], copy: bool = True) -> Latest[M]:
        """A :class:`Latest` slot fed by :meth:`subscribe` (``copy`` as there, for frames)."""
        slot: Latest[M] = Latest()
        self.subscribe(key, msg_type, slot._set, copy)
        return slot

    def watch_alive(self, key_expr: str, on_change: Callable[[str, bool], None]):
        """Call ``on_change(service, alive)`` in the loop for every liveliness token under
        ``key_expr`` (those present first). A token vanishes when its process ends, cleanly or
        killed (its links close), which makes this the fast way to notice a dead peer."""

        def on_sample(sample: zenoh.Sample) -> None:
            if self._closed:
                return
            item = (str(sample.key_expr).rsplit("/", 1)[-1], sample.kind == zenoh.SampleKind.PUT)
            try:
                self.loop.call_soon_threadsafe(on_change, *item)
            except RuntimeError:  # loop closed during shutdown
                pass

        subscriber = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        self._declared.append(subscriber)
        return subscriber

    def liveliness_token(self, key: str):
        token = self.session.liveliness().declare_token(key)
        self._declared.append(token)
        return token

    # -- shutdown -------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for entity in reversed(self._declared):
            try:
                entity.undeclare()
            except Exception:
                pass
        self._declared.clear()
        with self._lock:
            self._readers.close()
        try:
            self.session.close()
        except Exception as error:  # pragma: no cover
            log.warning("closing zenoh session: %s", error)
