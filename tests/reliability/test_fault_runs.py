"""`follow sim --inject` end to end: six real OS processes over Zenoh, the real drivers on ptys.

Two runs of about 20 s; the faults in one run are spaced so that each one's effects are over
before the next (the report attributes what happens to the latest fault). What each fault must
do is the design in docs/reliability.md; stop latencies are reported, not asserted (timings are
benchmarks here: the CPU is shared). The person walks at 0.6 m/s: every stop lets them walk on,
and following can only resume while they are still within the pipeline's detection range.
"""
import json
import os
import subprocess
import sys
import time

import pytest
from sockets import descendants, sockets_of

from follow import sim_metrics

pytestmark = pytest.mark.e2e

SERVICES = {"sim", "hardware", "capture", "perception", "tracker", "controller"}


def _run_sim(args, inspect=None, timeout=240):
    """Run `follow sim --json ARGS`; ``inspect(supervisor_pid, service_pids, all_pids)`` is called once
    while all six services (and their Zenoh sessions) are up, again until it returns something other
    than None. Returns (summary, inspect's result)."""
    env = {**os.environ, "FOLLOW_PROGRESS": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "follow", "sim", "--json", "--world", "ideal", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    seen = None
    try:
        deadline = time.monotonic() + 90
        while inspect is not None and seen is None and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
            kids = descendants(proc.pid)
            services = [p for p in kids if _is_service(p)]
            listening = [s for s in sockets_of(services) if s.listening and s.proto.startswith("tcp")]
            if len(services) >= len(SERVICES) and len({s.pid for s in listening}) >= len(SERVICES):
                seen = inspect(proc.pid, services, [proc.pid, *kids])  # None: not everything is up yet
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1]), seen


def _cmdline(pid: int) -> bytes:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read()
    except OSError:
        return b""


def _is_guardian(pid: int) -> bool:
    """The hardware service's stop guardian (services/hardware/guard.py): a child, not a service."""
    return b"services.hardware.guard" in _cmdline(pid)


def _is_service(pid: int) -> bool:
    return b"services." in _cmdline(pid) and not _is_guardian(pid)


def _faults(summary):
    return {f["fault"].split("@")[0]: f for f in summary["faults"]}


def _assert_stopped_and_recovered(fault, by):
    """The platform was moving, was stopped (by the ``controller`` or the ``platform`` side), and following resumed."""
    assert fault["moving_at_fault"] and fault["stop_latency_s"] is not None, fault
    assert fault["stopped_by"] == by and fault["recovered"], fault


def _sockets_once_the_guardian_runs(supervisor, services, tree):
    """What the security check looks at, once the hardware service has started its stop guardian
    (it does so after opening the serial port, a moment after its session is up)."""
    guardians = {p for p in tree if _is_guardian(p)}
    return (supervisor, services, sockets_of(tree), guardians) if guardians else None


