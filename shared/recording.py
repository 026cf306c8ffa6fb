"""MCAP recordings of the bus: the write/read core of ``follow record``, ``follow replay``
and ``follow sim --record``.

Layout of a file (https://mcap.dev/spec):

- one channel per Zenoh key (``topic`` = the full key, e.g. ``follow/robot/camera/frame``),
  ``message_encoding = "msgpack"``, no schema (schema id 0: the payloads are the
  self-describing msgpack maps of :mod:`shared.messages`, whose ``t`` field names the
  type); channel metadata ``{"type": <message TYPE>}`` when the first payload decoded;
- each message: ``log_time`` = when the recorder received it (strictly increasing), ``publish_time`` = the
  message's ``header.stamp`` (both integer nanoseconds since the Unix epoch;
  ``publish_time = log_time`` for a payload that does not decode), ``sequence`` =
  ``header.seq`` (0 when it does not decode);
- a metadata record ``follow`` with the robot name and the recorder's key expressions.

Payloads are stored byte for byte as they came off the bus, malformed ones included
(a recording of a fault-injection run must replay the same faults).

This module imports neither zenoh nor asyncio; the shells that move bytes between the
bus and these classes are in ``follow/commands/record.py`` and ``replay.py``.
"""
from __future__ import annotations

import logging
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Optional

import msgpack

log = logging.getLogger("follow.recording")

MESSAGE_ENCODING = "msgpack"
COMPRESSIONS = ("lz4", "zstd", "none")


class RecordingError(ValueError):
    """A file that is not a readable MCAP recording."""


@dataclass(frozen=True)
class Recorded:
    """One recorded sample."""

    key: str
    payload: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int


def peek_header(payload: bytes) -> tuple[Optional[str], int, Optional[float]]:
    """(message type, header.seq, header.stamp) of a payload, without the full strict decode
    (recording must keep up with 30 Hz frames); (None, 0, None) when it is not a message map."""
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=False, max_ext_len=0)
    except Exception:  # msgpack raises several unrelated types on garbage
        return None, 0, None
    if not isinstance(raw, dict):
        return None, 0, None
    mtype = raw.get("t") if isinstance(raw.get("t"), str) else None
    hdr = raw.get("header")
    if isinstance(hdr, (list, tuple)) and len(hdr) == 3:
        seq = hdr[0] if isinstance(hdr[0], int) and not isinstance(hdr[0], bool) and 0 <= hdr[0] < 2**32 else 0
        stamp = float(hdr[1]) if isinstance(hdr[1], (int, float)) and not isinstance(hdr[1], bool) and 0 < hdr[1] < 1e11 else None
        return mtype, seq, stamp
    return mtype, 0, None


class Recorder:
    """Writes bus samples to an MCAP file. ``write()`` each sample, ``close()`` at the end
    (the summary section with the message index is written then; a file whose recorder
    was killed is still readable in order, without the index)."""

    def __init__(self, path: str | Path, robot: str = "", keys: Iterable[str] = (), compression: str = "lz4") -> None:
        from mcap.writer import CompressionType, Writer

        if compression not in COMPRESSIONS:
            raise RecordingError(f"compression {compression!r}: use one of {', '.join(COMPRESSIONS)}")
        self.path = Path(path)
        try:
            self._file = open(self.path, "wb")
        except OSError as error:
            raise RecordingError(f"{self.path}: cannot write: {error.strerror or error}") from None
        kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self._writer = Writer(self._file, compression=kind)
        self._writer.start(profile="follow", library="follow.recording")
        self._writer.add_metadata("follow", {"robot": robot, "keys": ",".join(keys), "started": f"{time.time():.6f}"})
        self._channels: dict[str, int] = {}
        self.counts: Counter[str] = Counter()
        self.bytes = 0
        self.undecodable = 0
        self._last_log_ns = 0
        self.closed = False

    def write(self, key: str, payload: bytes, log_time_ns: Optional[int] = None) -> None:
        if self.closed:
            return
        log_time_ns = time.time_ns() if log_time_ns is None else int(log_time_ns)
        # Strictly increasing, so that reading in log-time order is reading in arrival order.
        log_time_ns = max(log_time_ns, self._last_log_ns + 1)
        self._last_log_ns = log_time_ns
        mtype, seq, stamp = peek_header(payload)
        channel = self._channels.get(key)
        if channel is None:
            metadata = {"type": mtype} if mtype else {}
            channel = self._writer.register_channel(key, MESSAGE_ENCODING, 0, metadata)
            self._channels[key] = channel
        if stamp is None:
            self.undecodable += 1
            publish_ns = log_time_ns
        else:
            publish_ns = int(round(stamp * 1e9))
        self._writer.add_message(channel, log_time=log_time_ns, data=bytes(payload), publish_time=publish_ns, sequence=seq)
        self.counts[key] += 1
        self.bytes += len(payload)

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()


@dataclass
class RecordingInfo:
    """What a recording holds: per-key counts, time span, the recorder's metadata."""

    path: Path
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    metadata: dict[str, str] = field(default_factory=dict)

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) / 1e9

    @property
    def robot(self) -> str:
        """The robot the recording came from (metadata, else the keys' second segment)."""
        if self.metadata.get("robot"):
            return self.metadata["robot"]
        for key in self.counts:
            parts = key.split("/")
            if len(parts) > 2 and parts[0] == "follow":
                return parts[1]
        return ""


