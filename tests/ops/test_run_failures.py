"""`follow run` as a real process when a service refuses its config at start (issue 18.3): the
service exits 2 once, is not restarted, and `follow run` stops and prints its error line."""
import os
import subprocess
import sys
from pathlib import Path

from follow.supervisor import free_port

REPO = Path(__file__).resolve().parents[2]


def test_a_service_exiting_2_is_not_retried_and_its_error_is_printed(tmp_path):
    hub = f"tcp/127.0.0.1:{free_port()}"
    missing_camera = str(tmp_path / "no-such-camera.mjpg")  # --check does not open cameras: capture finds out
    env = {**os.environ, "PYTHONPATH": str(REPO), "FOLLOW_PROGRESS": "0"}
    proc = subprocess.run([sys.executable, "-m", "follow", "run", "--services", "capture,tracker", "--duration", "60",
                           "--set", f'bus.connect=["{hub}"]', "--set", "capture.source=camera",
                           "--set", f"capture.device={missing_camera}", "--log-dir", str(tmp_path / "logs")],
                          env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    error = [line for line in proc.stderr.splitlines() if line.startswith("follow run: error:")]
    assert error == [f"follow run: error: capture exited with 2, not restarted: config: camera '{missing_camera}': cannot open "
                     f"(no such device or URL) (log: {tmp_path / 'logs' / 'capture.log'}); every service stopped"], proc.stderr
    assert "Traceback" not in proc.stderr
    log = (tmp_path / "logs" / "capture.log").read_text()
    assert log.count('msg="started') == 1  # one start: the same config would fail the same way
    assert "started capture (pid" in proc.stderr and "tracker (pid" in proc.stderr  # the other one ran, then was stopped


async def test_a_port_clash_is_one_plain_line(hub_endpoint, tmp_path):
    """Issue 18.7: a second hub on a port in use said so with Rust source paths."""
    import asyncio

    from shared.bus import Bus, BusConfig

    first = Bus.open(BusConfig(robot="clash", connect=[], listen=[hub_endpoint]))
    config = tmp_path / "hub.toml"
    config.write_text(f'[bus]\nconnect = ["{hub_endpoint}"]\n')
    try:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "follow", "run", "--hub-only", "--config", str(config), "--duration", "30",
            env={**os.environ, "PYTHONPATH": str(REPO)}, cwd=tmp_path, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        _out, err = await asyncio.wait_for(proc.communicate(), 120)
    finally:
        first.close()
    assert proc.returncode == 2
    assert err.decode().strip() == (f"follow run: error: cannot open the hub on {hub_endpoint}: the address is already in use "
                                    "(another follow run or follow sim listens there?); give it another [bus] connect")


def test_zenoh_error_lines():
    from follow.commands.common import zenoh_error

    raw = RuntimeError("Can not create a new TCP listener bound to tcp/127.0.0.1:7982: [127.0.0.1:7982: Address already in use "
                       "(os error 98) at /root/.cargo/git/checkouts/zenoh/io/zenoh-link-commons/src/tcp.rs:61.] at "
                       "/root/.cargo/git/checkouts/zenoh/io/zenoh-links/zenoh-link-tcp/src/unicast.rs:338.")
    assert zenoh_error(raw) == "the address is already in use (another follow run or follow sim listens there?)"
    assert zenoh_error(RuntimeError("Invalid TLS config\n  at /x/y/src/lib.rs:12.")) == "Invalid TLS config"
    assert zenoh_error(RuntimeError()) == "RuntimeError"
