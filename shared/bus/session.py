"""The bus session: where the bus lives (:class:`BusConfig`), opening Zenoh, and :class:`Bus`.

:class:`Bus` is an open Zenoh session bound to an asyncio loop: it declares publishers
(:mod:`shared.bus.frames`), subscribes with strict decoding in Zenoh's threads (a payload
that is not a valid message is counted in ``rejected`` and logged, rate-limited, never
delivered), and hands messages to the loop with ``loop.call_soon_threadsafe``.
"""
from __future__ import annotations

import asyncio
import json
import logging
import os
import threading
import time
from typing import Callable, Optional, TypeVar

import msgspec
import zenoh

from shared.bus.bridge import call_in_loop
from shared.bus.frames import NOT_A_REF, FrameRefs, Publisher, WholeFrames, unfull
from shared.bus.latest import Latest
from shared.cpus import pin_this_thread
from shared.messages import Frame, Message, MessageError

log = logging.getLogger("follow.bus")

DEFAULT_HUB = "tcp/127.0.0.1:7447"

M = TypeVar("M", bound=Message)


class BusConfig(msgspec.Struct, forbid_unknown_fields=True):
    """Where the bus lives (the ``[bus]`` section). ``connect``/``listen`` are Zenoh endpoint strings."""

    robot: str = "robot"
    connect: list[str] = msgspec.field(default_factory=lambda: [DEFAULT_HUB])
    listen: list[str] = msgspec.field(default_factory=lambda: ["tcp/127.0.0.1:0"])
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
        self.frame_refs = FrameRefs(loop)
        self._lock = threading.Lock()
        self._closed = False

    @classmethod
    def open(cls, cfg: BusConfig, loop: Optional[asyncio.AbstractEventLoop] = None) -> "Bus":
        loop = loop or asyncio.get_running_loop()
        return cls(open_session(cfg), cfg.robot, loop, cfg.shared_memory)

    @property
    def frames_overwritten(self) -> int:
        """Frame refs whose ring slot was rewritten before this bus read it."""
        return self.frame_refs.overwritten

    @property
    def frame_refs_unreadable(self) -> int:
        """Frame refs naming a ring not on this host."""
        return self.frame_refs.unreadable

    # -- publishing ---------------------------------------------------------
    def publisher(self, key: str, shared_memory: bool = False) -> Publisher:
        pub = Publisher(self.session, key, shared_memory and self.shared_memory)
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
            try:  # inline, not call_in_loop: on every frame's path, where a call costs ~10 us (docs/bus.md)
                self.loop.call_soon_threadsafe(callback, msg)
            except RuntimeError:  # loop closed during shutdown
                pass

        def on_sample(sample: zenoh.Sample) -> None:
            if self._closed:
                return
            sample_key, payload = str(sample.key_expr), sample.payload.to_bytes()
            try:
                msg = self.frame_refs.resolve(sample_key, payload, whole, copy) if frames else NOT_A_REF
                if msg is NOT_A_REF:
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
                self._reject(unfull(str(sample.key_expr)), error)
                return
            deliver(msg)

        whole = self._whole_frames(on_whole) if frames else None
        if whole is not None:
            self._declared.append(whole)
        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def subscribe_raw(self, key: str, callback: Callable[[str, bytes], None]) -> None:
        """``callback(key, payload)`` in the loop for every sample, undecoded (recorders, monitors).

        A :class:`FrameRef` is the one exception: the callback gets the whole frame's
        payload, as if it had been put whole."""

        def deliver(sample_key: str, payload: bytes) -> None:
            call_in_loop(self.loop, callback, sample_key, payload)

        def on_sample(sample: zenoh.Sample) -> None:
            if self._closed:
                return
            sample_key, payload = str(sample.key_expr), sample.payload.to_bytes()
            try:
                frame = self.frame_refs.resolve(sample_key, payload, whole)
            except MessageError:  # a malformed ref: raw consumers get it as it is
                frame = NOT_A_REF
            if frame is not None:
                deliver(sample_key, payload if frame is NOT_A_REF else frame.encode())

        def on_whole(sample: zenoh.Sample) -> None:
            if not self._closed:
                deliver(unfull(str(sample.key_expr)), sample.payload.to_bytes())

        whole = self._whole_frames(on_whole)
        self._declared.append(whole)
        self._declared.append(self.session.declare_subscriber(key, on_sample))

    def _whole_frames(self, on_whole: Callable[[zenoh.Sample], None]) -> WholeFrames:
        return WholeFrames(self.session, self.loop, lambda: self._closed, on_whole)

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
            call_in_loop(self.loop, on_change, *item)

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
        self.frame_refs.close()
        try:
            self.session.close()
        except Exception as error:  # pragma: no cover
            log.warning("closing zenoh session: %s", error)
