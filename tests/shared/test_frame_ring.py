"""The shared-memory frame ring (shared/frame_ring.py) and its descriptor (FrameRef)."""
import contextlib
import os
import subprocess
import sys

import msgpack
import msgspec
import numpy as np
import pytest

from shared import frame_ring as fr
from shared.frame_ref import _FRAME_REF, FRAME_REF_MAGIC, FrameRef
from shared.messages import Frame, Header, MessageError


@pytest.fixture
def ring_dir(tmp_path):
    return tmp_path


@contextlib.contextmanager
def ring_and_reader(directory, slot_bytes, slots=2):
    """A ring of ``slots`` slots and a reader of it, both closed afterwards."""
    ring = fr.FrameRing(slot_bytes, slots=slots, directory=directory)
    reader = fr.RingReader(ring.name, directory)
    try:
        yield ring, reader
    finally:
        reader.close()
        ring.close()


def _image(i: int, shape=(48, 64, 3)) -> np.ndarray:
    return np.random.default_rng(i).integers(0, 255, shape, dtype=np.uint8)


def test_round_trip_and_unlink(ring_dir):
    ring = fr.FrameRing(48 * 64 * 3, slots=3, directory=ring_dir)
    readers = fr.RingReaders(directory=ring_dir)
    try:
        assert fr.valid_name(ring.name) and (ring_dir / ring.name).exists()
        for i in range(7):  # more writes than slots: the ring wraps
            image = _image(i)
            slot, generation = ring.write(image.tobytes())
            assert slot == i % 3 and generation == 2 * (i + 1)
            data = readers.reader(ring.name).read(slot, generation, image.nbytes)
            assert data == image.tobytes()
        images = [_image(10 + i) for i in range(3)]  # full slots side by side do not overlap
        refs = [ring.write(image.tobytes()) for image in images]
        for image, (slot, generation) in zip(images, refs):
            assert readers.reader(ring.name).read(slot, generation, image.nbytes) == image.tobytes()
        small = _image(9, (8, 8))  # a smaller frame fits a slot too
        slot, generation = ring.write(memoryview(small).cast("B"))
        assert readers.reader(ring.name).read(slot, generation, small.nbytes) == small.tobytes()
    finally:
        readers.close()
        ring.close()
    assert not (ring_dir / ring.name).exists()


def test_overwritten_slot_is_refused(ring_dir):
    with ring_and_reader(ring_dir, 100) as (ring, reader):
        old = ring.write(b"a" * 100)
        ring.write(b"b" * 100)
        ring.write(b"c" * 100)  # lands in the old frame's slot
        with pytest.raises(fr.SlotOverwritten):
            reader.read(*old, 100)
        slot, generation = ring.write(b"d" * 100)
        assert reader.read(slot, generation, 100) == b"d" * 100
        with pytest.raises(fr.SlotOverwritten):  # a generation never written
            reader.read(slot, generation + 2, 100)


def test_slot_being_written_is_refused(ring_dir):
    """A reader that finds the odd (being written) generation refuses the slot."""
    with ring_and_reader(ring_dir, 64) as (ring, reader):
        slot, generation = ring.write(b"x" * 64)
        ring._words[fr._word(slot, ring._stride)] = generation + 1  # as the writer does before copying the next frame in
        with pytest.raises(fr.SlotOverwritten):
            reader.read(slot, generation, 64)


