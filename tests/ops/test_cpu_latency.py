"""follow.cpu_latency: the PM QoS request is written as the kernel wants it and held while open."""
import os
import struct
import subprocess
import sys

import pytest

from follow import cpu_latency


def test_request_is_a_native_32_bit_value_held_until_the_block_ends(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    before = len(os.listdir("/proc/self/fd"))
    with cpu_latency.hold(25, str(device)) as held:
        assert held == 25
        assert len(os.listdir("/proc/self/fd")) == before + 1  # the request lives in the open descriptor
    assert len(os.listdir("/proc/self/fd")) == before
    assert device.read_bytes() == struct.pack("=i", 25)
    with cpu_latency.hold(None, str(device)) as held:  # no request asked for: nothing opened
        assert held is None


@pytest.mark.parametrize("value", [-1, 2**31, 1.5, True, "0"])
def test_bad_values_are_refused_before_anything_is_opened(value, tmp_path):
    with pytest.raises(cpu_latency.CpuLatencyError, match="whole number of microseconds"):
        cpu_latency.open_request(value, str(tmp_path / "never-created"))
    assert not (tmp_path / "never-created").exists()


def test_missing_device_and_no_permission_say_what_to_do(tmp_path):
    with pytest.raises(cpu_latency.CpuLatencyError, match="no PM QoS CPU latency interface"):
        cpu_latency.open_request(0, str(tmp_path / "missing"))
    locked = tmp_path / "locked"
    locked.write_bytes(b"")
    locked.chmod(0o400)
    if os.access(locked, os.W_OK):
        pytest.skip("running as root: every file is writable")
    with pytest.raises(cpu_latency.CpuLatencyError, match="root"):
        cpu_latency.open_request(0, str(locked))


def test_the_kernel_reports_the_held_request(tmp_path):
    device = cpu_latency.DEVICE
    if not os.path.exists(device) or not os.access(device, os.W_OK):
        pytest.skip(f"{device} absent or not writable here")
    with cpu_latency.hold(0):
        with open(device, "rb") as current:  # reading gives the aggregate request in force
            assert struct.unpack("=i", current.read(4))[0] == 0


def test_module_cli_refuses_bad_arguments_with_one_line():
    proc = subprocess.run([sys.executable, "-m", "follow.cpu_latency", "soon"], capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "usage" in proc.stderr
