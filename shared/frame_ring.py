"""A shared-memory ring of frame slots, so that a frame crosses between local processes
with at most one copy in and one copy out (none when the producer writes into a claimed
slot and the consumer reads it in place), while the bus carries only a small descriptor
(:class:`shared.messages.FrameRef`). :mod:`shared.bus` uses it for frame publishers;
services never see it.

Why not Zenoh's own shared memory: zenoh-python 1.10's ``ZShmMut``/``ZShm``/``ZBytes``
expose no buffer protocol, so a 921,600-byte frame is copied four times on that path
(``tobytes``, msgpack, into the SHM buffer, ``to_bytes`` out) plus once by msgpack on
decoding; at 30 Hz each copy of a frame costs 130-200 us here (cold caches), which is
where the bus's latency went (docs/bus.md). Hand-written because no maintained library
provides a seqlock ring over ``mmap`` (``multiprocessing.shared_memory`` registers
readers with its resource tracker, which unlinks the segment when a reader exits).

File layout (``/dev/shm/follow-frames-<pid>-<token>``, little-endian)::

    header (64 bytes): magic "FLWRING1", u32 version, u32 slots, u64 slot_bytes, token (16 bytes)
    slot i (64 + slot_bytes bytes): u64 generation, u64 nbytes, u64 announced, 40 bytes pad, data

Seqlock (per slot): the writer sets ``generation`` to an odd value (:meth:`FrameRing.begin`),
writes the data and ``nbytes``, then sets it to the next even value (:meth:`FrameRing.finish`),
which the descriptor carries. A write begun as ``announced`` (its descriptor leaves before
the copy) sets ``announced``, and only then does a reader that finds the odd value just below
its generation wait for the write to finish. A reader checks
``generation`` equals the descriptor's before and after copying the data out, so it never
returns a slot that was overwritten meanwhile (:class:`SlotOverwritten`).
Generations grow with every write of the ring, so an old descriptor never matches a
newer write. A slot is rewritten only ``slots - 1`` frames later, so a reader that
copies within milliseconds of the descriptor's arrival practically always succeeds.
Memory order: x86 stores are seen in program order (TSO); the writer publishes the
descriptor through a socket write (a full barrier) after the even generation.

Memory is bounded: ``slots * (64 + slot_bytes)`` per publisher (8 x 900 KB for 640x480
BGR: 7.4 MB). The writer unlinks its file on :meth:`FrameRing.close`; files of dead processes
(a crash) are removed by the next writer that starts.
"""
from __future__ import annotations

import mmap
import os
import re
import struct
import time
from pathlib import Path
from typing import Optional
MAGIC = b"FLWRING1"
VERSION = 1
HEADER_BYTES = 64
SLOT_HEADER_BYTES = 64
DEFAULT_SLOTS = 8
MAX_RING_BYTES = 64 * 1024 * 1024


def ring_directory() -> Path:
    """Where rings live: ``FOLLOW_FRAME_RING_DIR`` or ``/dev/shm`` (a RAM-backed tmpfs)."""
    return Path(os.environ.get("FOLLOW_FRAME_RING_DIR") or "/dev/shm")

NAME_RE = re.compile(r"^follow-frames-([0-9]{1,10})-([0-9a-f]{32})$")

_HEADER = struct.Struct("<8sIIQ16s")


class RingError(Exception):
    """A ring that cannot be opened or a descriptor that does not fit it."""


class RingMissing(RingError):
    """No such ring on this host: the publisher is remote (or gone)."""


class SlotOverwritten(RingError):
    """The slot was rewritten before the reader copied it (the reader was too late)."""


def _layout(slot_bytes: int) -> int:
    """Bytes from one slot's start to the next (data aligned to 64 bytes)."""
    return SLOT_HEADER_BYTES + (slot_bytes + 63) // 64 * 64


def valid_name(name: str) -> bool:
    return bool(NAME_RE.match(name))


def ring_name(pid: int, token: bytes) -> str:
    """The file name of the ring of process ``pid`` with the 16-byte ``token``."""
    return f"follow-frames-{pid}-{token.hex()}"


def parse_ring_name(name) -> Optional[tuple[int, bytes]]:
    """``(pid, token)`` of a ring name (:func:`ring_name`), or None if ``name`` is not one."""
    match = NAME_RE.match(name) if isinstance(name, str) else None
    return None if match is None else (int(match.group(1)), bytes.fromhex(match.group(2)))


