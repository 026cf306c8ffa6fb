"""The hardware service as a real OS process over real Zenoh, driving emulators on real ptys."""
import asyncio
import os
import signal
import sys
from pathlib import Path

import msgpack
import pytest
from hw_helpers import until

from services.hardware.emulators import PioneerEmulator, PtuEmulator, PtyEndpoint
from services.hardware.odometry import SipState
from services.hardware.service import HardwareConfig, is_stale, odometry_message
from shared.bus import Bus, BusConfig
from shared.config import ConfigError, section
from shared.messages import Header, Odometry, PlatformStatus, PtuCommand, PtuState, ServiceStatus, Sonar, VelocityCommand, header, now

REPO = Path(__file__).resolve().parents[2]


def test_config_section_and_staleness():
    cfg = section(HardwareConfig, {"pioneer_port": "/dev/ttyS0", "limits": {"v_max_m_s": 0.7}}, "hardware")
    assert cfg.limits.v_max_m_s == 0.7 and cfg.watchdog_s == 0.4
    assert HardwareConfig.present("/dev/ttyS0") and not HardwareConfig.present("none") and not HardwareConfig.present("")
    with pytest.raises(ConfigError):
        section(HardwareConfig, {"watchdog_s": 0.0}, "hardware")
    with pytest.raises(ConfigError):
        section(HardwareConfig, {"pioneer_prt": "x"}, "hardware")
    assert not is_stale(100.0, 100.4, 0.5)
    assert is_stale(100.0, 100.6, 0.5)
    assert is_stale(100.0, 98.0, 0.5)  # from the future: a broken clock


async def test_service_end_to_end(tmp_path, hub_endpoint):
    robot_name = "hwtest"
    # a peer that starts its position at 0 on every OPEN (issue 16): the odometry on the bus must not jump
    robot = PioneerEmulator(trans_accel_m_s2=2.0, odometry_resets_on_open=True)
    unit = PtuEmulator()
    p3at_link, ptu_link = str(tmp_path / "p3at"), str(tmp_path / "ptu")
    bus = Bus.open(BusConfig(robot=robot_name, connect=[], listen=[hub_endpoint]))
    odom: list[Odometry] = []
    status: list[PlatformStatus] = []
    ptu_state: list[PtuState] = []
    diag: list[ServiceStatus] = []
    sonar: list[Sonar] = []
    bus.subscribe(bus.keys.sonar, Sonar, sonar.append)
    bus.subscribe(bus.keys.odom, Odometry, odom.append)
    bus.subscribe(bus.keys.status, PlatformStatus, status.append)
    bus.subscribe(bus.keys.ptu_state, PtuState, ptu_state.append)
    bus.subscribe(bus.keys.diag("hardware"), ServiceStatus, diag.append)
    cmd_vel = bus.publisher(bus.keys.cmd_vel)
    ptu_cmd = bus.publisher(bus.keys.ptu_cmd)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    async with PtyEndpoint(robot, p3at_link) as pioneer_ep, PtyEndpoint(unit, ptu_link):
        child = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "services.hardware", "--robot", robot_name,
            "--connect", hub_endpoint, "--listen", "tcp/127.0.0.1:0",
            "--set", f'hardware.pioneer_port="{p3at_link}"', "--set", f'hardware.ptu_port="{ptu_link}"',
            "--set", "hardware.watchdog_s=0.5", "--set", "hardware.limits.v_max_m_s=0.5",
            env=env, stdin=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
        )
        try:
            await until(lambda: odom and status and status[-1].connected, timeout=20, what="odometry from the service")
            # the sonar ring: enabled by the driver, every transducer's range on hardware/sonar
            assert robot.sonar_enabled
            robot.sonar_ranges_mm = [500 + 100 * i for i in range(16)]
            await until(lambda: sonar and sonar[-1].ranges_m == pytest.approx([0.5 + 0.1 * i for i in range(16)]),
                        what="sonar ranges on the bus")
            assert len(sonar[-1].x_m) == 16 and max(sonar[-1].ages_s) < 1.0 and sonar[-1].max_range_m == pytest.approx(4.335)
            # fresh commands drive the robot (clamped to the configured 0.5 m/s)
            for _ in range(20):
                cmd_vel.put(VelocityCommand(header(0), v_m_s=0.8, omega_rad_s=0.0))
                await asyncio.sleep(0.1)
            assert robot.target_v_m_s == pytest.approx(0.5)
            await until(lambda: odom[-1].v_m_s == pytest.approx(0.5, abs=0.01), what="odometry speed")
            assert odom[-1].x_m == pytest.approx(robot.x_m, abs=0.06)  # SIPs lag by at most one period
            assert not status[-1].watchdog_stopped and status[-1].motors_enabled
            # stale commands (stamped 2 s ago) mean zero
            for _ in range(10):
                cmd_vel.put(VelocityCommand(Header(0, now() - 2.0, now() - 2.0), v_m_s=0.4))
                await asyncio.sleep(0.05)
            await until(lambda: robot.target_v_m_s == 0.0, what="stale -> zero")
            # garbage on the command keys is refused, the service carries on
            for junk in (b"\xc1", msgpack.packb({"v": 1, "t": "cmd_vel", "v_m_s": "fast"})):
                cmd_vel.put_raw(junk)
                ptu_cmd.put_raw(junk)
            # noise on the serial line is counted in the platform status
            corrupt = bytearray(robot._sip())
            corrupt[8] ^= 0xFF  # a SIP whose checksum no longer matches
            for _ in range(5):
                pioneer_ep.inject_noise(64)
                pioneer_ep.inject(bytes(corrupt))
                await asyncio.sleep(0.1)
            await until(lambda: status[-1].rejected_packets > 0, what="rejected packets counted")
            # nothing fresh: the host watchdog holds the robot stopped
            await until(lambda: status[-1].watchdog_stopped and odom[-1].v_m_s == 0.0, what="watchdog stop")
            # the PTU follows its set-point and reports its position
            ptu_cmd.put(PtuCommand(header(0), pan_rad=0.3, tilt_rad=-0.1, pan_speed_rad_s=1.0))
            await until(lambda: ptu_state and ptu_state[-1].pan_rad == pytest.approx(0.3, abs=0.002)
                        and ptu_state[-1].tilt_rad == pytest.approx(-0.1, abs=0.002), what="PTU state")
            assert unit.pan_rad == pytest.approx(0.3, abs=0.002) and ptu_state[-1].connected
            # each axis gets its own speed (the controller paces the pan, the tilt keeps the top)
            assert unit.pan.speed == unit.tilt.speed == round(1.0 / unit.pan.rad_per_count)
            ptu_cmd.put(PtuCommand(header(0), pan_rad=0.2, tilt_rad=-0.1, pan_speed_rad_s=0.5, tilt_speed_rad_s=1.0))
            await until(lambda: unit.pan.speed == round(0.5 / unit.pan.rad_per_count) and unit.pan_rad == pytest.approx(0.2, abs=0.002),
                        what="the pan's own speed")
            assert unit.tilt.speed == round(1.0 / unit.tilt.rad_per_count)
            await until(lambda: diag and diag[-1].rejected >= 4 and diag[-1].counters.get("cmd_vel_stale", 0) >= 1, what="heartbeat counters")
            assert diag[-1].counters["rejected_packets"] > 0 and diag[-1].counters["serial_noise_bytes"] > 0
            # the serial link vanishes: status says so while it is down, then the driver is back
            before = odom[-1]
            assert before.x_m > 0.3  # it drove: a reset to 0 would show
            pioneer_ep.unplug(1.5)
            await until(lambda: not status[-1].connected, what="status: disconnected")
            await until(lambda: status[-1].connected, timeout=15, what="status: reconnected")
            await until(lambda: diag[-1].counters.get("reconnects", 0) >= 1, what="reconnect counted")
            n = len(odom)
            await until(lambda: len(odom) > n + 2, what="odometry after the reconnection")
            assert (odom[-1].x_m, odom[-1].y_m) == pytest.approx((before.x_m, before.y_m), abs=0.01)  # no jump
            assert child.returncode is None, "the service died"
        finally:
            bus.close()
            if child.returncode is None:
                child.send_signal(signal.SIGTERM)
            _, err = await asyncio.wait_for(child.communicate(), 20)
        assert child.returncode == 0, err.decode()[-3000:]
        await until(lambda: not robot.is_open, what="service CLOSEd the robot on exit")


