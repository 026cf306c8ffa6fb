"""The stop guardian (services/hardware/guard.py) and the firmware watchdog in the CONFIG packet,
over real pseudo-terminals and real processes."""
import asyncio
import logging
import os
import signal
import sys
from pathlib import Path

import pytest
from hw_helpers import until

from services.hardware import arcos, guard
from services.hardware.emulators import PioneerEmulator, PtyEndpoint, TcpEndpoint
from services.hardware.guard import StopGuard
from services.hardware.pioneer import PioneerConfig, PioneerDriver
from shared.bus import Bus, BusConfig
from shared.messages import VelocityCommand, header

REPO = Path(__file__).resolve().parents[2]
FAST = PioneerConfig(sync_timeout_s=0.5, reconnect_min_s=0.05, reconnect_max_s=0.4)


def commands_in(data: bytes) -> list[tuple[int, object]]:
    return [arcos.decode_command(body) for body in arcos.PacketReader(arcos.command_body_fault).feed(data)]


def read_all(fd: int, timeout_s: float = 3.0) -> bytes:
    """Everything written to the pty master ``fd`` until it stays quiet for 0.3 s."""
    import select

    out = b""
    deadline_quiet = 0.3
    while True:
        ready, _, _ = select.select([fd], [], [], deadline_quiet if out else timeout_s)
        if not ready:
            return out
        try:
            out += os.read(fd, 1024)
        except OSError:
            return out


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    yield master, slave
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


STOP_SEQUENCE = [(arcos.VEL, 0), (arcos.RVEL, 0), (arcos.STOP, None)] * guard.REPEATS


@pytest.mark.parametrize("how", ["parent gone", "SIGTERM", "SIGABRT"])
def test_guardian_stops_on_eof_and_on_sigterm(pty_pair, how):
    master, slave = pty_pair
    keeper = StopGuard.spawn(slave, "pty")
    assert read_all(master, 0.3) == b""  # guarding: nothing written
    _wait_handlers(keeper.pid)
    if how.startswith("SIG"):
        keeper.process.send_signal(signal.Signals[how])
    else:
        os.close(keeper._write_fd)  # what the kernel does when the service dies
        keeper._write_fd = None
    assert commands_in(read_all(master)) == STOP_SEQUENCE
    assert keeper.wait(5.0) == 0


def test_guardian_stops_a_silent_service_once_and_keeps_guarding(pty_pair):
    master, slave = pty_pair
    keeper = StopGuard.spawn(slave, "pty", silence_s=1.0)  # long beside the 50 ms beats: no timing here
    _wait_handlers(keeper.pid)
    for _ in range(20):  # beating: nothing happens
        keeper.beat()
        assert read_all(master, 0.05) == b""
    # the beats stop (the service is SIGSTOPped or hung): one STOP, however long it lasts
    assert commands_in(read_all(master, 3.0)) == STOP_SEQUENCE
    assert read_all(master, 0.8) == b""
    # it runs again, then stops again: re-armed; then it dies: the EOF stop
    for _ in range(5):
        keeper.beat()
        assert read_all(master, 0.05) == b""
    assert commands_in(read_all(master, 3.0)) == STOP_SEQUENCE
    os.close(keeper._write_fd)
    keeper._write_fd = None
    assert commands_in(read_all(master)) == STOP_SEQUENCE
    assert keeper.wait(5.0) == 0


def test_guardian_dismissed_quietly_ignores_sigint(pty_pair):
    master, slave = pty_pair
    keeper = StopGuard.spawn(slave, "pty")
    assert os.getsid(keeper.pid) == keeper.pid  # its own session: no terminal signals reach it
    _wait_handlers(keeper.pid)
    keeper.process.send_signal(signal.SIGINT)  # a terminal's Ctrl-C is the service's business
    assert read_all(master, 0.5) == b""
    keeper.dismiss()
    assert keeper.wait(5.0) == 0
    assert read_all(master, 0.5) == b""


def test_config_packet_round_trip_and_refusals():
    robot = PioneerEmulator(watchdog_s=0.4)
    packet = arcos.build_config(robot.robot_config())
    (body,) = arcos.PacketReader(arcos.server_body_fault).feed(packet)
    config = arcos.parse_config(body)
    assert config == robot.robot_config()
    assert config.watchdog_ms == 400 and config.watchdog_s == 0.4 and config.subtype == "p3at"
    cut = body[: body.index(b"follow-emulator")]  # ends inside the strings
    for bad in (b"", bytes([arcos.SIP_STOPPED]) + body[1:], cut, body[: len(body) - 31]):
        with pytest.raises(arcos.PacketError):
            arcos.parse_config(bad)


