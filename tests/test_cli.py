"""The outer contract of the `follow` command: bad input exits 2 with one line, no traceback."""
import subprocess
import sys

import pytest

from follow.cli import main


def _follow(*args):
    return subprocess.run([sys.executable, "-m", "follow", *args], capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("args", [
    ["no-such-command"],
    ["sim", "--speed", "-1"],
    ["sim", "--inject", "explode@3"],
    ["sim", "--inject", "kill:nobody@3"],
    ["sim", "--inject", "garbage@soon"],
    ["sim", "--scenario", "moonwalk"],
    ["sim", "--plot", "/no/such/folder/x.png"],
    ["bench", "bus", "--frames", "3"],
])
def test_bad_arguments_exit_2_with_one_line(args):
    result = _follow(*args)
    assert result.returncode == 2, result
    lines = [l for l in result.stderr.splitlines() if l.strip()]
    assert "Traceback" not in result.stderr
    assert len(lines) <= 3  # argparse prints its usage line before the one-line error
    assert "error" in lines[-1]


def test_help_lists_every_contract_command(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for command in ("sim", "experiment", "match", "bench", "drive", "ptu", "run", "monitor", "record", "replay", "calibrate", "enrol"):
        assert command in out