async def test_a_missing_serial_port_is_said_once_per_backoff_step(tmp_path, hub_endpoint):
    """Issue 18 item 7 with the real service process: ten failed attempts on a missing port
    give four lines (failures 1, 2, 4, 8), each naming the port once."""
    robot_name = "hwmissing"
    missing = str(tmp_path / "ttyUSB9")
    bus = Bus.open(BusConfig(robot=robot_name, connect=[], listen=[hub_endpoint]))
    diag: list[ServiceStatus] = []
    bus.subscribe(bus.keys.diag("hardware"), ServiceStatus, diag.append)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    child = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "services.hardware", "--robot", robot_name,
        "--connect", hub_endpoint, "--listen", "tcp/127.0.0.1:0", "--set", f'hardware.pioneer_port="{missing}"',
        env=env, stdin=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.PIPE,
    )
    try:
        await until(lambda: diag and diag[-1].counters.get("connect_failures", 0) >= 10, timeout=30,
                    what="ten failed attempts in the heartbeat")
    finally:
        bus.close()
        child.send_signal(signal.SIGTERM)
        _, err = await asyncio.wait_for(child.communicate(), 20)
    lines = [line for line in err.decode().splitlines() if "cannot open" in line]
    said_at = [int(line.split("(failure ")[1].split(";")[0]) for line in lines]
    assert said_at[:4] == [1, 2, 4, 8] and said_at == [2**i for i in range(len(said_at))], lines  # not every 0.5 s
    assert all(line.count(missing) == 1 and "No such file or directory" in line for line in lines)


def test_odometry_message_carries_the_pose_and_wheel_speeds_of_the_sip():
    state = SipState(x_m=1.5, y_m=-0.25, theta_rad=0.75, left_m_s=0.2, right_m_s=0.4, v_m_s=0.3, omega_rad_s=0.5,
                     battery_v=12.5, stall_left=False, stall_right=False, front_bumpers=0, rear_bumpers=0,
                     motors_enabled=True, estop=False, moving=True)
    odom = Odometry.decode(odometry_message(state).encode())
    assert (odom.x_m, odom.y_m, odom.theta_rad) == (1.5, -0.25, 0.75)
    assert (odom.v_m_s, odom.omega_rad_s, odom.left_m_s, odom.right_m_s) == (0.3, 0.5, 0.2, 0.4)
