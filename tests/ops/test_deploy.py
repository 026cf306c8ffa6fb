"""deploy/: the install script, the systemd units (systemd-analyze verify), the notify/watchdog
contract the units rely on, and the Zenoh files (loopback hub; TLS + access control for a
remote monitor, checked on real sessions)."""
import importlib.util
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from follow import config_schema
from follow.supervisor import free_port

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"


@pytest.fixture(scope="module")
def staged(tmp_path_factory) -> Path:
    """deploy/install.sh staged into a DESTDIR, with this checkout as the prefix."""
    root = tmp_path_factory.mktemp("stage")
    proc = subprocess.run(["sh", str(DEPLOY / "install.sh"), "--prefix", str(REPO), "--no-venv"],
                          env={**os.environ, "DESTDIR": str(root)}, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return root


def test_install_stages_config_zenoh_files_and_units(staged):
    etc = staged / "etc"
    assert (etc / "follow" / "robot.toml").read_text() == (DEPLOY / "config" / "robot.toml").read_text()
    assert sorted(p.name for p in (etc / "follow" / "zenoh").iterdir()) == sorted(p.name for p in (DEPLOY / "zenoh").glob("*.json5"))
    unit = (etc / "systemd" / "system" / "follow@.service").read_text()
    assert f"ExecStart={REPO}/.venv/bin/python -m services.%i --config /etc/follow/robot.toml" in unit
    assert "/opt/follow" not in unit
    assert (etc / "systemd" / "system" / "follow@hardware.service.d" / "devices.conf").is_file()
    assert "RestartSec=100ms" in (etc / "systemd" / "system" / "follow@hardware.service.d" / "restart.conf").read_text()


def test_install_copies_what_the_robot_runs_and_not_tests_or_outputs(tmp_path):
    """Issue 18.7: install.sh copied tests/ and out/ (and anything else lying in the checkout)
    into /opt/follow. A checkout with test files, demo output, bench frames and a recording in
    it, installed to another prefix: only the packages, pyproject, README, deploy and docs go."""
    import shutil

    src = tmp_path / "checkout"
    for name in ("follow", "services", "shared", "experiments", "deploy", "docs"):
        shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    for junk in ("tests/ops/test_x.py", "out/demo.json", "bench/frames/0001.png", "logs/capture.log", "run.mcap",
                 "follow/__pycache__/cli.cpython-311.pyc"):
        (src / junk).parent.mkdir(parents=True, exist_ok=True)
        (src / junk).write_text("not for the robot")
    root = tmp_path / "stage"
    proc = subprocess.run(["sh", str(src / "deploy" / "install.sh"), "--prefix", "/opt/follow", "--no-venv"],
                          env={**os.environ, "DESTDIR": str(root)}, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    installed = root / "opt" / "follow"
    assert sorted(p.name for p in installed.iterdir()) == sorted(
        ["deploy", "docs", "experiments", "follow", "pyproject.toml", "README.md", "services", "shared"])
    assert (installed / "follow" / "cli.py").read_text() == (REPO / "follow" / "cli.py").read_text()
    assert not list(installed.rglob("__pycache__"))


def test_units_cover_every_service_with_notify_watchdog_and_restart():
    target = (DEPLOY / "systemd" / "follow.target").read_text()
    wants = re.search(r"^Wants=(.*)$", target, re.M).group(1).split()
    assert wants == ["follow-bus.service", "follow-cpu-latency.service"] + [
        f"follow@{s}.service" for s in config_schema.ROBOT_SERVICES]
    assert importlib.util.find_spec("follow.cpu_latency") is not None
    for name in ("follow-bus.service", "follow@.service"):
        text = (DEPLOY / "systemd" / name).read_text()
        for line in ("Type=notify", "WatchdogSec=5", "Restart=always", "NotifyAccess=main"):
            assert line in text.splitlines(), (name, line)
    for service in config_schema.ROBOT_SERVICES:  # what ExecStart runs exists
        assert importlib.util.find_spec(f"services.{service}.__main__") is not None, service


def test_systemd_analyze_verify(staged):
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze not installed (apt-get install systemd)")
    units = staged / "etc" / "systemd" / "system"
    names = ["follow-bus.service", "follow-cpu-latency.service", "follow.target"] + [
        f"follow@{s}.service" for s in config_schema.ROBOT_SERVICES]
    proc = subprocess.run([analyze, "verify", *names], env={**os.environ, "SYSTEMD_UNIT_PATH": f"{units}:"},
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    problems = [line for line in proc.stderr.splitlines() if str(units) in line or "follow" in line]
    assert not problems, problems
    # the check is not vacuous: a broken unit in the same place fails it
    broken = units / "follow@.service"
    broken.write_text(broken.read_text().replace("Restart=always", "Restart=sometimes\nWatchdogSecs=5"))
    proc = subprocess.run([analyze, "verify", "follow@tracker.service"], env={**os.environ, "SYSTEMD_UNIT_PATH": f"{units}:"},
                          capture_output=True, text=True, timeout=60)
    assert "WatchdogSecs" in proc.stderr and "sometimes" in proc.stderr


def _notify_socket(tmp_path: Path) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(tmp_path / "notify"))
    sock.settimeout(0.5)
    return sock


@pytest.mark.parametrize("command", ["hub", "service"])
def test_notify_ready_and_watchdog_as_systemd_sees_them(tmp_path, hub_endpoint, command):
    """What Type=notify + WatchdogSec need: READY=1 once up, WATCHDOG=1 every second."""
    sock = _notify_socket(tmp_path)
    config = tmp_path / "robot.toml"
    config.write_text(f'[bus]\nrobot = "notifytest"\nconnect = ["{hub_endpoint}"]\n[run]\nservices = ["tracker"]\n')
    env = {**os.environ, "PYTHONPATH": str(REPO), "NOTIFY_SOCKET": str(tmp_path / "notify"), "WATCHDOG_USEC": "5000000"}
    argv = (["-m", "follow", "run", "--hub-only", "--config", str(config)] if command == "hub"
            else ["-m", "services.tracker", "--config", str(config)])
    proc = subprocess.Popen([sys.executable, *argv], env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    states: list[str] = []
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and states.count("WATCHDOG=1") < 2:
            try:
                states.append(sock.recv(4096).decode())
            except socket.timeout:
                assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
        sock.close()
    assert "READY=1" in states and states.count("WATCHDOG=1") >= 2, (states, err.decode()[-2000:])
    assert states.index("READY=1") < states.index("WATCHDOG=1")
    assert proc.returncode == 0, err.decode()[-2000:]


def test_single_robot_zenoh_file_is_loopback_only_without_multicast():
    conf = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "robot.json5"))
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    remote = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "hub-remote.json5"))
    assert json.loads(remote.get_json("scouting/multicast/enabled")) is False
    tcp = [e for e in json.loads(remote.get_json("listen/endpoints")) if e.startswith("tcp/")]
    assert tcp == ["tcp/127.0.0.1:7447"]  # plain TCP (the "local" ACL subject) never leaves the robot


