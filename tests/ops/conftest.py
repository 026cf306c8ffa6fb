import subprocess

import pytest


@pytest.fixture
def follow_cli(capsys):
    """Run the `follow` dispatcher in this process (what the console script runs), for
    commands that open no Zenoh session: returns a CompletedProcess (exit code, stdout, stderr)."""
    from follow.cli import main

    def run(*args: str) -> subprocess.CompletedProcess:
        capsys.readouterr()
        code = main(list(args))
        captured = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, captured.out, captured.err)

    return run
