"""`follow drive` and `follow ptu` as real processes against emulators served by this test."""
import asyncio
import json
import os
import sys
from pathlib import Path

import pytest

from services.hardware.emulators import PioneerEmulator, PtuEmulator, PtyEndpoint, TcpEndpoint

REPO = Path(__file__).resolve().parents[2]


async def follow(*args: str, timeout: float = 40.0) -> tuple[int, str, str]:
    """Run the CLI as a child process while this event loop keeps the emulators running."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "follow", *args, env=env,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )
    out, err = await asyncio.wait_for(proc.communicate(), timeout)
    return proc.returncode, out.decode(), err.decode()


async def test_drive_over_a_simulator_url_prints_sips_then_a_summary():
    robot = PioneerEmulator(trans_accel_m_s2=2.0)
    async with TcpEndpoint(robot, port=0) as endpoint:
        code, out, err = await follow("drive", "--port", endpoint.url, "--vel", "0.4", "--rvel", "10", "--duration", "1.5", "--json")
    assert code == 0, err
    lines = [json.loads(line) for line in out.strip().splitlines()]
    *sips, summary = lines
    assert len(sips) >= 10 and summary["sips"] == len(sips)
    for key in ("x_m", "y_m", "theta_rad", "left_m_s", "right_m_s", "battery_v", "motors_enabled", "stalled"):
        assert key in sips[0] and key in summary["final"]
    assert max(s["v_m_s"] for s in sips) == pytest.approx(0.4, abs=0.01)
    assert summary["stopped"] and summary["final"]["v_m_s"] == 0.0
    assert summary["robot"]["subclass"] == "p3at"
    assert summary["final"]["x_m"] == pytest.approx(robot.x_m, abs=0.002)
    assert summary["final"]["theta_rad"] > 0
    assert not robot.is_open and not robot.motors_enabled  # stopped, disabled, CLOSEd


async def test_drive_over_a_pty_path(tmp_path):
    robot = PioneerEmulator(subclass="p3at-sh")
    link = str(tmp_path / "robot")
    async with PtyEndpoint(robot, link):
        code, out, err = await follow("drive", "--port", link, "--vel", "-0.2", "--duration", "0.6", "--json")
    assert code == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["robot"]["subclass"] == "p3at-sh" and summary["final"]["x_m"] < 0


def _served(transport, robot, tmp_path):
    if transport == "pty":
        link = str(tmp_path / "robot")
        return PtyEndpoint(robot, link), lambda: link
    endpoint = TcpEndpoint(robot, port=0)
    return endpoint, lambda: endpoint.url


@pytest.mark.parametrize("transport", ["pty", "tcp"])
async def test_drive_waits_for_a_real_stop_on_a_peer_that_always_sends_0x32(tmp_path, transport):
    """Issue 16 item 1: a peer whose SIP type byte is always 0x32 and whose wheels brake at
    0.3 m/s^2 (2 s from 0.6 m/s): `follow drive` waits until the wheels report zero, and
    only then disables the motors and CLOSEs."""
    robot = PioneerEmulator(type_byte_tracks_motion=False, trans_accel_m_s2=0.3)
    endpoint, port = _served(transport, robot, tmp_path)
    async with endpoint:
        code, out, err = await follow("drive", "--port", port(), "--vel", "0.6", "--duration", "2.5", "--json")
    assert code == 0, err
    *sips, summary = [json.loads(line) for line in out.strip().splitlines()]
    assert max(s["v_m_s"] for s in sips) == pytest.approx(0.6, abs=0.01)  # it did reach full speed
    assert summary["stopped"] and summary["stop"]["outcome"] == "stopped"
    assert summary["stop"]["waited_s"] >= 1.5  # braking from 0.6 m/s at 0.3 m/s^2 takes 2 s
    assert summary["stop"]["v_m_s"] == 0.0 and summary["final"]["v_m_s"] == 0.0
    [disable] = [c for c in robot.commands_named("ENABLE") if c.arg == 0]
    assert disable.v_m_s == 0.0  # the robot stood still when the motors were disabled
    assert not robot.commands_named("E_STOP") and not robot.is_open


async def test_drive_e_stops_a_robot_still_moving_at_the_timeout(tmp_path):
    robot = PioneerEmulator(type_byte_tracks_motion=False, trans_accel_m_s2=0.3)
    endpoint, port = _served("tcp", robot, tmp_path)
    async with endpoint:
        code, out, err = await follow("drive", "--port", port(), "--vel", "0.6", "--duration", "2.5", "--stop-timeout", "0.5",
                                      "--json")
    assert code == 0, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert not summary["stopped"] and summary["stop"]["outcome"] == "e_stop"
    assert "E_STOP" in err
    [e_stop] = robot.commands_named("E_STOP")
    assert e_stop.v_m_s > 0.3  # it was still moving: STOP alone had not stopped it yet
    [disable] = [c for c in robot.commands_named("ENABLE") if c.arg == 0]
    assert disable.v_m_s == 0.0 and disable.t_s > e_stop.t_s


async def test_drive_missing_port_exits_2_with_one_line(tmp_path):
    code, out, err = await follow("drive", "--port", str(tmp_path / "no-such-port"), "--json")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "cannot open" in err
    code, _, err = await follow("drive", "--port", "/dev/null", "--duration", "-1")
    assert code == 2 and len(err.strip().splitlines()) == 1


async def test_ptu_moves_and_reports(tmp_path):
    unit = PtuEmulator(pan_resolution_arcsec=92.5714)
    link = str(tmp_path / "ptu")
    async with PtyEndpoint(unit, link):
        code, out, err = await follow("ptu", "--port", link, "--pan", "25", "--tilt", "-5", "--speed", "60", "--json")
        assert code == 0, err
        result = json.loads(out.strip().splitlines()[-1])
        assert result["resolution_deg"]["pan"] == pytest.approx(92.5714 / 3600)
        assert result["pan_deg"] == pytest.approx(25.0, abs=92.5714 / 3600)
        assert result["tilt_deg"] == pytest.approx(-5.0, abs=185.1428 / 3600)
        assert result["limits_deg"]["tilt"][0] == pytest.approx(-907 * 185.1428 / 3600)
        code, out, err = await follow("ptu", "--port", link, "--pan", "175", "--json")
        assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "outside" in err
    assert unit.pan_rad == pytest.approx(0.4363, abs=0.001)  # the refused move did not happen


async def test_standalone_emulators_serve_tcp_and_pty(tmp_path):
    from follow.supervisor import free_port
    from services.hardware.pioneer import PioneerDriver
    from services.hardware.ptu_d46 import PtuD46

    port, ptu_link = free_port(), str(tmp_path / "ptu")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "services.hardware.emulators", "--pioneer-tcp", str(port), "--ptu-link", ptu_link,
        env=env, stderr=asyncio.subprocess.PIPE,
    )
    try:
        ready = []
        while len(ready) < 2:
            line = (await asyncio.wait_for(proc.stderr.readline(), 20)).decode()
            assert line, "the emulators exited early"
            if line.startswith("emulator ready"):
                ready.append(line)
        driver = PioneerDriver(f"socket://127.0.0.1:{port}")
        await driver.start()
        try:
            assert (await driver.wait_sip(2.0)).battery_v > 0
        finally:
            await driver.close()
        ptu = PtuD46(ptu_link)
        await ptu.open()
        try:
            assert ptu.pan.resolution_arcsec == pytest.approx(185.1428)
        finally:
            await ptu.close()
    finally:
        proc.send_signal(2)
        await asyncio.wait_for(proc.wait(), 20)
    assert proc.returncode == 0
    assert not os.path.lexists(ptu_link)  # the symlink is cleaned up
