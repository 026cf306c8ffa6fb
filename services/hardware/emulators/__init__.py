"""Emulated hardware: a Pioneer P3-AT (ARCOS) and a PTU-D46 (ASCII), on ptys or TCP.

Core classes without I/O (drive them with ``feed`` / ``advance`` / ``poll_output``):

- ``PioneerEmulator(subclass="p3at", watchdog_s=2.0, sip_period_s=0.1, ...)``
- ``PtuEmulator(pan_resolution_arcsec=185.1428, ...)``

asyncio hosts (``async with PtyEndpoint(core, "/tmp/pioneer") as ep: ...``):

- ``PtyEndpoint(core, link_path, advance_hz=100.0)``: a pty behind the symlink ``link_path``
- ``TcpEndpoint(core, host="127.0.0.1", port=8101, advance_hz=100.0)``: ``socket://host:port``

Both offer ``step(dt_s)``, ``inject_noise(nbytes)``, ``drop_next(nbytes)``,
``unplug(seconds)``, ``replug()``. Standalone: ``python -m services.hardware.emulators``.
See docs/hardware.md for the full API.
"""
from services.hardware.emulators.host import PtyEndpoint, TcpEndpoint
from services.hardware.emulators.pioneer import PioneerEmulator
from services.hardware.emulators.ptu import PtuEmulator

__all__ = ["PioneerEmulator", "PtuEmulator", "PtyEndpoint", "TcpEndpoint"]
