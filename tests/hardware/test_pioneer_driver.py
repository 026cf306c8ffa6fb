"""The Pioneer driver against the emulated P3-AT over real pseudo-terminals (and TCP)."""
import asyncio
import math
import time

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from hw_helpers import until, until_driving
import serial_asyncio

from services.hardware import arcos
from services.hardware.emulators import PioneerEmulator, PtyEndpoint, TcpEndpoint
from services.hardware.pioneer import PioneerConfig, PioneerDriver, PioneerError
from shared.platform import SpeedLimits

FAST = PioneerConfig(sync_timeout_s=0.5, reconnect_min_s=0.05, reconnect_max_s=0.4)


class Recording:
    """Wraps an emulator core and keeps every byte the host sent to it."""

    def __init__(self, core):
        self.core = core
        self.raw = bytearray()

    def feed(self, data):
        self.raw += data
        self.core.feed(data)

    def advance(self, dt):
        self.core.advance(dt)

    def poll_output(self):
        return self.core.poll_output()


@pytest.fixture
def link(tmp_path):
    return str(tmp_path / "p3at")


async def test_handshake_and_commands_byte_exact(link):
    robot = Recording(PioneerEmulator())
    async with PtyEndpoint(robot, link):
        driver = PioneerDriver(link, FAST)
        await driver.start()
        try:
            assert driver.identity == ("follow-emulator", "Pioneer", "p3at")
            opening = b"".join(
                [
                    bytes.fromhex("FA FB 03 00 00 00"),  # SYNC0
                    arcos.command(arcos.SYNC1),
                    arcos.command(arcos.SYNC2),
                    arcos.command(arcos.OPEN),
                    arcos.command(arcos.PULSE),
                    bytes.fromhex("FA FB 06 04 3B 01 00 05 3B"),  # ENABLE 1
                ]
            )
            assert bytes(robot.raw[: len(opening)]) == opening
            mark = len(robot.raw)
            driver.set_velocity(0.3, 0.0)
            await until(lambda: robot.core.target_v_m_s == pytest.approx(0.3), what="VEL to arrive")
            vel_300 = bytes.fromhex("FA FB 06 0B 3B 2C 01 37 3C")
            assert vel_300 + arcos.command(arcos.RVEL, 0) in bytes(robot.raw[mark:])
            driver.set_velocity(-0.25, math.radians(-20))
            await until(lambda: robot.core.target_omega_rad_s == pytest.approx(math.radians(-20)), what="RVEL")
            assert arcos.command(arcos.VEL, -250) + bytes.fromhex("FA FB 06 15 1B 14 00 29 1B")  # RVEL -20 in bytes(robot.raw)
            mark = len(robot.raw)
            await driver.stop()
            await until(lambda: len(robot.raw) > mark)
            assert bytes(robot.raw[mark : mark + 6]) == arcos.command(arcos.STOP)
            mark = len(robot.raw)
            await driver.e_stop()
            await until(lambda: len(robot.raw) > mark)
            assert bytes(robot.raw[mark : mark + 6]) == arcos.command(arcos.E_STOP)
        finally:
            mark = len(robot.raw)
            await driver.close()
        await until(lambda: not robot.core.is_open, what="CLOSE")
        assert bytes(robot.raw[mark:]).endswith(arcos.command(arcos.STOP) + arcos.command(arcos.ENABLE, 0) + arcos.command(arcos.CLOSE))
        assert not robot.core.motors_enabled


