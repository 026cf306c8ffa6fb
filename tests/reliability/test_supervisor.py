"""follow/supervisor.py with real child processes: restart with exponential backoff, no restart
when told not to, SIGKILL -> restarted, orderly stop, RSS samples from /proc."""
import asyncio
import os
import signal
from pathlib import Path

import pytest

from follow.supervisor import FIRST_RESTART_S, ServiceSpec, Supervisor, cpu_seconds, rss_mb

HERE = Path(__file__).resolve().parent


def _spec(name: str, stay_file: Path, restart: bool = True) -> ServiceSpec:
    return ServiceSpec(name, [], module="crasher", env={"CRASHER_STAY": str(stay_file)}, restart=restart)


async def _until(predicate, timeout: float, what: str) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not predicate():
        assert loop.time() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.02)


def _backoffs(sup: Supervisor, name: str) -> list[float]:
    return [float(what.split()[2]) for _, n, what in sup.events if n == name and what.startswith("restart in")]


async def test_crashing_service_is_restarted_with_doubling_backoff(tmp_path):
    stay = tmp_path / "stay"
    env = {"PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
    quick = ServiceSpec("quick", [], module="crasher", env={"CRASHER_STAY": str(tmp_path / "never")}, backoff_min_s=0.0)
    sup = Supervisor([_spec("flaky", stay), _spec("once", stay, restart=False), quick], env, tmp_path / "logs",
                     rss_period_s=0.05, backoff_min_s=0.05, backoff_max_s=0.2)
    await sup.start()
    try:
        await _until(lambda: sup.services["flaky"].starts >= 5, 30, "five starts of the crashing service")
        running = sup.services["flaky"]
        assert set(running.exits[:4]) == {3}
        # 0.05, 0.1, 0.2, then capped at 0.2: each crash came within 10 s of its start
        assert _backoffs(sup, "flaky")[:4] == [0.05, 0.1, 0.2, 0.2]
        # a service's own first delay (0 here: at once), then doubling from the 0.05 s floor
        await _until(lambda: len(_backoffs(sup, "quick")) >= 3, 30, "three restarts of the quick one")
        assert _backoffs(sup, "quick")[:3] == [0.0, 0.05, 0.1]
        # restart=False: exited once, never started again
        assert sup.services["once"].starts == 1 and sup.services["once"].exits == [3]
        assert not sup.alive("once")
        # once the cause is gone the service stays up; a SIGKILL is a crash like any other
        stay.touch()
        await _until(lambda: sup.alive("flaky") and sup.rss["flaky"] and sup.rss["flaky"][-1][1] == sup.pids()["flaky"],
                     30, "the service running and sampled")
        starts = running.starts
        pid = sup.pids()["flaky"]
        sup.kill("flaky", signal.SIGKILL)
        await _until(lambda: running.starts == starts + 1 and sup.alive("flaky"), 30, "a restart after SIGKILL")
        assert running.exits[-1] == -signal.SIGKILL and sup.pids()["flaky"] != pid
        assert sup.restarts()["flaky"] == running.starts - 1
        assert all(mb > 0.0 for _, _, mb in sup.rss["flaky"])  # sampled from /proc while it ran
        assert sup.cpu["flaky"] and all(seconds >= 0.0 for _, _, seconds in sup.cpu["flaky"])
    finally:
        await sup.stop()
    # stop() is an orderly SIGTERM (exit 0 once the stand-in installed its handler), nothing restarts after it
    assert running.exits[-1] in (0, -signal.SIGTERM) and not sup.alive("flaky")
    await asyncio.sleep(0.3)
    assert not sup.alive("flaky")
    assert (tmp_path / "logs" / "flaky.log").exists()


def test_hardware_is_restarted_sooner_than_the_rest(tmp_path):
    sup = Supervisor([ServiceSpec("hardware", []), ServiceSpec("tracker", [])], {}, tmp_path)
    assert sup.services["hardware"].backoff.delay_s == FIRST_RESTART_S["services.hardware"] < sup.services["tracker"].backoff.delay_s


def test_rss_of_this_process_and_of_a_missing_one():
    assert rss_mb() > 5.0
    assert rss_mb(2**22 + 12345) is None  # above pid_max on Linux: never a process


def test_cpu_seconds_is_the_process_cpu_time_from_proc():
    before, own_before = cpu_seconds(), os.times()
    deadline = own_before.user + own_before.system + 0.3
    while sum(os.times()[:2]) < deadline:  # burn 0.3 s of CPU
        pass
    after, own_after = cpu_seconds(), os.times()
    # /proc's ticks are os.times()'s (whole process, user + system), to a tick each
    tick = 1.0 / os.sysconf("SC_CLK_TCK")
    assert after - before == pytest.approx((own_after.user + own_after.system) - (own_before.user + own_before.system), abs=2 * tick)
    assert after - before >= 0.3 - 2 * tick
    assert cpu_seconds(2**22 + 12345) is None


async def test_exit_2_is_not_restarted_and_its_error_line_is_kept(tmp_path):
    """Issue 18.3: a service refusing its config (exit 2) is started once, not five times, and
    the supervisor has the line that says why, from this start's part of the log only."""
    env = {"PYTHONPATH": str(HERE)}
    (tmp_path / "logs").mkdir()
    (tmp_path / "logs" / "bad.log").write_text('ts=old level=error service=bad msg="an older run\'s error"\n')
    bad = ServiceSpec("bad", [], module="crasher", env={"CRASHER_STATUS": "2", "CRASHER_ERROR": "config: perception.template: not an image"})
    flaky = ServiceSpec("flaky", [], module="crasher", env={"CRASHER_STATUS": "3", "CRASHER_ERROR": "boom"})
    sup = Supervisor([bad, flaky], env, tmp_path / "logs", rss_period_s=0, backoff_min_s=0.05, backoff_max_s=0.05)
    await sup.start()
    try:
        await _until(lambda: sup.services["flaky"].starts >= 4, 30, "restarts of the exit-3 service")
        assert sup.services["bad"].starts == 1 and sup.services["bad"].exits == [2]
        assert sup.failures() == {"bad": "config: perception.template: not an image"}
    finally:
        await sup.stop()
    assert "flaky" not in sup.failures()


def test_error_line_of_a_log():
    from follow.supervisor import error_line

    assert error_line('ts=1 level=info msg="a"\nts=2 level=error msg="config: x: bad"\nts=3 level=info msg="stopped"\n') == "config: x: bad"
    assert error_line("capture: config error: robot.toml: not valid TOML\n\n") == "capture: config error: robot.toml: not valid TOML"
    assert error_line("") == "(nothing in its log)"


async def test_hosted_services_connect_to_the_hub_with_the_same_bus_cpus(tmp_path, monkeypatch):
    """The one set-up of follow sim and follow replay --only: the children's bus is the hub
    this process listens on, with this process's [bus] cpus (replay used to drop it)."""
    from follow.supervisor import hosted_services
    from shared.bus import Bus, BusConfig
    from shared.messages import ServiceStatus, header

    bus, supervisor = hosted_services("hosted", "none", [], tmp_path)
    env = supervisor.env
    assert env["FOLLOW_BUS_CPUS"] == "none" and env["FOLLOW_ROBOT"] == "hosted" and env["FOLLOW_PROGRESS"] == "0"
    assert env["FOLLOW_ZENOH_LISTEN"] == "tcp/127.0.0.1:0"
    for name, value in env.items():  # a child reads its bus from these (shared/runner.py)
        if name.startswith("FOLLOW_"):
            monkeypatch.setenv(name, value)
    child = Bus.open(BusConfig.from_env())
    try:
        seen = child.latest(child.keys.diag("supervisor"), ServiceStatus)
        publisher = bus.publisher(bus.keys.diag("supervisor"))
        for _ in range(100):  # the child's peer link to the hub comes up within a second or so
            publisher.put(ServiceStatus(header(0), service="supervisor"))
            if await seen.wait_new(timeout=0.1) is not None:
                break
        assert seen.value is not None and seen.value.service == "supervisor"
    finally:
        child.close()
        bus.close()
