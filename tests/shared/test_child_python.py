"""A child process runs the parent's code wherever it starts (shared/child_python.py)."""
import subprocess
import sys

import pytest

from shared.child_python import CODE_ROOT, child_env, module_command


@pytest.fixture
def decoy(tmp_path):
    """A directory holding another `follow` package, as another checkout of the repo would."""
    package = tmp_path / "follow"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "__main__.py").write_text("print('decoy'); raise SystemExit(3)\n")
    return tmp_path


def test_a_plain_child_started_in_another_checkout_runs_that_checkouts_code(decoy):
    # what the services did before: the current directory's package wins
    done = subprocess.run([sys.executable, "-m", "follow", "--help"], cwd=decoy, capture_output=True, text=True)
    assert done.returncode == 3 and "decoy" in done.stdout


@pytest.mark.skipif(sys.version_info < (3, 11), reason="-P needs Python 3.11")
def test_a_child_started_in_another_checkout_runs_the_parents_code(decoy):
    done = subprocess.run(module_command("follow", "--help"), cwd=decoy, capture_output=True, text=True, env=child_env())
    assert done.returncode == 0, done.stderr
    assert "decoy" not in done.stdout and "usage" in done.stdout


def test_the_code_root_goes_first_on_pythonpath_once():
    env = child_env({"PYTHONPATH": f"/elsewhere:{CODE_ROOT}", "HOME": "/root"})
    assert env["PYTHONPATH"].split(":") == [str(CODE_ROOT), "/elsewhere"] and env["HOME"] == "/root"
    assert child_env({})["PYTHONPATH"] == str(CODE_ROOT)
    assert (CODE_ROOT / "shared" / "child_python.py").is_file()