@pytest.mark.parametrize("subclass", ["p3at", "p3at-sh"])
async def test_every_sip_field_reaches_the_driver(link, subclass):
    robot = PioneerEmulator(subclass=subclass)
    robot.set_pose(2.5, -1.25, math.radians(-60))
    async with PtyEndpoint(robot, link):
        driver = PioneerDriver(link, FAST)
        await driver.start()
        try:
            assert driver.params.dist_conv == (0.465 if subclass == "p3at" else 1.0)
            await driver.wait_sip(2.0)
            s = driver.state
            assert s.x_m == pytest.approx(2.5, abs=0.001) and s.y_m == pytest.approx(-1.25, abs=0.001)
            assert s.theta_rad == pytest.approx(math.radians(-60), abs=0.002)
            assert s.motors_enabled and not s.estop and not s.stalled and s.bumpers == 0
            assert s.battery_v == pytest.approx(12.8)
            robot.battery_v = 11.4
            robot.stall_left = True
            robot.rear_bumpers = 0b1
            robot.front_bumpers = 0b11000
            robot.estop_pressed = True
            await driver.wait_sip(2.0)
            s = await driver.wait_sip(2.0)
            assert s.battery_v == pytest.approx(11.4)
            assert s.stall_left and not s.stall_right and s.stalled
            assert s.rear_bumpers == 0b1 and s.front_bumpers == 0b11000
            assert s.estop
            robot.estop_pressed = False
            robot.stall_left = False
            await until_driving(driver, 0.4, 0.3, lambda: driver.state.v_m_s == pytest.approx(0.4, abs=0.01)
                                and driver.state.omega_rad_s == pytest.approx(0.3, abs=0.01), what="speed")
            s = driver.state
            assert s.right_m_s > s.left_m_s and s.moving
            assert (s.left_m_s + s.right_m_s) / 2 == pytest.approx(0.4, abs=0.01)
            await driver.stop()
            await until(lambda: not driver.state.moving, what="stopped")
            await driver.wait_sip(2.0)
            s = driver.state
            assert s.x_m == pytest.approx(robot.x_m, abs=0.002) and s.y_m == pytest.approx(robot.y_m, abs=0.002)
            assert s.theta_rad == pytest.approx(robot.theta_rad, abs=0.002)
            assert driver.rejected_packets == 0
        finally:
            await driver.close()


async def test_commands_are_clamped_to_limits(link):
    robot = PioneerEmulator()
    limits = SpeedLimits(v_max_m_s=0.8, v_reverse_max_m_s=0.3, omega_max_rad_s=1.0)
    async with PtyEndpoint(robot, link):
        driver = PioneerDriver(link, PioneerConfig(limits=limits))
        await driver.start()
        try:
            assert driver.set_velocity(5.0, -9.0) == (0.8, -1.0)
            await until(lambda: robot.target_v_m_s == pytest.approx(0.8), what="clamped VEL")
            assert robot.target_omega_rad_s == pytest.approx(math.radians(round(math.degrees(-1.0))))
            driver.set_velocity(-2.0, float("nan"))
            await until(lambda: robot.target_v_m_s == 0.0, what="non-finite -> zero")
            assert driver.clamped_commands == 2
        finally:
            await driver.close()


async def test_host_watchdog_stops_before_the_firmware_one_and_pulse_keeps_alive(link):
    robot = PioneerEmulator(watchdog_s=2.0, trans_accel_m_s2=3.0)
    async with PtyEndpoint(robot, link):
        driver = PioneerDriver(link, PioneerConfig(watchdog_s=0.5))
        await driver.start()
        try:
            driver.set_velocity(0.5, 0.0)
            await until(lambda: robot.target_v_m_s == pytest.approx(0.5), what="VEL")
            assert not driver.watchdog_stopped
            # no fresh command: the host watchdog commands zero
            await until(lambda: robot.target_v_m_s == 0.0, timeout=3.0, what="host watchdog")
            assert driver.watchdog_stopped and driver.watchdog_stops == 1
            assert not robot.watchdog_tripped  # the driver got there first
            # a fresh command moves it again; a constant command is kept alive by PULSEs
            pulses_before = len(robot.commands_named("PULSE"))
            for _ in range(40):
                driver.set_velocity(0.2, 0.0)
                await asyncio.sleep(0.05)
            assert robot.target_v_m_s == pytest.approx(0.2) and not driver.watchdog_stopped
            assert len(robot.commands_named("PULSE")) > pulses_before
            assert robot.watchdog_trips == 0
        finally:
            await driver.close()


async def test_firmware_watchdog_stops_a_silent_client(link):
    """A client that opens, drives, then falls silent (no driver keep-alive): the emulated
    firmware stops the robot after about 2 s."""
    robot = PioneerEmulator(watchdog_s=2.0, trans_accel_m_s2=5.0)
    async with PtyEndpoint(robot, link):
        reader, writer = await serial_asyncio.open_serial_connection(url=link, baudrate=9600)
        for n in (arcos.SYNC0, arcos.SYNC1, arcos.SYNC2, arcos.OPEN):
            writer.write(arcos.command(n))
            await asyncio.sleep(0.05)
        writer.write(arcos.command(arcos.ENABLE, 1) + arcos.command(arcos.VEL, 400))
        await until(lambda: robot.v_m_s == pytest.approx(0.4), what="moving")
        started = robot.t_s
        await until(lambda: robot.watchdog_tripped, timeout=5.0, what="firmware watchdog")
        assert robot.t_s - started >= 1.9
        await until(lambda: robot.v_m_s == 0.0, what="robot halted")
        writer.write(arcos.command(arcos.VEL, 100))  # traffic returns: the robot obeys again
        await until(lambda: not robot.watchdog_tripped and robot.v_m_s == pytest.approx(0.1), what="resumed")
        writer.close()


