"""Frame transport: pixels through a publisher's shared-memory ring, descriptors on the key.

A frame publisher (``bus.publisher(key, shared_memory=True)``) puts each frame's pixels in
its ring (:mod:`shared.frame_ring`; written there directly through a loan, or copied in by
``put``) and a :class:`~shared.frame_ref.FrameRef` on the key. A subscriber's
:class:`FrameRefs` resolves the descriptor: it copies the pixels out (refusing a slot that
was rewritten meanwhile), or with ``copy=False`` hands over a view of the slot whose
``frame.intact()`` the service checks after reading. Peers that cannot open the ring
(another host) get whole frames on :func:`full_frames_key` (:class:`WholeFrames`).
Measurements and the reasons for this design: docs/bus.md.
"""
from __future__ import annotations

import functools
import logging
import math
import threading
import time
from typing import Callable, Optional

import zenoh

from shared.bus.bridge import call_in_loop
from shared.frame_ref import FRAME_REF_MAGIC, FrameRef
from shared.frame_ring import FrameRing, RingError, RingMissing, RingReaders, SlotOverwritten
from shared.messages import FRAME_ENCODINGS, Frame, Message, MessageError, frame_shape

log = logging.getLogger("follow.bus")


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

    def __init__(self, session: zenoh.Session, key: str, shared_memory: bool = False) -> None:
        self.key = key
        self._pub = session.declare_publisher(key)
        self.seq = 0
        self.count = 0
        self._ring: Optional[FrameRing] = None
        self._full = None
        self._full_listener = None
        self._full_wanted = False
        self._warned_whole = False
        if shared_memory:
            self._full = session.declare_publisher(full_frames_key(key))
            self._full_listener = self._full.declare_matching_listener(self._on_full_matching)
            self._full_wanted = self._full.matching_status.matching

    def _on_full_matching(self, status: "zenoh.MatchingStatus") -> None:  # a zenoh thread
        self._full_wanted = status.matching

    @property
    def matching(self) -> bool:
        """Whether a subscriber matches the key now (routes take a moment to propagate after a
        peer declares one: what is put before may reach no one)."""
        return bool(self._pub.matching_status.matching)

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
#: What :meth:`FrameRefs.resolve` returns for a payload that is no frame descriptor.
NOT_A_REF = object()


def _wake() -> None:
    """Nothing: scheduling it wakes the loop."""


def unfull(key: str) -> str:
    return key[: -len("/@full")] if key.endswith("/@full") else key


class WholeFrames:
    """One subscription's fallback: while the frame refs on a key name a ring this host
    cannot open, also subscribe to :func:`full_frames_key` of it (``on_whole`` gets those
    samples); once a ref on that key can be read again, stop. Declared from the loop, on
    ``session`` (closed: ``is_closed()`` true), nothing declared any more."""

    def __init__(self, session: zenoh.Session, loop, is_closed: Callable[[], bool],
                 on_whole: Callable[[zenoh.Sample], None]) -> None:
        self.session = session
        self.loop = loop
        self.is_closed = is_closed
        self.on_whole = on_whole
        self.subscribers: dict[str, object] = {}

    def want(self, key: str, wanted: bool) -> None:
        if wanted != (key in self.subscribers):
            call_in_loop(self.loop, self._set, key, wanted)

    def _set(self, key: str, wanted: bool) -> None:
        if self.is_closed() or wanted == (key in self.subscribers):
            return
        if wanted:
            log.info("frames on %s come from another host: receiving them whole", key)
            self.subscribers[key] = self.session.declare_subscriber(full_frames_key(key), self.on_whole)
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


class FrameRefs:
    """One bus's reader of frame descriptors: the rings it keeps mapped (at most 4), and what
    it could not read (``overwritten``: slots rewritten before it read them; ``unreadable``:
    refs naming a ring not on this host). Called from Zenoh's threads."""

    def __init__(self, loop) -> None:
        self.loop = loop
        self.overwritten = 0
        self.unreadable = 0
        self._readers = RingReaders()
        self._lock = threading.Lock()

    def resolve(self, sample_key: str, payload: bytes, whole: "WholeFrames", copy: bool = True):
        """The :class:`Frame` a :class:`FrameRef` payload names (its pixels copied, or with
        ``copy=False`` in place); None when it cannot be had here (counted; ``whole`` then
        asks for whole frames); :data:`NOT_A_REF` for any other payload. A ref that does not
        fit its ring raises MessageError."""
        if not payload.startswith(FRAME_REF_MAGIC):  # no msgpack payload starts so
            return NOT_A_REF
        ref = FrameRef.decode(payload)
        if copy:
            try:  # wake the loop now: its wake-up (~0.1-0.3 ms here) overlaps the copy below
                self.loop.call_soon_threadsafe(_wake)  # inline, not call_in_loop: on every frame's path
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
                self.unreadable += 1
            whole.want(sample_key, True)
            return None
        except SlotOverwritten:  # we came too late: a newer frame is on its way anyway
            with self._lock:
                self.overwritten += 1
            return None
        except RingError as error:
            raise MessageError(f"frame_ref: {error}") from None
        whole.want(sample_key, False)
        return ref.frame(data, None if copy else functools.partial(reader.holds, ref.slot, ref.generation))

    def close(self) -> None:
        with self._lock:
            self._readers.close()
