"""`follow view` and `follow sim --listen/--view` refusals: one line, exit 2, nothing served."""
import socket
import subprocess
import sys

from follow.commands.sim import parse_listen


def test_view_refuses_a_non_loopback_host_without_tls(follow_cli):
    result = follow_cli("view", "--host", "0.0.0.0", "--port", "0")
    assert result.returncode == 2 and "--tls-cert" in result.stderr and result.stderr.count("\n") == 1


def test_view_refuses_half_tls_and_bad_numbers(follow_cli, tmp_path):
    assert follow_cli("view", "--tls-cert", str(tmp_path / "c.pem")).returncode == 2
    assert follow_cli("view", "--port", "70000").returncode == 2
    assert follow_cli("view", "--image-hz", "0").returncode == 2
    missing = follow_cli("view", "--tls-cert", str(tmp_path / "c.pem"), "--tls-key", str(tmp_path / "k.pem"))
    assert missing.returncode == 2 and "not found" in missing.stderr


def test_sim_listen_must_be_a_free_loopback_tcp_endpoint(follow_cli):
    assert follow_cli("sim", "--listen", "udp/127.0.0.1:7447").returncode == 2
    remote = follow_cli("sim", "--listen", "tcp/0.0.0.0:7447")
    assert remote.returncode == 2 and "loopback" in remote.stderr
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        clash = follow_cli("sim", "--listen", f"tcp/127.0.0.1:{port}")
        assert clash.returncode == 2 and "cannot listen there" in clash.stderr and clash.stderr.count("\n") == 1
    assert parse_listen(f"tcp/127.0.0.1:{port}") == f"tcp/127.0.0.1:{port}"


def test_bench_view_refuses_bad_numbers(follow_cli):
    assert follow_cli("bench", "view", "--duration", "1").returncode == 2
    assert follow_cli("bench", "view", "--fps", "100").returncode == 2


def test_bench_view_cpu_seconds_reads_proc():
    import os
    import time

    from follow.commands.bench_view import cpu_seconds

    before = cpu_seconds(os.getpid())
    end = time.process_time() + 0.2
    while time.process_time() < end:  # burn 0.2 s of CPU in this process
        pass
    assert cpu_seconds(os.getpid()) - before >= 0.15


def test_bench_view_client_figures_per_image():
    from follow.commands.bench_view import _client_figures

    figures = _client_figures(images=50, errors=1, wall_s=10.0, cpu_s=0.5)
    assert figures == {"client_images_hz": 5.0, "client_errors": 1, "view_cpu_ms_per_image": 10.0}
    assert _client_figures(images=0, errors=0, wall_s=10.0, cpu_s=0.5)["view_cpu_ms_per_image"] is None