async def test_noise_drops_and_bad_packets_are_survived_and_counted(link):
    robot = PioneerEmulator()
    async with PtyEndpoint(robot, link, seed=5) as endpoint:
        driver = PioneerDriver(link, FAST)
        await driver.start()
        try:
            driver.set_velocity(0.3, 0.0)
            sips_before = driver.sips
            endpoint.inject(arcos.frame(b"\x32\x01\x02"))  # checksum-valid, far too short for a SIP
            bad = bytearray(arcos.command(arcos.VEL, 1))
            bad[-1] ^= 0x55
            endpoint.inject(bytes(bad))  # bad checksum
            for _ in range(10):
                endpoint.inject_noise(64)
                endpoint.drop_next(9)  # cut into the next SIP
                driver.set_velocity(0.3, 0.0)
                await asyncio.sleep(0.12)
            endpoint.inject_noise(100, direction="to_device")
            for _ in range(10):
                driver.set_velocity(0.3, 0.0)
                await asyncio.sleep(0.1)
            assert driver.rejected_by_reason["body"] >= 1  # the short SIP: no robot sends one
            assert driver.rejected_packets >= 2
            assert driver.sips > sips_before + 5  # SIPs kept flowing through the noise
            assert robot.target_v_m_s == pytest.approx(0.3)
            await until(lambda: driver.state.v_m_s == pytest.approx(0.3, abs=0.01), what="driving through the noise")
        finally:
            await driver.close()


def _endpoint(transport, robot, link):
    """The emulator on a pty (at ``link``) or on TCP, and the port string a driver opens."""
    if transport == "pty":
        endpoint = PtyEndpoint(robot, link)
        return endpoint, lambda: link
    endpoint = TcpEndpoint(robot, port=0)
    return endpoint, lambda: endpoint.url


@pytest.mark.parametrize("transport", ["pty", "tcp"])
@pytest.mark.parametrize("resets", [False, True], ids=["keeps-position", "resets-on-open"])
async def test_vanished_port_reconnects_and_the_pose_continues(link, transport, resets):
    """Issue 16 items 2 and 3: a robot that keeps its position across OPEN and one that
    starts at 0 on every OPEN (it has travelled 2.5 m, and turned, before the link goes):
    after the reconnection the pose continues from the last one, later increments follow
    the robot's true motion, and a clean close is not a reconnect."""
    robot = PioneerEmulator(watchdog_s=2.0, trans_accel_m_s2=3.0, odometry_resets_on_open=resets)
    robot.set_pose(2.5, 0.0, math.radians(30))  # far enough from 0 that a reset snaps x back
    endpoint, port = _endpoint(transport, robot, link)
    async with endpoint:
        driver = PioneerDriver(port(), FAST)
        run = asyncio.ensure_future(driver.run())
        try:
            await until(lambda: driver.connected, what="connected")
            driver.set_velocity(0.3, 0.0)
            await until(lambda: robot.v_m_s == pytest.approx(0.3), what="moving")
            endpoint.unplug(2.5)
            await until(lambda: not driver.connected, what="link loss noticed")
            last = driver.state
            await until(lambda: robot.watchdog_tripped and robot.v_m_s == 0.0, what="the firmware stopping it meanwhile")
            assert robot.is_open  # and a real robot stays open
            await until(lambda: driver.connected, timeout=8.0, what="reconnection")
            assert driver.reconnects == 1 and endpoint.plug_count == 2
            assert robot.commands_named("CLOSE"), "the driver should CLOSE the still-open robot"
            first = await driver.wait_sip(2.0)
            # the pose continues from the last one of the old session (the motion during the
            # gap is not seen: a drift, never a jump)
            assert (first.x_m, first.y_m) == pytest.approx((last.x_m, last.y_m), abs=0.002)
            assert first.theta_rad == pytest.approx(last.theta_rad, abs=0.002)
            true_start = (robot.x_m, robot.y_m)
            await until_driving(driver, 0.2, 0.0, lambda: math.dist(true_start, (robot.x_m, robot.y_m)) > 0.3,
                                what="driving again")
            # compared at a standstill: a SIP read while it drives trails the emulator's pose by its
            # transit (0.2 m/s over a loaded machine's 0.1 s is already 2 cm); at rest two SIPs agree
            driver.set_velocity(0.0, 0.0)
            await until(lambda: robot.v_m_s == 0.0, what="stopped")
            s, previous = await driver.wait_sip(2.0), None
            while previous is None or (s.x_m, s.y_m) != (previous.x_m, previous.y_m):
                previous, s = s, await driver.wait_sip(2.0)
            # the driver's frame is the first session's odometry frame: the true frame for a
            # robot that keeps its position, the frame of its first OPEN for one that resets
            frame_yaw = math.radians(30) if resets else 0.0
            dx, dy = robot.x_m - true_start[0], robot.y_m - true_start[1]
            moved_true = (math.cos(frame_yaw) * dx + math.sin(frame_yaw) * dy, -math.sin(frame_yaw) * dx + math.cos(frame_yaw) * dy)
            moved_odom = (s.x_m - first.x_m, s.y_m - first.y_m)
            assert moved_odom == pytest.approx(moved_true, abs=0.01)  # increments along the true heading
            assert s.theta_rad == pytest.approx(math.radians(30) - frame_yaw, abs=0.003)
        finally:
            await driver.close()
            await run
        assert driver.reconnects == 1  # the clean close under run() did not count