#: The first bytes of every MCAP file (https://mcap.dev/spec#magic).
MCAP_MAGIC = b"\x89MCAP0\r\n"


def _library_error(error: Exception) -> str:
    """The mcap library's error as a reason (some of its errors carry no text)."""
    if type(error).__name__ == "EndOfFile":
        return "it ends in the middle of a record (cut short)"
    text = str(error).strip()
    return f"{type(error).__name__}: {text}" if text else type(error).__name__


def _open_reader(path: Path):
    from mcap.reader import make_reader

    if not path.is_file():
        raise RecordingError(f"recording not found: {path}")
    stream = open(path, "rb")
    try:
        start = stream.read(len(MCAP_MAGIC))
        if not start:
            raise RecordingError(f"{path}: not an MCAP file: it is empty (0 bytes)")
        if start != MCAP_MAGIC:
            raise RecordingError(f"{path}: not an MCAP file: it does not start with the MCAP magic bytes "
                                 f"(starts with {start!r})")
        stream.seek(0)
        return stream, make_reader(stream)
    except RecordingError:
        stream.close()
        raise
    except Exception as error:  # the mcap library raises its own and struct errors
        stream.close()
        raise RecordingError(f"{path}: not an MCAP file: {_library_error(error)}") from None


def info(path: str | Path) -> RecordingInfo:
    """Counts and span of a recording, from its summary when it has one, else by a scan."""
    path = Path(path)
    stream, reader = _open_reader(path)
    out = RecordingInfo(path)
    try:
        try:
            for record in reader.iter_metadata():
                if record.name == "follow":
                    out.metadata = dict(record.metadata)
        except Exception:  # an unfinished file has no metadata index
            pass
        summary = None
        try:
            summary = reader.get_summary()
        except Exception:
            summary = None
        if summary is not None and summary.statistics is not None:
            stats = summary.statistics
            for channel_id, count in stats.channel_message_counts.items():
                channel = summary.channels[channel_id]
                out.counts[channel.topic] = out.counts.get(channel.topic, 0) + count
                if channel.metadata.get("type"):
                    out.types[channel.topic] = channel.metadata["type"]
            out.start_ns, out.end_ns = stats.message_start_time, stats.message_end_time
            return out
    finally:
        stream.close()
    first = None
    for sample in read(path):  # no summary (the recorder was killed): count by scanning
        first = sample.log_time_ns if first is None else first
        out.counts[sample.key] = out.counts.get(sample.key, 0) + 1
        out.end_ns = sample.log_time_ns
    out.start_ns = first or 0
    return out


def read(path: str | Path, keys: Optional[Iterable[str]] = None) -> Iterator[Recorded]:
    """The recorded samples in log-time order (``keys``: only these topics).

    A file whose recorder was killed has no summary or footer: it is read as a stream from
    the start, in write order (= log-time order, see :class:`Recorder`), up to the last
    complete chunk; the cut-off tail is lost and logged.
    """
    path = Path(path)
    stream, reader = _open_reader(path)
    topics = set(keys) if keys is not None else None
    try:
        try:
            complete = reader.get_summary() is not None
        except Exception:  # no footer: unfinished file
            complete = False
        if complete:
            try:
                for _schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
                    yield Recorded(channel.topic, bytes(message.data), int(message.log_time), int(message.publish_time), int(message.sequence))
            except RecordingError:
                raise
            except Exception as error:  # truncated chunk, bad CRC, not MCAP after all
                raise RecordingError(f"{path}: unreadable MCAP data: {_library_error(error)}") from None
            return
        from mcap.records import Channel, Message
        from mcap.stream_reader import StreamReader

        stream.seek(0)
        channels: dict[int, str] = {}
        count = 0
        try:
            for record in StreamReader(stream).records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id)
                    if topic is not None and (topics is None or topic in topics):
                        count += 1
                        yield Recorded(topic, bytes(record.data), int(record.log_time), int(record.publish_time), int(record.sequence))
        except Exception as error:  # the cut-off end of a killed recorder's file
            if count == 0 and not channels:
                raise RecordingError(f"{path}: not an MCAP file: {_library_error(error)}") from None
            log.warning("%s: unfinished recording, read %d messages before the cut (%s)", path, count, type(error).__name__)
    finally:
        stream.close()


def retarget(key: str, robot: str) -> str:
    """``follow/<any>/rest`` -> ``follow/<robot>/rest`` (replaying a recording on another robot name)."""
    parts = key.split("/", 2)
    if len(parts) == 3 and parts[0] == "follow" and robot:
        return f"follow/{robot}/{parts[2]}"
    return key


def schedule_s(log_time_ns: int, start_ns: int, speed: float) -> float:
    """Seconds after the replay start at which a sample logged at ``log_time_ns`` is published
    (``speed`` x real time; ``inf`` speed: immediately)."""
    if speed == float("inf"):
        return 0.0
    return max(0, log_time_ns - start_ns) / 1e9 / speed


def restamp(payload: bytes, shift_s: float) -> Optional[bytes]:
    """The message with ``header.stamp`` and ``header.capture_stamp`` moved by ``shift_s``
    (replay makes recorded messages look live, so that staleness checks and latency
    accounting downstream work as on the robot); None when the payload is not a valid
    message (it is then replayed byte for byte)."""
    from shared.messages import MessageError, decode_any

    try:
        msg = decode_any(payload)
        msg.header.stamp += shift_s
        msg.header.capture_stamp += shift_s
        return msg.encode()
    except MessageError:
        return None