def test_bad_descriptors_and_rings(ring_dir):
    with ring_and_reader(ring_dir, 64) as (ring, reader):
        slot, generation = ring.write(b"y" * 64)
        for bad in [(2, generation, 64), (-1, generation, 64), (slot, generation, 65), (slot, generation, 0),
                    (slot, generation, 32)]:  # out of range, or not the size that was written
            with pytest.raises(fr.RingError):
                reader.read(*bad)
        with pytest.raises(fr.RingError):
            ring.write(b"z" * 65)
    for name in ["../../etc/passwd", "follow-frames-1-xyz", "follow-frames-1-" + "A" * 32, ""]:
        with pytest.raises(fr.RingError):
            fr.RingReader(name, ring_dir)
    with pytest.raises(fr.RingMissing):
        fr.RingReader("follow-frames-1-" + "0" * 32, ring_dir)
    # A file with a ring's name but not a ring's content (or a token that is not its name's).
    forged = ring_dir / ("follow-frames-%d-%s" % (os.getpid(), "1" * 32))
    forged.write_bytes(b"\0" * 4096)
    with pytest.raises(fr.RingError):
        fr.RingReader(forged.name, ring_dir)
    other = fr.FrameRing(64, slots=2, directory=ring_dir)
    try:
        stolen = ring_dir / ("follow-frames-%d-%s" % (os.getpid(), "2" * 32))
        stolen.write_bytes((ring_dir / other.name).read_bytes())
        with pytest.raises(fr.RingError):
            fr.RingReader(stolen.name, ring_dir)
    finally:
        other.close()
    with pytest.raises(fr.RingError):
        fr.FrameRing(fr.MAX_RING_BYTES, slots=2, directory=ring_dir)  # memory stays bounded


def test_rings_of_dead_processes_are_removed(ring_dir):
    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead = ring_dir / f"follow-frames-{int(child.stdout)}-{'3' * 32}"
    dead.write_bytes(b"\0" * 128)
    alive = ring_dir / f"follow-frames-{os.getpid()}-{'4' * 32}"
    alive.write_bytes(b"\0" * 128)
    unrelated = ring_dir / "other-file"
    unrelated.write_bytes(b"")
    ring = fr.FrameRing(64, slots=1, directory=ring_dir)  # a new writer cleans up
    ring.close()
    assert not dead.exists() and alive.exists() and unrelated.exists()


def _ref(**changes) -> FrameRef:
    ref = FrameRef(Header(3, 10.0, 9.5), 64, 48, "bgr8", 0.1, -0.2, "sim", "follow-frames-12-" + "ab" * 16, 5, 42)
    return msgspec.structs.replace(ref, **changes)


def test_frame_ref_round_trip_and_frame():
    ref = _ref()
    back = FrameRef.decode(ref.encode())
    assert back == ref and back.nbytes == 64 * 48 * 3
    image = _image(1)
    frame = back.frame(image.tobytes())
    assert np.array_equal(frame.image(), image) and frame.header == ref.header and frame.source == "sim"
    with pytest.raises(MessageError):
        back.frame(b"short")
    assert FrameRef.decode(_ref(pan_rad=0).encode()).pan_rad == 0.0  # ints are fine floats


@pytest.mark.parametrize("changes", [
    dict(ring="../../dev/sda"), dict(ring="follow-frames-1-zz"), dict(slot=64), dict(slot=-1), dict(generation=0),
    dict(generation=7), dict(width=0), dict(height=5000), dict(encoding="rgb16"), dict(pan_rad=float("nan")),
    dict(tilt_rad=float("inf")), dict(width=True), dict(source=b"sim"), dict(source="s" * 33), dict(source="a\0b"),
    dict(header=Header(1.5, 1.0, 1.0)), dict(header=Header(-1, 1.0, 1.0)), dict(header=Header(1, "now", 1.0)),
])
def test_frame_ref_refuses_bad_fields(changes):
    with pytest.raises(MessageError):
        _ref(**changes).encode()


def _packed(**fields) -> bytes:
    """A descriptor packed without the sender's checks (what a forger could send)."""
    values = dict(magic=FRAME_REF_MAGIC, version=1, encoding=0, width=64, height=48, slot=5, pad=0, seq=3, stamp=10.0,
                  capture_stamp=9.5, pan=0.1, tilt=-0.2, generation=42, pid=12, token=b"\xab" * 16, source=b"sim")
    values.update(fields)
    return _FRAME_REF.pack(*values.values())


def test_a_packed_descriptor_decodes_like_an_encoded_one():
    assert _packed() == _ref().encode() and FrameRef.decode(_packed()) == _ref()


