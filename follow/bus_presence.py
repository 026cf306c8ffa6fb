"""Who is on the bus: the robot names seen and whether any Zenoh peer answers, for the one-line
hint ``follow monitor`` and ``follow record`` give when nothing arrived on ``follow/<robot>/**``.

A robot is "seen" when any of its services holds a liveliness token (``follow/<robot>/alive/*``)
or publishes a heartbeat (``follow/<robot>/diag/*``): both cheap (no frames), and together
they cover services and tools that publish without a token. The Zenoh callbacks only add names
to a set (no loop needed); read :attr:`BusPresence.robots` afterwards.
"""
from __future__ import annotations

import threading


class BusPresence:
    """Watches ``follow/*/alive/*`` and ``follow/*/diag/*`` on an open :class:`shared.bus.Bus`
    opened with ``cfg`` (a :class:`shared.bus.BusConfig`)."""

    def __init__(self, bus, cfg) -> None:
        self._bus = bus
        self._cfg = cfg
        self._lock = threading.Lock()
        self._robots: set[str] = set()
        session = bus.session
        self._entities = [session.liveliness().declare_subscriber("follow/*/alive/*", self._on_sample, history=True),
                          session.declare_subscriber("follow/*/diag/*", self._on_sample)]

    def _on_sample(self, sample) -> None:
        parts = str(sample.key_expr).split("/")
        if len(parts) >= 3:
            with self._lock:
                self._robots.add(parts[1])

    @property
    def robots(self) -> list[str]:
        with self._lock:
            return sorted(self._robots)

    def peers(self) -> int:
        """Zenoh routers and peers this session is connected to right now."""
        info = self._bus.session.info
        return len(list(info.routers_zid())) + len(list(info.peers_zid()))

    def hint(self, keys: list[str] | None = None) -> str:
        """:func:`nothing_seen` for this bus now."""
        cfg = self._cfg
        return nothing_seen(cfg.robot, list(cfg.connect) or [cfg.zenoh_config_file], self.robots, self.peers(), keys)

    def close(self) -> None:
        for entity in self._entities:
            try:
                entity.undeclare()
            except Exception:  # the session may be closing already
                pass
        self._entities = []


def nothing_seen(robot: str, endpoints: list[str], robots_seen: list[str], peers: int,
                 keys: list[str] | None = None) -> str:
    """The hint: nothing on ``keys`` (default ``follow/<robot>/**``) at ``endpoints``, and what
    was there instead."""
    where = ", ".join(e for e in endpoints if e) or "the configured Zenoh endpoints"
    text = f"nothing seen on {', '.join(keys or [f'follow/{robot}/**'])} at {where}"
    others = [r for r in robots_seen if r != robot]
    if others:
        return f"{text}; robots seen there: {', '.join(others)} (--robot NAME)"
    if peers == 0:
        return f"{text}: no Zenoh peer answers there (is `follow run` or `follow sim` running? --connect ENDPOINT)"
    return f"{text}; no robot seen there either (a hub without services?)"