async def test_driver_reads_the_firmware_watchdog_and_warns(tmp_path, caplog):
    for watchdog_s, warned in ((2.0, True), (0.4, False)):
        link = str(tmp_path / f"p3at-{watchdog_s}")
        robot = PioneerEmulator(watchdog_s=watchdog_s)
        caplog.clear()
        async with PtyEndpoint(robot, link):
            driver = PioneerDriver(link, FAST)
            with caplog.at_level(logging.INFO, logger="follow.hardware.pioneer"):
                await driver.start()
                try:
                    await until(lambda: driver.robot_config is not None, what="the CONFIG packet")
                    assert driver.robot_config.watchdog_ms == round(watchdog_s * 1000)
                    assert driver.schedule.pulse_s == pytest.approx(min(FAST.pulse_s, watchdog_s / 3))
                    # the keep-alive holds a short firmware watchdog off while nothing changes
                    driver.set_velocity(0.0, 0.0)
                    await asyncio.sleep(1.0)
                    assert robot.watchdog_trips == 0
                finally:
                    await driver.close()
        warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING and "firmware watchdog" in r.getMessage()]
        assert bool(warnings) == warned, warnings
        if warned:
            assert "2000 ms" in warnings[0] and "ARCOScf" in warnings[0] and "WatchDog" in warnings[0]


class _NoConfigRobot(PioneerEmulator):
    """A robot that ignores the CONFIG command (an older firmware or a simulator)."""

    def _command(self, number, arg):
        if number != arcos.CONFIG:
            super()._command(number, arg)


async def test_driver_warns_when_no_config_packet_answers(tmp_path, caplog):
    link = str(tmp_path / "p3at")
    async with PtyEndpoint(_NoConfigRobot(), link):
        driver = PioneerDriver(link, FAST)
        with caplog.at_level(logging.WARNING, logger="follow.hardware.pioneer"):
            await driver.start()
            try:
                await until(lambda: any("no CONFIG packet" in r.getMessage() for r in caplog.records),
                            what="the warning")
                assert driver.robot_config is None and driver.schedule.pulse_s == FAST.pulse_s
            finally:
                await driver.close()


async def test_driver_replaces_a_dead_guardian_and_dismisses_it_on_close(tmp_path):
    link = str(tmp_path / "p3at")
    robot = PioneerEmulator(watchdog_s=30.0)
    async with PtyEndpoint(robot, link):
        driver = PioneerDriver(link, PioneerConfig(sync_timeout_s=0.5, stop_guard=True))
        await driver.start()
        try:
            first = driver.guard
            assert first is not None and driver.guard_spawns == 1
            first.process.kill()
            await until(lambda: driver.guard is not None and driver.guard is not first, what="a new guardian")
            assert driver.guard_spawns == 2 and driver.guard_failures == 1
            second = driver.guard
        finally:
            await driver.close()
        assert driver.guard is None and second.wait(5.0) == 0  # dismissed: a clean exit
        assert not robot.is_open and robot.watchdog_trips == 0


async def test_guardian_on_a_simulator_url_stops_over_tcp():
    robot = PioneerEmulator(watchdog_s=30.0, trans_accel_m_s2=5.0)
    async with TcpEndpoint(robot, port=0) as endpoint:
        driver = PioneerDriver(endpoint.url, PioneerConfig(sync_timeout_s=0.5, stop_guard=True))
        await driver.start()
        try:
            assert driver.guard is not None  # the socket's descriptor
            driver.set_velocity(0.4, 0.0)
            await until(lambda: robot.target_v_m_s == pytest.approx(0.4), what="VEL over TCP")
            _wait_handlers(driver.guard.pid)
            driver.guard.process.send_signal(signal.SIGTERM)  # as systemd would
            await until(lambda: robot.commands_named("STOP"), what="the guardian's STOP over TCP")
            assert robot.target_v_m_s == 0.0
        finally:
            driver.set_velocity(0.0, 0.0)
            await driver.close()


