"""The PTU-D46 driver against the emulated unit over a real pseudo-terminal."""
import asyncio
import math

import pytest
from hw_helpers import ptu_on

from services.hardware.emulators import PtuEmulator, PtyEndpoint
from services.hardware.ptu_d46 import PtuD46, PtuError, PtuLimitError, PtuLinkError

ARCSEC = math.pi / (180 * 3600)


@pytest.fixture
def link(tmp_path):
    return str(tmp_path / "ptu")


async def test_open_queries_resolution_and_limits_instead_of_assuming(link):
    # a unit in half-step pan mode with narrowed limits: nothing here is a D46 default
    unit = PtuEmulator(pan_resolution_arcsec=92.5714, tilt_resolution_arcsec=46.2857,
                       pan_limits_counts=(-2000, 1500), tilt_limits_counts=(-600, 300), max_speed_counts_s=2500)
    async with ptu_on(unit, link) as (ptu, _):
        assert not unit.echo and unit.terse and unit.immediate and not unit.velocity_mode
        assert ptu.pan.resolution_arcsec == 92.5714 and ptu.tilt.resolution_arcsec == 46.2857
        assert (ptu.pan.min_counts, ptu.pan.max_counts) == (-2000, 1500)
        assert (ptu.tilt.min_counts, ptu.tilt.max_counts) == (-600, 300)
        assert ptu.pan.max_speed_counts_s == 2500
        assert ptu.sent[:5] == ["ED", "FT", "CI", "I", "LE"]
        assert {"PR", "TR", "PN", "PX", "TN", "TX"} <= set(ptu.sent)
        # degrees -> counts with the queried resolution
        await ptu.set_position(math.radians(10.0), math.radians(-3.0))
        assert unit.pan.target == round(10.0 * 3600 / 92.5714)
        assert unit.tilt.target == round(-3.0 * 3600 / 46.2857)
        reached = await ptu.move_and_wait(math.radians(-20.0), math.radians(2.0), timeout_s=10)
        assert reached[0] == pytest.approx(math.radians(-20.0), abs=92.5714 * ARCSEC)
        assert reached[1] == pytest.approx(math.radians(2.0), abs=46.2857 * ARCSEC)
        # the unit reports whole counts; its continuous position may still be within the last count
        assert unit.pan_rad == pytest.approx(reached[0], abs=92.5714 * ARCSEC)
        assert unit.tilt_rad == pytest.approx(reached[1], abs=46.2857 * ARCSEC)


async def test_limits_are_enforced_before_sending(link):
    unit = PtuEmulator()
    async with ptu_on(unit, link) as (ptu, _):
        sent = len(unit.commands_received)
        with pytest.raises(PtuLimitError, match="outside"):
            await ptu.set_position(math.radians(170.0), 0.0)  # D46 pan stops at about 159 deg
        with pytest.raises(PtuLimitError):
            await ptu.set_position(0.0, float("nan"))
        assert len(unit.commands_received) == sent  # nothing reached the unit
        pan, tilt = await ptu.set_position(math.radians(170.0), math.radians(-80.0), clamp=True)
        assert unit.pan.target == 3090 and unit.tilt.target == -907
        assert pan == pytest.approx(3090 * 185.1428 * ARCSEC) and tilt == pytest.approx(-907 * 185.1428 * ARCSEC)


async def test_device_errors_surface_with_the_units_text(link):
    unit = PtuEmulator()
    async with ptu_on(unit, link) as (ptu, _):
        with pytest.raises(PtuError) as caught:
            await ptu.command("PP99999")
        assert caught.value.text == "Maximum"
        with pytest.raises(PtuError) as caught:
            await ptu.command("XYZ")
        assert caught.value.text == "Illegal command"
        assert ptu.errors == 2
        assert await ptu.query_int("PP") == 0  # the link is still in step after errors


async def test_speed_setting_in_rad_s(link):
    unit = PtuEmulator()
    async with ptu_on(unit, link) as (ptu, _):
        await ptu.set_speed(math.radians(30.0), math.radians(10.0))
        assert unit.pan.speed == round(30.0 * 3600 / 185.1428)
        assert unit.tilt.speed == round(10.0 * 3600 / 185.1428)
        await ptu.set_speed(math.radians(10000.0))  # clamped to the queried PU
        assert unit.pan.speed == 2900


async def test_noise_lines_are_counted_and_the_link_recovers(link):
    unit = PtuEmulator()
    async with ptu_on(unit, link, timeout_s=0.5) as (ptu, endpoint):
        endpoint.inject(b"garbage line without a marker\r\n")
        endpoint.inject(b"* 77\r\n")  # an answer nobody asked for
        await asyncio.sleep(0.1)
        assert await ptu.query_int("TP") == 0  # stale lines are dropped, not taken as the reply
        assert ptu.rejected_lines >= 2
        endpoint.inject_noise(40, direction="to_device")  # the unit answers noise with errors
        await asyncio.sleep(0.1)
        assert await ptu.query_int("PP") == 0


async def test_unopenable_and_vanished_ports(tmp_path, link):
    with pytest.raises(PtuLinkError, match="cannot open"):
        await PtuD46(str(tmp_path / "none")).open()
    unit = PtuEmulator()
    async with PtyEndpoint(unit, link) as endpoint:
        ptu = PtuD46(link, timeout_s=0.5)
        await ptu.open()
        endpoint.unplug(0.5)
        with pytest.raises(PtuLinkError):
            for _ in range(20):
                await ptu.get_position()
                await asyncio.sleep(0.05)
        await asyncio.sleep(0.7)
        await ptu.open()  # the same path again, a new pty behind it
        assert await ptu.get_position() == (0.0, 0.0)
        await ptu.close()