@pytest.mark.parametrize("payload", [
    b"", b"\xc1", b"\xc1FRF", msgpack.packb([1, "frame_ref"]), msgpack.packb({"v": 1, "t": "frame_ref"}),
    _packed()[:-1], _packed() + b"\0", _packed(magic=b"\xc1FRX"), _packed(version=2), _packed(encoding=2),
    _packed(width=0), _packed(height=4097), _packed(slot=64), _packed(generation=0), _packed(generation=43),
    _packed(pid=0), _packed(pid=10**10), _packed(stamp=float("nan")), _packed(pan=float("inf")),
    _packed(source=b"\xff\xfe"), _packed(pad=1), _packed(source=b"a\0b"),
])
def test_frame_ref_refuses_garbage(payload):
    with pytest.raises(MessageError):
        FrameRef.decode(payload)


def test_no_msgpack_message_looks_like_a_frame_ref():
    """The bus tells refs from whole frames by the first bytes: msgpack never starts with 0xc1."""
    frame = Frame.from_image(_image(3), Header(1, 2.0, 2.0), source="frame_ref")
    assert not frame.encode().startswith(FRAME_REF_MAGIC)
    with pytest.raises(MessageError):
        FrameRef.decode(frame.encode())
    with pytest.raises(MessageError):
        Frame.decode(_ref().encode())


def test_frame_from_image_without_copy():
    image = _image(2)
    frame = Frame.from_image(image, Header(1, 2.0, 2.0), copy=False)
    assert frame == Frame.from_image(image, Header(1, 2.0, 2.0))
    assert not frame.image().flags.writeable and np.shares_memory(frame.image(), image)
    assert Frame.decode(frame.encode()) == frame  # whole on the wire, as bytes


def test_a_reader_waits_for_an_announced_slot(ring_dir):
    """The descriptor may leave before the pixels are in (Publisher.put, an announced write):
    the reader waits for that write to complete, and gives up (as overwritten) when it never
    does. A write that was not announced is never waited for."""
    import threading

    with ring_and_reader(ring_dir, 100) as (ring, reader):
        slot, generation = ring.begin(100, announced=True)
        timer = threading.Timer(0.05, ring.finish, args=(b"w" * 100,))
        timer.start()
        assert reader.read(slot, generation, 100, wait_s=5.0) == b"w" * 100
        timer.join()
        slot, generation = ring.begin(100)  # not announced (a loan): a ref naming it is forged or early
        timer = threading.Timer(1.0, ring.finish, args=(b"v" * 100,))
        timer.start()
        with pytest.raises(fr.SlotOverwritten):
            reader.read(slot, generation, 100, wait_s=5.0)  # refused at once, not waited for
        timer.cancel()
        ring.finish(b"v" * 100)
        slot, generation = ring.begin(100, announced=True)  # never finished (the publisher died)
        with pytest.raises(fr.SlotOverwritten):
            reader.read(slot, generation, 100, wait_s=0.05)
        with pytest.raises(fr.SlotOverwritten):
            reader.read(slot, generation, 100)  # no wait asked for
        with pytest.raises(fr.RingError):
            ring.finish(b"w" * 99)  # not what was announced


def test_a_loaned_slot_is_read_in_place(ring_dir):
    """A producer writes into the claimed slot (no copy in), a reader views it (no copy
    out) and learns from ``holds`` when the writer has since rewritten it."""
    with ring_and_reader(ring_dir, 100, slots=2) as (ring, reader):
        slot, generation = ring.begin(100)
        ring.view()[:] = b"a" * 100
        with pytest.raises(fr.SlotOverwritten):
            reader.view(slot, generation, 100)  # not complete yet
        ring.finish()
        view = reader.view(slot, generation, 100)
        assert view.readonly and bytes(view) == b"a" * 100 and reader.holds(slot, generation)
        for i in range(2):  # the ring wraps: the viewed slot is rewritten
            ring.write(bytes([i]) * 100)
        assert not reader.holds(slot, generation) and bytes(view) == b"\x01" * 100
        with pytest.raises(fr.SlotOverwritten):
            reader.view(slot, generation, 100)
        with pytest.raises(fr.RingError):
            ring.view()  # nothing claimed
        slot, generation = ring.write(b"z" * 100)
        kept = reader.view(slot, generation, 100)
    assert not reader.holds(slot, generation)  # a closed reader holds nothing
    assert bytes(kept) == b"z" * 100  # the mapping lives as long as a view of it