class FrameRing:
    """The writing side: ``write(data) -> (slot, generation)``. One writer per ring."""

    def __init__(self, slot_bytes: int, slots: int = DEFAULT_SLOTS, directory: Optional[Path] = None) -> None:
        if not (1 <= slots <= 64 and 0 < slot_bytes and slots * _layout(slot_bytes) <= MAX_RING_BYTES):
            raise RingError(f"ring of {slots} x {slot_bytes} bytes is out of bounds")
        self.directory = Path(directory) if directory is not None else ring_directory()
        remove_dead_rings(self.directory)
        self.slots = slots
        self.slot_bytes = slot_bytes
        token = os.urandom(16)
        self.name = ring_name(os.getpid(), token)
        self.path = self.directory / self.name
        self._stride = _layout(slot_bytes)
        size = HEADER_BYTES + slots * self._stride
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size)
        except BaseException:
            os.unlink(self.path)
            raise
        finally:
            os.close(fd)
        self._map[:HEADER_BYTES] = _HEADER.pack(MAGIC, VERSION, slots, slot_bytes, token).ljust(HEADER_BYTES, b"\0")
        self._bytes = memoryview(self._map)
        self._words = self._bytes.cast("Q")  # native u64: one aligned store per generation update
        self._next = 0
        self._writes = 0
        self._pending: Optional[tuple[int, int, int]] = None

    def begin(self, nbytes: int, announced: bool = False) -> tuple[int, int]:
        """Claim the next slot for ``nbytes``: it reads as being written (odd generation) from
        now on. Returns ``(slot, generation)`` for the descriptor. With ``announced`` the
        descriptor may be sent before :meth:`finish` copies the data in, and readers wait for
        it (:meth:`RingReader.read`); otherwise a reader never waits on this slot, so a forged
        descriptor naming a slot being written cannot make it spin."""
        if not 0 < nbytes <= self.slot_bytes:
            raise RingError(f"{nbytes} bytes do not fit a {self.slot_bytes}-byte slot")
        slot = self._next
        self._next = (slot + 1) % self.slots
        self._writes += 1
        generation = 2 * self._writes
        word = _word(slot, self._stride)
        self._words[word + 2] = int(announced)  # before the odd generation a reader checks first
        self._words[word] = generation - 1  # odd: being written
        self._pending = (slot, generation, nbytes)
        return slot, generation

    def claimed(self, slot: int, generation: int) -> bool:
        """Whether ``slot`` is claimed for write ``generation`` and not finished yet."""
        return self._pending is not None and self._pending[:2] == (slot, generation)

    def view(self) -> memoryview:
        """The claimed slot's bytes, writable: a producer that writes its frame here (a loan,
        ``Publisher.loan_frame``) saves the copy :meth:`finish` would make."""
        if self._pending is None:
            raise RingError("view without begin")
        slot, _, nbytes = self._pending
        start = _data_start(slot, self._stride)
        return self._bytes[start:start + nbytes]

    def finish(self, data=None) -> None:
        """Complete the claimed slot: copy ``data`` (bytes-like, the size given to
        :meth:`begin`) into it, or with ``data=None`` take what was written into :meth:`view`."""
        if self._pending is None:
            raise RingError("finish without begin")
        slot, generation, nbytes = self._pending
        self._pending = None
        word = _word(slot, self._stride)
        if data is not None:
            view = memoryview(data).cast("B")
            if view.nbytes != nbytes:
                raise RingError(f"{view.nbytes} bytes, {nbytes} were announced")
            start = _data_start(slot, self._stride)
            self._bytes[start:start + nbytes] = view
        self._words[word + 1] = nbytes
        self._words[word] = generation  # even: stable

    def write(self, data) -> tuple[int, int]:
        """Copy ``data`` (bytes-like, at most ``slot_bytes``) into the next slot."""
        view = memoryview(data).cast("B")
        slot, generation = self.begin(view.nbytes)
        self.finish(view)
        return slot, generation

    def close(self) -> None:
        if self._map is None:
            return
        _unmap(self._map, self._words, self._bytes)
        self._map = None
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass


