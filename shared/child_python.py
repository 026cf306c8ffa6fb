"""The command line and environment of a child Python process that runs this project's code.

``python -m services.x`` puts the *current directory* first on the module path. A service
started from inside another checkout of this repository (or any directory holding a
``services``, ``shared`` or ``follow`` package) therefore ran that directory's code, not the
code of the command that started it: the parent one version, its services another, and no
error said so (a measurement ran a branch's command with main's services this way). A
child is started with ``-P`` (Python 3.11+: the current directory is not put on the path)
and with the parent's own code root first on ``PYTHONPATH``, so it imports exactly what the
parent imported, installed or not, from wherever it was started. (On Python 3.10 there is
no ``-P``: the code root is still on the path, after the current directory.)
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Mapping, Optional

#: the directory holding this project's top-level packages (follow, services, shared)
CODE_ROOT = Path(__file__).resolve().parents[1]


def module_command(module: str, *args: str) -> list[str]:
    """``[python, -P, -m, module, *args]`` with this interpreter (``-P`` where it exists)."""
    safe_path = ["-P"] if sys.version_info >= (3, 11) else []
    return [sys.executable, *safe_path, "-m", module, *args]


def child_env(env: Optional[Mapping[str, str]] = None) -> dict[str, str]:
    """``env`` (default: ours) with :data:`CODE_ROOT` first on ``PYTHONPATH``."""
    out = dict(os.environ if env is None else env)
    rest = [part for part in out.get("PYTHONPATH", "").split(os.pathsep) if part and part != str(CODE_ROOT)]
    out["PYTHONPATH"] = os.pathsep.join([str(CODE_ROOT), *rest])
    return out
