"""Helpers shared by the hardware tests."""
import asyncio
import contextlib
import time


async def until(predicate, timeout=10.0, what="condition"):
    """Poll ``predicate`` until it holds (AssertionError after ``timeout`` s): waits, not timings."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


async def until_driving(driver, v_m_s, omega_rad_s, predicate, timeout=10.0, what="condition"):
    """Keep commanding (v, omega) every 20 ms, as a controller would, until ``predicate`` holds:
    one command alone is zeroed by the host watchdog after ``watchdog_s``."""
    deadline = time.monotonic() + timeout
    while True:
        driver.set_velocity(v_m_s, omega_rad_s)
        if predicate():
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


@contextlib.asynccontextmanager
async def ptu_on(unit, link, **driver_kw):
    """A PtyEndpoint serving ``unit`` at ``link`` and an opened PtuD46 on it."""
    from services.hardware.emulators import PtyEndpoint
    from services.hardware.ptu_d46 import PtuD46

    async with PtyEndpoint(unit, link) as endpoint:
        ptu = PtuD46(link, **driver_kw)
        await ptu.open()
        try:
            yield ptu, endpoint
        finally:
            await ptu.close()