class RingReader:
    """The reading side of one ring, opened by name (read-only)."""

    def __init__(self, name: str, directory: Optional[Path] = None) -> None:
        parsed = parse_ring_name(name)
        if parsed is None:
            raise RingError(f"not a ring name: {str(name)[:80]!r}")
        self.name = name
        try:
            fd = os.open((Path(directory) if directory is not None else ring_directory()) / name, os.O_RDONLY)
        except FileNotFoundError:
            raise RingMissing(f"no ring {name} on this host") from None
        except OSError as error:
            raise RingError(f"ring {name}: {error}") from None
        try:
            size = os.fstat(fd).st_size
            if size < HEADER_BYTES:
                raise RingError(f"ring {name}: {size} bytes is too short")
            self._map = mmap.mmap(fd, size, prot=mmap.PROT_READ)
        finally:
            os.close(fd)
        magic, version, slots, slot_bytes, token = _HEADER.unpack_from(self._map, 0)
        if magic != MAGIC or version != VERSION or token != parsed[1]:
            raise RingError(f"ring {name}: bad header")
        if not (1 <= slots <= 64 and 0 < slot_bytes and size == HEADER_BYTES + slots * _layout(slot_bytes)):
            raise RingError(f"ring {name}: header does not match its size")
        self.slots, self.slot_bytes = slots, slot_bytes
        self._stride = _layout(slot_bytes)
        self._bytes = memoryview(self._map)
        self._words = self._bytes.cast("Q")

    def read(self, slot: int, generation: int, nbytes: int, wait_s: float = 0.0) -> bytes:
        """A copy of the slot's data if it holds write ``generation``; while that write is
        still being copied in (the descriptor travelled faster), wait up to ``wait_s``."""
        data = self.view(slot, generation, nbytes, wait_s).tobytes()
        if not self.holds(slot, generation):  # rewritten while we copied: the copy may be torn
            raise SlotOverwritten(f"slot {slot} was rewritten while being read")
        return data

    def view(self, slot: int, generation: int, nbytes: int, wait_s: float = 0.0) -> memoryview:
        """The slot's data in place (read-only, no copy) if it holds write ``generation``,
        waiting up to ``wait_s`` for a write still being copied in, as :meth:`read`. The
        writer may rewrite the slot later (``slots - 1`` writes on): whoever reads the view
        checks :meth:`holds` after reading it and discards what it read if not."""
        if not (0 <= slot < self.slots and 0 < nbytes <= self.slot_bytes):
            raise RingError(f"ring {self.name}: slot {slot} / {nbytes} bytes out of range")
        word = _word(slot, self._stride)
        current = self._words[word]
        if current == generation - 1 and wait_s > 0 and self._words[word + 2]:  # announced early by its writer
            deadline = time.monotonic() + wait_s
            while current == generation - 1 and time.monotonic() < deadline:
                time.sleep(0)  # lets the writer's process have the core; releases the GIL
                current = self._words[word]
        if current != generation:
            raise SlotOverwritten(f"slot {slot} holds generation {current}, not {generation}")
        if self._words[word + 1] != nbytes:
            raise RingError(f"ring {self.name}: slot {slot} holds {self._words[word + 1]} bytes, not {nbytes}")
        start = _data_start(slot, self._stride)
        return self._bytes[start:start + nbytes]

    def holds(self, slot: int, generation: int) -> bool:
        """Whether the slot still holds write ``generation`` (False once this reader is closed)."""
        try:
            return self._map is not None and self._words[_word(slot, self._stride)] == generation
        except ValueError:  # closed meanwhile by another thread (its views released)
            return False

    def close(self) -> None:
        mapping, self._map = self._map, None  # first: a concurrent holds() then answers False
        if mapping is not None:
            _unmap(mapping, self._words, self._bytes)


class RingReaders:
    """Readers by ring name, at most ``limit`` open (a restarted publisher makes a new ring)."""

    def __init__(self, limit: int = 4, directory: Optional[Path] = None) -> None:
        self.limit = limit
        self.directory = directory
        self._open: dict[str, RingReader] = {}

    def reader(self, name: str) -> RingReader:
        reader = self._open.pop(name, None)
        if reader is None:
            reader = RingReader(name, self.directory)
            while len(self._open) >= self.limit:
                self._open.pop(next(iter(self._open))).close()
        self._open[name] = reader  # most recently used last
        return reader

    def close(self) -> None:
        for reader in self._open.values():
            reader.close()
        self._open.clear()


def _word(slot: int, stride: int) -> int:
    """Index (in u64 words) of a slot's generation; its ``nbytes`` is the next word."""
    return (HEADER_BYTES + slot * stride) // 8


def _data_start(slot: int, stride: int) -> int:
    return HEADER_BYTES + slot * stride + SLOT_HEADER_BYTES


def _unmap(mapping: mmap.mmap, *views: memoryview) -> None:
    for view in views:
        view.release()
    try:
        mapping.close()
    except BufferError:  # a slice of it still alive somewhere; freed with it
        pass


def remove_dead_rings(directory: Path) -> int:
    """Unlink ring files whose writing process no longer exists; returns how many."""
    removed = 0
    try:
        entries = list(Path(directory).iterdir())
    except OSError:
        return 0
    for path in entries:
        match = NAME_RE.match(path.name)
        if not match or _alive(int(match.group(1))):
            continue
        try:
            path.unlink()
            removed += 1
        except OSError:
            pass
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True
