"""Dead upstream processes noticed through liveliness (real processes, real Zenoh): a SIGKILLed
controller makes the hardware service command zero before its command watchdog would; a SIGKILLed
perception makes the tracker declare the target lost before its loss timeout would."""
import asyncio
import os
import signal
import sys
from pathlib import Path

import pytest

from services.hardware.emulators import PioneerEmulator, PtyEndpoint
from shared.bus import Bus, BusConfig
from shared.messages import ServiceStatus, TrackerState

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(HERE)])}


async def until(predicate, timeout, what):
    deadline = asyncio.get_running_loop().time() + timeout
    while not predicate():
        assert asyncio.get_running_loop().time() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.02)


async def _spawn(*argv, standin=None):
    env = {**ENV, "STANDIN": standin} if standin else ENV
    return await asyncio.create_subprocess_exec(sys.executable, *argv, env=env, stdin=asyncio.subprocess.DEVNULL,
                                                stderr=asyncio.subprocess.DEVNULL)


async def _stop(procs):
    for p in procs:
        if p.returncode is None:
            p.send_signal(signal.SIGTERM)
            await asyncio.wait_for(p.wait(), 10)


def _common(robot, hub):
    return ["--robot", robot, "--connect", hub, "--listen", "tcp/127.0.0.1:0"]


async def test_dead_controller_stops_the_platform_before_the_watchdog(tmp_path, hub_endpoint):
    robot = PioneerEmulator(watchdog_s=30.0)  # neither watchdog may be what stops it here
    link = str(tmp_path / "p3at")
    bus = Bus.open(BusConfig(robot="rel", connect=[], listen=[hub_endpoint]))
    diag: list[ServiceStatus] = []
    bus.subscribe(bus.keys.diag("hardware"), ServiceStatus, diag.append)
    procs = []
    async with PtyEndpoint(robot, link):
        try:
            procs.append(await _spawn("-m", "services.hardware", *_common("rel", hub_endpoint),
                                      "--set", f'hardware.pioneer_port="{link}"', "--set", "hardware.watchdog_s=10.0"))
            controller = await _spawn(str(HERE / "standin.py"), *_common("rel", hub_endpoint), standin="controller")
            procs.append(controller)
            await until(lambda: robot.target_v_m_s == pytest.approx(0.3), 30, "the stand-in controller driving")
            controller.send_signal(signal.SIGKILL)  # no goodbye: no zero command, no undeclare
            await controller.wait()
            # The host watchdog is 10 s and the firmware's 30 s: only the liveliness path stops it this soon.
            await until(lambda: robot.target_v_m_s == 0.0, 5, "zero at the platform")
            await until(lambda: diag and diag[-1].counters.get("controller_gone_stops", 0) >= 1, 5,
                        "the hardware service's controller_gone_stops counter")
            assert robot.watchdog_trips == 0
        finally:
            await _stop(procs)
            bus.close()


async def test_dead_perception_makes_the_target_lost_before_the_loss_timeout(hub_endpoint):
    bus = Bus.open(BusConfig(robot="rel2", connect=[], listen=[hub_endpoint]))
    states: list[TrackerState] = []
    diag: list[ServiceStatus] = []
    bus.subscribe(bus.keys.state, TrackerState, states.append)
    bus.subscribe(bus.keys.diag("tracker"), ServiceStatus, diag.append)
    procs = []
    try:
        procs.append(await _spawn("-m", "services.tracker", *_common("rel2", hub_endpoint),
                                  "--set", "tracker.lost_after_s=30.0", "--set", "tracker.reacquire_within_s=30.0"))
        perception = await _spawn(str(HERE / "standin.py"), *_common("rel2", hub_endpoint), standin="perception")
        procs.append(perception)
        await until(lambda: states and states[-1].status == "tracking", 30, "the tracker tracking")
        perception.send_signal(signal.SIGKILL)
        await perception.wait()
        # lost_after_s is 30 s: only the liveliness path makes it lost this soon
        await until(lambda: states[-1].status == "lost", 5, "a lost target")
        await until(lambda: diag and diag[-1].counters.get("perception_gone_lost", 0) >= 1, 5,
                    "the tracker's perception_gone_lost counter")
    finally:
        await _stop(procs)
        bus.close()