async def test_sigkilled_hardware_service_is_stopped_by_its_guardian(tmp_path, hub_endpoint):
    """The real service on a real pty, SIGKILLed while driving: its guardian sends STOP, long
    before the (here 30 s) firmware watchdog, and exits."""
    robot = PioneerEmulator(watchdog_s=30.0, trans_accel_m_s2=5.0)
    link = str(tmp_path / "p3at")
    bus = Bus.open(BusConfig(robot="guardtest", connect=[], listen=[hub_endpoint]))
    cmd_vel = bus.publisher(bus.keys.cmd_vel)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    log_path = tmp_path / "hardware.log"
    async with PtyEndpoint(robot, link):
        with open(log_path, "wb") as log_file:
            child = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "services.hardware", "--robot", "guardtest",
                "--connect", hub_endpoint, "--listen", "tcp/127.0.0.1:0",
                "--set", f'hardware.pioneer_port="{link}"', "--set", "hardware.watchdog_s=5.0",
                env=env, stdin=asyncio.subprocess.DEVNULL, stderr=log_file, start_new_session=True,
            )
        try:
            async def drive_until(predicate, what):
                for _ in range(300):
                    if predicate():
                        return
                    cmd_vel.put(VelocityCommand(header(0), v_m_s=0.4, omega_rad_s=0.1))
                    await asyncio.sleep(0.1)
                raise AssertionError(f"timed out waiting for {what}: {log_path.read_text()[-2000:]}")

            await drive_until(lambda: robot.target_v_m_s == pytest.approx(0.4), "the service to drive")
            guardian_pid = _guardian_of(child.pid)
            assert guardian_pid is not None, "no guardian process under the service"
            stops_before = len(robot.commands_named("STOP"))
            child.send_signal(signal.SIGKILL)
            await child.wait()
            await until(lambda: len(robot.commands_named("STOP")) > stops_before, timeout=5, what="the guardian's STOP")
            assert robot.target_v_m_s == 0.0 and robot.target_omega_rad_s == 0.0
            assert robot.watchdog_trips == 0 and robot.is_open  # not the firmware; no CLOSE either
            await until(lambda: not os.path.exists(f"/proc/{guardian_pid}") or _zombie(guardian_pid), what="the guardian to exit")
            assert "parent gone: sent STOP" in log_path.read_text()
        finally:
            bus.close()
            if child.returncode is None:
                child.kill()
                await child.wait()


async def test_clean_shutdown_dismisses_the_guardian(tmp_path, hub_endpoint):
    robot = PioneerEmulator(watchdog_s=30.0)
    link = str(tmp_path / "p3at")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    async with PtyEndpoint(robot, link):
        child = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "services.hardware", "--robot", "guardtest2",
            "--connect", hub_endpoint, "--listen", "tcp/127.0.0.1:0", "--set", f'hardware.pioneer_port="{link}"',
            env=env, stdin=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
        )
        bus = Bus.open(BusConfig(robot="guardtest2", connect=[], listen=[hub_endpoint]))
        try:
            await until(lambda: robot.is_open and _guardian_of(child.pid) is not None, timeout=20, what="a connected service")
            guardian_pid = _guardian_of(child.pid)
            child.send_signal(signal.SIGTERM)
            _, err = await asyncio.wait_for(child.communicate(), 20)
        finally:
            bus.close()
        assert child.returncode == 0, err.decode()[-2000:]
        await until(lambda: not robot.is_open, what="the service's CLOSE")
        assert "parent gone" not in err.decode() and "SIGTERM" not in err.decode()  # the guardian left quietly
        await until(lambda: not os.path.exists(f"/proc/{guardian_pid}") or _zombie(guardian_pid), what="the guardian to exit")


def _wait_handlers(pid: int, timeout_s: float = 10.0) -> None:
    """Until the guardian has installed its signal handlers (SIGINT ignored, SIGTERM caught)."""
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with open(f"/proc/{pid}/status") as f:
            fields = dict(line.split(":", 1) for line in f if ":" in line)
        ignored, caught = int(fields["SigIgn"], 16), int(fields["SigCgt"], 16)
        if ignored & (1 << (signal.SIGINT - 1)) and all(caught & (1 << (sig - 1)) for sig in guard.STOP_SIGNALS):
            return
        time.sleep(0.01)
    raise AssertionError("the guardian never installed its handlers")


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except OSError:
        return []


def _guardian_of(pid: int) -> int | None:
    for child in _children(pid):
        try:
            with open(f"/proc/{child}/cmdline", "rb") as f:
                if b"services.hardware.guard" in f.read():
                    return child
        except OSError:
            pass
    return None


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True
