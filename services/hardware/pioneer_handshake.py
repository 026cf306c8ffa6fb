"""The ARCOS handshake as the Pioneer driver runs it: SYNC0, SYNC1, SYNC2, restarts, and a robot left open.

Async but port-free: the driver (pioneer.py) hands in how to send a packet and how to wait
for the next reply. Rules (AriaCoda ArRobot's connection sequence, shared/docs/protocols.md):
each SYNCn is answered by its echo within ``timeout_s`` (the SYNC2 reply carries three
NUL-terminated strings: name, class, subclass); no reply or an out-of-order one restarts from
SYNC0; a SIP (or any longer packet) means the robot is still open from an earlier client:
send CLOSE, wait 0.2 s, restart. Up to ``attempts`` rounds.
"""
from __future__ import annotations

import asyncio
import logging
from typing import Awaitable, Callable, Optional

from services.hardware import arcos

log = logging.getLogger("follow.hardware.pioneer")


class HandshakeError(Exception):
    """No handshake within the attempts, or a SYNC2 reply that names no known robot."""


async def handshake(send: Callable[[bytes], None], next_reply: Callable[[float], Awaitable[Optional[bytes]]],
                    drain: Callable[[], None], *, attempts: int, timeout_s: float, port: str) -> tuple[str, str, str]:
    """Run the handshake; returns the SYNC2 reply's (name, class, subclass). ``next_reply(timeout)``
    is the next packet body or None after ``timeout``; ``drain()`` forgets replies not yet read."""
    syncs = (arcos.SYNC0, arcos.SYNC1, arcos.SYNC2)
    for attempt in range(attempts):
        drain()
        step = 0
        while step < 3:
            send(arcos.command(syncs[step]))
            body = await next_reply(timeout_s)
            if body is None:
                log.info("pioneer %s: no reply to SYNC%d (attempt %d)", port, step, attempt + 1)
                break
            if body[0] == step and (len(body) == 1 or step == 2):
                if step == 2:
                    try:
                        identity = arcos.parse_sync2(body)
                        arcos.params_for(identity[2])
                    except (arcos.PacketError, KeyError) as error:
                        raise HandshakeError(f"bad SYNC2 reply: {error}") from None
                    return identity
                step += 1
                continue
            if body[0] in arcos.SIP_TYPES or len(body) > 1:
                log.info("pioneer %s: robot still open from an earlier client: CLOSE and retry", port)
                send(arcos.command(arcos.CLOSE))
                await asyncio.sleep(0.2)
            else:
                log.info("pioneer %s: out-of-order reply %d to SYNC%d: restart", port, body[0], step)
            break
    raise HandshakeError(f"no handshake after {attempts} attempts")