async def test_unopenable_and_silent_ports_fail_cleanly(tmp_path, link):
    with pytest.raises(PioneerError, match="cannot open"):
        await PioneerDriver(str(tmp_path / "nothing-here"), FAST).start()

    class Mute:
        def feed(self, data):
            pass

        def advance(self, dt):
            pass

        def poll_output(self):
            return b""

    async with PtyEndpoint(Mute(), link):
        driver = PioneerDriver(link, PioneerConfig(sync_timeout_s=0.2, sync_attempts=2))
        with pytest.raises(PioneerError, match="no handshake"):
            await driver.start()
        assert not driver.connected


async def test_simulator_url_over_tcp():
    robot = PioneerEmulator()
    async with TcpEndpoint(robot, port=0) as endpoint:
        driver = PioneerDriver(endpoint.url, FAST)
        await driver.start()
        try:
            driver.set_velocity(0.5, 0.0)
            await until(lambda: robot.target_v_m_s == pytest.approx(0.5), what="VEL over TCP")
            await driver.wait_sip(2.0)
        finally:
            await driver.close()
        await until(lambda: not robot.is_open, what="CLOSE over TCP")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(noises=st.lists(st.binary(max_size=40) | st.lists(st.sampled_from([0xFA, 0xFB, 0x23, 0x32, 0x00]), max_size=30).map(bytes),
                       min_size=6, max_size=6))
def test_driver_over_a_pty_loses_no_sip_between_noise(tmp_path_factory, noises):
    """Hypothesis noise between SIPs written to the real pty: the driver sees every SIP, in order."""

    async def scenario() -> None:
        link = str(tmp_path_factory.mktemp("noise") / "p3at")
        robot = PioneerEmulator(sip_period_s=1e6)  # the robot itself stays quiet: only our SIPs flow
        seen: list[float] = []
        async with PtyEndpoint(robot, link) as endpoint:
            driver = PioneerDriver(link, FAST, on_sip=lambda s: seen.append(round(s.x_m * 1000 / 0.465)))

            def sip(xpos: int) -> bytes:
                return arcos.build_sip(arcos.RawSip(False, xpos, 0, 0, 0, 0, 120, 0, 0, 1, 0, []))

            starting = asyncio.ensure_future(driver.start())
            await until(lambda: robot.is_open, what="OPEN")
            endpoint.inject(sip(0))
            await starting
            try:
                for i, noise in enumerate(noises, start=1):
                    endpoint.inject(noise + sip(100 * i))
                # a closing run of SIPs completes any header-like claim left in the noise
                for i in range(len(noises) + 1, len(noises) + 9):
                    endpoint.inject(sip(100 * i))
                await until(lambda: seen and seen[-1] == 100 * (len(noises) + 8), what="the last SIP")
                assert seen == [100 * i for i in range(len(noises) + 9)]
            finally:
                await driver.close()

    asyncio.run(scenario())


