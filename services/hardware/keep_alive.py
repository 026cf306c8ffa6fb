"""The Pioneer driver's keep-alive loop: one connected session, a writer's step every command period.

Every ``command_period_s`` (sooner when the command schedule wants it), until the link
fails or the driver closes:

- the link's health: a failed port, or no SIP for ``sip_timeout_s``, ends the session
  (:class:`~services.hardware.link.LinkLost`; the driver reconnects);
- a CONFIG request left without a reply for 2 s is warned about once (the firmware
  watchdog is then unknown);
- the stop guardian (guard.py): a dead one is replaced, a live one gets its heartbeat
  (the longest gap between two is kept in ``beat_gap_max_s``);
- the command schedule's step (command_schedule.py): the host watchdog's stop, VEL + RVEL
  or PULSE, sent.

It runs on the driver's own state (pioneer.py), split out of the driver for size: the
driver owns the link and the guardian, this loop reads them and writes through
``driver._send``.
"""
from __future__ import annotations

import asyncio
import logging
import time

from services.hardware.link import LinkLost

log = logging.getLogger("follow.hardware.pioneer")

#: how long a CONFIG request may stay without a reply before the unknown firmware watchdog is warned about
CONFIG_REPLY_S = 2.0


async def keep_alive(driver) -> None:
    """Run one session of ``driver`` (a connected pioneer.PioneerDriver; not imported here,
    which imports this) until it closes (returns) or its link fails (LinkLost)."""
    cfg = driver.config
    while not driver._closing:
        if driver._link_down.is_set():
            raise LinkLost(str(driver._link_error))
        now = time.monotonic()
        if now - driver._last_sip_t > cfg.sip_timeout_s:
            raise LinkLost(f"no SIP for {now - driver._last_sip_t:.1f} s")
        if driver._config_asked_t is not None and now - driver._config_asked_t > CONFIG_REPLY_S:
            driver._config_asked_t = None
            log.warning("pioneer %s: no CONFIG packet in reply: the firmware watchdog is unknown (2 s as shipped); "
                        "an unplugged cable leaves the robot driving until it fires", driver.port)
        guard = driver.guard
        if guard is not None and guard.process.poll() is not None:
            # someone killed the guardian: this session would be unguarded
            driver.guard_failures += 1
            log.error("pioneer %s: stop guardian pid %d died (%s): starting another", driver.port, guard.pid,
                      guard.process.returncode)
            driver.guard = None
            driver._start_guard()
        if driver.guard is not None:
            if driver._last_beat_t is not None:
                driver.beat_gap_max_s = max(driver.beat_gap_max_s, now - driver._last_beat_t)
            driver._last_beat_t = now
            driver.guard.beat()
        data, watchdog_fired = driver.schedule.tick(now)
        if watchdog_fired:
            log.warning("pioneer %s: no fresh velocity command for %.2f s: stopping", driver.port, cfg.watchdog_s)
        if data:
            driver._send(data)
        try:
            await asyncio.wait_for(driver._link_down.wait(), driver.schedule.wait_s(time.monotonic(), cfg.command_period_s))
        except asyncio.TimeoutError:
            pass