def test_garbage_serial_noise_stalled_and_dead_controller_dead_tracker_stalled_hardware():
    summary, seen = _run_sim(["--speed", "0.6", "--duration", "30", "--inject", "garbage@2", "--inject", "serial-noise@5",
                              "--inject", "stall:controller@8", "--inject", "kill:controller@13",
                              "--inject", "kill:tracker@18", "--inject", "stall:hardware@24"],
                                inspect=_sockets_once_the_guardian_runs)
    # Security default: every listening socket of the whole process tree is on loopback, no UDP at all.
    assert seen, "the services' sockets were never seen"
    supervisor, services, sockets, guardians = seen
    listening = [s for s in sockets if s.listening]
    assert {s.pid for s in listening if s.proto.startswith("tcp")} >= {supervisor, *services}
    assert all(s.loopback for s in listening), [s for s in listening if not s.loopback]
    assert not [s for s in sockets if s.proto.startswith("udp")]
    assert guardians, "the hardware service runs no stop guardian"
    assert not [s for s in sockets if s.pid in guardians]  # it holds the serial port only

    faults = _faults(summary)
    assert set(faults) == {"garbage", "serial-noise", "stall:controller", "kill:controller", "kill:tracker", "stall:hardware"}
    assert all(f["injected"] for f in faults.values())
    # Garbage on every key changes nothing: refused and counted by every service, no stop, no gap.
    garbage = faults["garbage"]
    assert garbage["stop_latency_s"] is None and garbage["recovered"] and not garbage["expects_stop"]
    assert garbage["longest_detection_gap_s"] < 1.0
    rejected = summary["rejected_by_service"]
    assert all(rejected[name] > 0 for name in SERVICES | {"supervisor"}), rejected
    assert summary["rejected_messages"] == sum(rejected.values())
    assert summary["frames"] <= 1.1 * 20 * summary["duration_s"]  # garbage on the frame key is no frame
    # A stalled controller (alive, silent): the hardware service's command watchdog stops the platform.
    _assert_stopped_and_recovered(faults["stall:controller"], by="platform")
    # A dead controller: the hardware service stops the platform (liveliness, else its 0.4 s watchdog).
    _assert_stopped_and_recovered(faults["kill:controller"], by="platform")
    assert summary["counters"]["hardware"]["controller_gone_stops"] == 1  # the kill, not the stall
    assert summary["counters"]["hardware"]["watchdog_stops"] >= 2
    # A dead tracker: its states go stale and the controller commands zero (0.3 s).
    _assert_stopped_and_recovered(faults["kill:tracker"], by="controller")
    # A stalled hardware service (alive, silent): its stop guardian misses the heartbeat and sends STOP.
    _assert_stopped_and_recovered(faults["stall:hardware"], by="platform")
    # Serial noise is survived: bytes skipped and packets rejected by the driver, no stop.
    noise = faults["serial-noise"]
    assert noise["stop_latency_s"] is None and noise["recovered"]
    hw = summary["counters"]["hardware"]
    assert hw["serial_noise_bytes"] > 0 or hw["rejected_packets"] > 0
    assert summary["restarts"]["controller"] == 1 and summary["restarts"]["tracker"] == 1
    # Perception never lost the person; the tracker had no estimate only while it was dead and
    # restarting (so the run counts as lost: the restarted tracker starts without a track).
    assert summary["longest_loss_s"] <= 1.0
    assert summary["tracker_lost_s"] <= faults["kill:tracker"]["resumed_after_s"] + sim_metrics.STATE_HOLD_S
    print(json.dumps(summary["faults"]))


def test_dead_hardware_unplugged_link_dead_and_stalled_perception():
    summary, _ = _run_sim(["--speed", "0.6", "--duration", "27", "--inject", "kill:hardware@3",
                           "--inject", "unplug:pioneer@9", "--inject", "kill:perception@15",
                           "--inject", "stall:perception@20"])
    print(json.dumps(summary["faults"]))
    faults = _faults(summary)
    for name in ("kill:hardware", "unplug:pioneer", "kill:perception", "stall:perception"):
        fault = faults[name]
        assert fault["expects_stop"] and fault["moving_at_fault"], fault
        assert fault["stop_latency_s"] is not None and fault["recovered"], fault
    # SIGKILLed hardware sends nothing itself: its stop guardian does (or, failing that, the
    # restarted driver's CLOSE or the firmware watchdog); a vanished link only the firmware watchdog.
    assert faults["kill:hardware"]["stopped_by"] == "platform"
    assert summary["counters"]["hardware"]["guard_spawns"] >= 1  # the restarted service's guardian
    assert summary["counters"]["hardware"]["firmware_watchdog_ms"] == 2000  # read from the CONFIG packet
    assert faults["unplug:pioneer"]["stopped_by"] == "platform"
    assert summary["counters"]["hardware"]["reconnects"] >= 1
    # A dead perception: the tracker loses the target at once (liveliness), the controller ramps down.
    assert faults["kill:perception"]["stopped_by"] == "controller"
    assert summary["counters"]["tracker"].get("perception_gone_lost", 0) >= 1
    # A stalled perception (alive, silent): no pose message at all, so the tracker says blind and
    # the controller commands zero at once; an occlusion would coast instead.
    assert faults["stall:perception"]["stopped_by"] == "controller"
    assert faults["stall:perception"]["command_reasons"].get("blind", 0) >= 1
    assert summary["counters"]["tracker"]["pose_silence_stops"] >= 1
    assert summary["restarts"]["hardware"] == 1 and summary["restarts"]["perception"] == 1
    assert summary["rejected_messages"] == 0