@pytest.fixture(scope="module")
def tls(tmp_path_factory) -> Path:
    """deploy/tls/make-certs.sh's CA, robot and monitor certificates (for localhost)."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl not installed: cannot make the test certificates")
    out = tmp_path_factory.mktemp("tls")
    proc = subprocess.run(["sh", str(DEPLOY / "tls" / "make-certs.sh"), str(out), "localhost", "127.0.0.1"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return out


def _remote_sessions(tls: Path, access_control: bool, monitor_session: bool = True):
    """The robot's hub from hub-remote.json5 (test ports and certificates), a local service
    over TCP, and a monitor from monitor-remote.json5 edited as its comments tell a user
    (ROBOT_HOST and the certificate folder replaced) over mutual TLS; returns the sessions and
    the edited monitor file."""
    tcp_port, tls_port = free_port(), free_port()
    hub = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "hub-remote.json5"))
    hub.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{tcp_port}", f"tls/127.0.0.1:{tls_port}"]))
    for key, name in (("root_ca_certificate", "ca.pem"), ("listen_certificate", "robot.pem"), ("listen_private_key", "robot-key.pem")):
        hub.insert_json5(f"transport/link/tls/{key}", json.dumps(str(tls / name)))
    hub.insert_json5("access_control/enabled", json.dumps(access_control))
    local = zenoh.Config()
    for key, value in (("mode", "peer"), ("connect/endpoints", [f"tcp/127.0.0.1:{tcp_port}"]),
                       ("listen/endpoints", ["tcp/127.0.0.1:0"]), ("scouting/multicast/enabled", False)):
        local.insert_json5(key, json.dumps(value))
    monitor_file = tls / "monitor.json5"
    text = (DEPLOY / "zenoh" / "monitor-remote.json5").read_text()
    monitor_file.write_text(text.replace("ROBOT_HOST:7448", f"localhost:{tls_port}").replace("/etc/follow/tls/", f"{tls}/"))
    sessions = [zenoh.open(hub), zenoh.open(local)]
    if monitor_session:
        sessions.append(zenoh.open(zenoh.Config.from_file(str(monitor_file))))
    return sessions, monitor_file


@pytest.mark.parametrize("access_control", [True, False])
def test_remote_monitor_subscribes_but_cannot_drive(tls, access_control):
    (hub, local, monitor), _ = _remote_sessions(tls, access_control)
    at_robot: list[str] = []
    at_monitor: list[str] = []
    entities = []
    try:
        entities.append(local.declare_subscriber("follow/r/**", lambda s: at_robot.append(str(s.key_expr))))
        entities.append(monitor.declare_subscriber("follow/r/tracker/state", lambda s: at_monitor.append(str(s.key_expr))))
        entities.append(local.liveliness().declare_token("follow/r/alive/tracker"))
        time.sleep(1.0)  # declarations reach the hub and across it
        for _ in range(5):
            monitor.put("follow/r/controller/cmd_vel", b"drive")
            monitor.put("follow/r/controller/ptu", b"pan")
            local.put("follow/r/tracker/state", b"state")
            time.sleep(0.1)
        time.sleep(0.5)
        alive = [str(r.ok.key_expr) for r in monitor.liveliness().get("follow/r/alive/*", timeout=3) if r.ok]
    finally:
        for entity in entities:
            entity.undeclare()
        for session in (monitor, local, hub):
            session.close()
    assert "follow/r/tracker/state" in at_monitor  # the monitor sees the robot's data through TLS
    assert alive == ["follow/r/alive/tracker"]  # and its services' liveliness
    drove = {k for k in at_robot if k.startswith("follow/r/controller/")}
    if access_control:
        assert drove == set()  # the hub dropped the monitor's commands
    else:  # the control case: without the ACL the same commands would have reached the robot
        assert drove == {"follow/r/controller/cmd_vel", "follow/r/controller/ptu"}


def test_follow_monitor_over_tls_through_the_access_control(tls):
    """The documented remote command: FOLLOW_ZENOH_CONFIG=monitor-remote.json5 follow monitor."""
    from shared.messages import ServiceStatus, TrackerState, header

    (hub, local), monitor_file = _remote_sessions(tls, access_control=True, monitor_session=False)
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0", "FOLLOW_ZENOH_CONFIG": str(monitor_file)}
    proc = subprocess.Popen([sys.executable, "-m", "follow", "monitor", "--robot", "r", "--json", "--duration", "3"],
                            env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    token = local.liveliness().declare_token("follow/r/alive/tracker")
    try:
        deadline = time.monotonic() + 40
        i = 0
        while proc.poll() is None and time.monotonic() < deadline:
            local.put("follow/r/tracker/state", TrackerState(header(i), status="tracking", tz=1.5).encode())
            if i % 10 == 0:
                local.put("follow/r/diag/tracker", ServiceStatus(header(i), service="tracker", pid=1).encode())
            i += 1
            time.sleep(0.1)
        out, err = proc.communicate(timeout=20)
    finally:
        token.undeclare()
        local.close()
        hub.close()
    assert proc.returncode == 0, err.decode()[-2000:]
    final = json.loads(out.decode().strip().splitlines()[-1])
    assert final["messages"].get("tracker/state", 0) > 5, final
    assert final["services"] == {"tracker": True}
