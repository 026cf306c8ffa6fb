"""ARCOS packet framing: the checksum, a packet around a body, and the resynchronising reader.

Pure code (no I/O). ``arcos.py`` says what a body means; this module only finds bodies in
a byte stream. Packet::

    FA FB  LEN  ID  args...  CKhi CKlo

``LEN`` counts every byte after itself, checksum included, so ``LEN = 1 + len(args) + 2``.
The checksum runs over ``ID .. last arg``:

    ck = sum of big-endian 16-bit words (b[0] << 8 | b[1]) + ..., masked to 0xFFFF;
    an odd final byte is XORed into ck.

Hand-written (AriaCoda ArRobotPacket and ArRobotPacketReceiver are C++; see arcos.py).
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Callable, Optional

HEADER = b"\xFA\xFB"
#: Largest LEN byte accepted. ArRobotPacket holds at most 200 bytes.
MAX_LEN = 200
MIN_LEN = 3  # an ID and the two checksum bytes


class PacketError(ValueError):
    """A packet body that cannot be what it claims to be (too short, bad field)."""


def checksum(body: bytes) -> int:
    """ARCOS checksum of ``body`` (ID and arguments; header, LEN and checksum excluded).

    ck = (sum over i of (b[2i] << 8 | b[2i+1])) & 0xFFFF, then ck ^= b[-1] when len(body) is odd.
    """
    n = len(body)
    total = 0
    for i in range(0, n - 1, 2):
        total = (total + ((body[i] << 8) | body[i + 1])) & 0xFFFF
    if n % 2:
        total ^= body[-1]
    return total


def frame(body: bytes) -> bytes:
    """Wrap a body (ID + args) into a complete packet: header, LEN, body, checksum (big-endian)."""
    body = bytes(body)
    if not 1 <= len(body) <= MAX_LEN - 2:
        raise ValueError(f"ARCOS body of {len(body)} bytes (1..{MAX_LEN - 2})")
    return HEADER + bytes([len(body) + 2]) + body + struct.pack(">H", checksum(body))


#: ``body_fault(body)``: why no peer in this direction sends ``body`` (None: one may)
BodyFault = Callable[[bytes], Optional[str]]


@dataclass
class PacketReader:
    """Resynchronising packet reader: bytes in, checksum-verified bodies (ID + payload) out.

    ``body_fault`` says which checksum-valid bodies the peer on the other end can send at
    all (``arcos.server_body_fault`` for what a robot sends, ``arcos.command_body_fault``
    for what a client sends). The checksum alone is weak: for a one-byte body it is that
    byte, so noise ``FA FB 03 FA 00`` in front of a packet forms a valid one-byte packet
    whose checksum swallows the next packet's ``FA``. A body no peer sends is refused like a
    bad checksum.

    Survives noise, truncated packets, bad checksums and impossible bodies without losing a
    valid packet that follows them: on any failure it discards only the first header byte
    and searches again, so a header-like pair inside noise (or a truncated packet whose LEN
    swallows the start of the next one) delays but never hides the valid packet behind it.
    What remains possible: noise that forms a checksum-valid body a peer could send, over
    the start of a valid packet (a 16-bit coincidence for random noise).

    Every rejection is counted in ``rejected``, broken down in ``rejected_by_reason``
    (``length``, ``checksum``, ``body``), and described in ``errors`` (the caller logs and
    clears them; at most 100 are kept). Bytes skipped while hunting for a header are counted
    in ``skipped_bytes`` (not as packets).
    """

    body_fault: BodyFault
    rejected: int = 0
    accepted: int = 0
    skipped_bytes: int = 0
    errors: list[str] = field(default_factory=list)
    rejected_by_reason: dict[str, int] = field(default_factory=dict)
    _buffer: bytearray = field(default_factory=bytearray, repr=False)

    def _reject(self, reason: str, detail: str) -> None:
        self.rejected += 1
        self.rejected_by_reason[reason] = self.rejected_by_reason.get(reason, 0) + 1
        if len(self.errors) < 100:
            self.errors.append(detail)
        del self._buffer[:1]  # drop the 0xFA only: a real packet may start right after it

    def feed(self, data: bytes) -> list[bytes]:
        """Add bytes; return every complete valid body now available, in order."""
        self._buffer += data
        out: list[bytes] = []
        buf = self._buffer
        while True:
            start = buf.find(HEADER)
            if start < 0:
                # keep a trailing 0xFA: it may be the first half of a header
                keep = 1 if buf.endswith(HEADER[:1]) else 0
                self.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return out
            if start:
                self.skipped_bytes += start
                del buf[:start]
            if len(buf) < 3:
                return out
            length = buf[2]
            if not MIN_LEN <= length <= MAX_LEN:
                self._reject("length", f"LEN byte {length} outside {MIN_LEN}..{MAX_LEN}")
                continue
            if len(buf) < 3 + length:
                return out  # wait for the rest
            body = bytes(buf[3 : 1 + length])
            (received,) = struct.unpack_from(">H", buf, 1 + length)
            expected = checksum(body)
            if received != expected:
                self._reject(
                    "checksum",
                    f"packet 0x{body[0]:02X} LEN {length}: checksum 0x{received:04X}, expected 0x{expected:04X}",
                )
                continue
            fault = self.body_fault(body)
            if fault is not None:
                self._reject("body", f"packet 0x{body[0]:02X} LEN {length}: {fault}")
                continue
            del buf[: 3 + length]
            self.accepted += 1
            out.append(body)

    def clear(self) -> None:
        self._buffer.clear()