async def test_hostbaud_switch_and_baud_mismatch(link):
    """With enforce_baud the pty garbles every byte unless both ends use the same rate."""
    robot = PioneerEmulator()
    async with PtyEndpoint(robot, link, enforce_baud=True) as endpoint:
        # a host at the wrong rate gets nothing sensible back
        wrong = PioneerDriver(link, PioneerConfig(baud=19200, sync_timeout_s=0.2, sync_attempts=2))
        with pytest.raises(PioneerError, match="no handshake"):
            await wrong.start()
        assert endpoint.bytes_garbled > 0 and not robot.is_open

        config = PioneerConfig(switch_baud=38400, sync_timeout_s=0.3, sync_attempts=2, reconnect_min_s=0.05, reconnect_max_s=0.2)
        driver = PioneerDriver(link, config)
        await driver.start()
        try:
            assert robot.baud == 38400 and driver._stream[1].transport.serial.baudrate == 38400
            assert robot.commands_named("HOSTBAUD")[0].arg == arcos.HOSTBAUD_CODES[38400]
            driver.set_velocity(0.3, 0.0)
            await until(lambda: robot.target_v_m_s == pytest.approx(0.3), what="VEL at 38400")
            garbled = endpoint.bytes_garbled
            sips = driver.sips
            await until(lambda: driver.sips > sips + 3, what="SIPs at 38400")
            assert endpoint.bytes_garbled == garbled  # both ends agree now

            # the link vanishes while the robot stays open at 38400; the driver finds it there
            endpoint.unplug(0.3)
            await until(lambda: not driver.connected, what="link loss")
            await until(lambda: driver.connected, timeout=15.0, what="reconnection")
            assert robot.baud == 38400 and robot.is_open
            driver.set_velocity(0.1, 0.0)
            await until(lambda: robot.target_v_m_s == pytest.approx(0.1), what="driving again")
        finally:
            await driver.close()
        await until(lambda: not robot.is_open and robot.baud == 9600, what="CLOSE")


async def test_a_missing_port_is_said_once_per_backoff_step(tmp_path, caplog):
    """Issue 18 item 7: a missing serial port logged a doubled message every 0.5 s forever.
    Now the port is named once per line, and lines come at failures 1, 2, 4, 8, ..."""
    missing = str(tmp_path / "no-such-port")
    driver = PioneerDriver(missing, FAST)
    with caplog.at_level("WARNING", logger="follow.hardware.pioneer"):
        run = asyncio.ensure_future(driver.run())
        try:
            await until(lambda: driver.connect_failures >= 10, what="ten failed attempts")
        finally:
            await driver.close()
            await run
    lines = [r.getMessage() for r in caplog.records if "cannot open" in r.getMessage()]
    said_at = [int(line.split("(failure ")[1].split(";")[0]) for line in lines]
    assert said_at[:4] == [1, 2, 4, 8] and said_at == [2**i for i in range(len(said_at))]
    assert all(line.count(missing) == 1 and "No such file or directory" in line for line in lines)
    assert driver.reconnects == 0


@pytest.mark.parametrize("transport", ["pty", "tcp"])
async def test_the_driver_enables_the_sonar_and_keeps_every_transducers_range(link, transport):
    from services.hardware.sonar_world import SonarWorld

    robot = PioneerEmulator()
    robot.sonar_world = SonarWorld(circles=[(1.245 + 0.25, 0.0, 0.25)], segments=[(-2.0, -5.0, -2.0, 5.0)])
    endpoint, port = _endpoint(transport, robot, link)
    async with endpoint:
        driver = PioneerDriver(port(), FAST)
        await driver.start()
        try:
            [enable] = robot.commands_named("SONAR")
            assert enable.arg == 1 and robot.sonar_enabled
            await until(lambda: all(age < 1.0 for age in driver.sonar.ages_s(time.monotonic())) and driver.sonar.readings >= 16,
                        what="a full ring of readings")
            ranges = driver.sonar.ranges_m
            assert ranges[3] == pytest.approx(1.0, abs=0.02) and ranges[4] == pytest.approx(1.0, abs=0.02)
            assert ranges[11] == pytest.approx(2.0 - 0.241, abs=0.02)
            assert ranges[0] == ranges[7] == driver.sonar.max_range_m
            assert driver.sonar.refused == 0 and driver.rejected_packets == 0
        finally:
            await driver.close()
