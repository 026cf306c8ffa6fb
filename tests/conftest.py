import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# Hypothesis is deterministic unless asked otherwise: the same examples every run and no
# example database, so a red run means a regression, not an unlucky draw. To explore new
# examples locally: HYPOTHESIS_PROFILE=explore (falsifying ones found then get an @example).
# No deadline and no too_slow health check: how long an example takes to run or to draw on a
# shared two-core machine is no test result (the other health checks stay on).
_UNTIMED = dict(database=None, print_blob=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("deterministic", derandomize=True, **_UNTIMED)
settings.register_profile("explore", derandomize=False, **_UNTIMED)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))

REPO = Path(__file__).resolve().parents[1]
GRAF = (REPO / ".." / "shared" / "data" / "graf").resolve()

# Child processes of the tests (services) must find the repo's packages and not draw progress bars.
os.environ.setdefault("FOLLOW_PROGRESS", "0")


@pytest.fixture
def graf_dir() -> Path:
    """The Oxford graf pairs beside the repo (../shared/data/graf). Missing data fails the test:
    a checkout without it must not pass by skipping what it cannot check."""
    if not (GRAF / "img1.png").is_file():
        pytest.fail(f"the graf dataset is not at {GRAF} (../shared/data/graf beside the repo)", pytrace=False)
    return GRAF


@pytest.fixture
def hub_endpoint():
    """A fresh loopback endpoint for one test's bus (tests never share a port)."""
    from follow.supervisor import free_port

    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def python() -> str:
    return sys.executable


@pytest.fixture(autouse=True)
def _every_cpu_after_each_test():
    """A test that opens a bus in this process pins its main thread ([bus] cpus = auto): give
    the next test every CPU back, as a process that does not use the bus would have."""
    yield
    from shared.cpus import unpin_this_thread

    unpin_this_thread()


@pytest.fixture
def follow_cli(capsys):
    """Run the `follow` dispatcher in this process (what the console script runs), for
    commands that open no Zenoh session: returns a CompletedProcess (exit code, stdout, stderr)."""
    import cv2

    from follow.cli import main

    def run(*args: str) -> subprocess.CompletedProcess:
        capsys.readouterr()
        try:
            code = main(list(args))
        except SystemExit as exit:  # argparse's refusals: what the process would exit with
            code = exit.code if isinstance(exit.code, int) else 1
        captured = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, captured.out, captured.err)

    threads = cv2.getNumThreads()
    yield run
    cv2.setNumThreads(threads)  # commands set their own (as their processes would), not the next test's
