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
"""
from __future__ import annotations

import asyncio
import json
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Generic, Optional, TypeVar

import zenoh

from shared.messages import Message, MessageError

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

    @classmethod
    def from_env(cls, base: Optional["BusConfig"] = None) -> "BusConfig":
        """Apply FOLLOW_ROBOT, FOLLOW_ZENOH_CONNECT, FOLLOW_ZENOH_LISTEN (comma-separated),
        FOLLOW_ZENOH_CONFIG (a Zenoh config file) on top of ``base``."""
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
    """Open a Zenoh session in *this* process (sessions do not survive fork)."""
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


class Publisher:
    """Encodes and puts messages on one key, stamping ``header.seq`` when it is 0.

    With ``shared_memory`` (frames), payloads go through a Zenoh shared-memory buffer,
    which a subscriber in another local process maps instead of receiving over TCP
    (about 0.8 ms less for a 640x480x3 frame on loopback, see README). Remote
    subscribers still receive them over the network.
    """

    SHM_POOL_BYTES = 32 * 1024 * 1024

    def __init__(self, bus: "Bus", key: str, shared_memory: bool = False) -> None:
        self._bus = bus
        self.key = key
        self._pub = bus.session.declare_publisher(key)
        self.seq = 0
        self.count = 0
        self._shm = None
        if shared_memory and bus.shared_memory:
            try:
                from zenoh import shm

                self._shm = shm.ShmProvider.default_backend(self.SHM_POOL_BYTES)
                self._shm_policy = shm.GarbageCollect()
            except Exception as error:  # no /dev/shm, or a build without SHM: plain puts
                log.info("shared memory unavailable for %s: %s", key, error)

    def put(self, msg: Message) -> None:
        self.seq += 1
        if msg.header.seq == 0:
            msg.header.seq = self.seq
        if msg.header.stamp == 0.0:
            msg.header.stamp = time.time()
        if msg.header.capture_stamp == 0.0:
            msg.header.capture_stamp = msg.header.stamp
        payload = msg.encode()
        if self._shm is not None:
            try:
                buf = self._shm.alloc(len(payload), policy=self._shm_policy)
                buf[0 : len(payload)] = payload
                self._pub.put(buf)
                self.count += 1
                return
            except Exception:  # pool exhausted by slow readers: fall back to a copy
                pass
        self._pub.put(payload)
        self.count += 1

    def put_raw(self, payload: bytes) -> None:
        """Put bytes as they are (recording replay and fault injection only)."""
        self._pub.put(payload)

    def undeclare(self) -> None:
        try:
            self._pub.undeclare()
        except Exception:  # already closed with the session
            pass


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

    def subscribe(self, key: str, msg_type: type[M], callback: Callable[[M], None]) -> None:
        """Call ``callback(msg)`` in the asyncio loop for every valid ``msg_type`` on ``key``.

        Invalid payloads are counted in ``rejected`` and dropped.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            if self._closed:
                return
            sample_key = str(sample.key_expr)
            try:
                msg = msg_type.decode(sample.payload.to_bytes())
            except MessageError as error:
                self._reject(sample_key, error)
                return
            try:
                self.loop.call_soon_threadsafe(callback, msg)
            except RuntimeError:  # loop closed during shutdown
                pass

        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def subscribe_raw(self, key: str, callback: Callable[[str, bytes], None]) -> None:
        """``callback(key, payload)`` in the loop for every sample, undecoded (recorders, monitors)."""

        def on_sample(sample: zenoh.Sample) -> None:
            if self._closed:
                return
            item = (str(sample.key_expr), sample.payload.to_bytes())
            try:
                self.loop.call_soon_threadsafe(callback, *item)
            except RuntimeError:
                pass

        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def latest(self, key: str, msg_type: type[M]) -> Latest[M]:
        slot: Latest[M] = Latest()
        self.subscribe(key, msg_type, slot._set)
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
        try:
            self.session.close()
        except Exception as error:  # pragma: no cover
            log.warning("closing zenoh session: %s", error)
