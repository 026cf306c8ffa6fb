"""What every subcommand shares: the one error type, JSON output, progress bars."""
from __future__ import annotations

import json
import math
import os
import re
import sys
from pathlib import Path
from typing import Any, Iterable


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def not_implemented(name: str) -> int:
    print(f"follow {name}: not implemented yet", file=sys.stderr)
    return 2


def json_safe(value: Any) -> Any:
    """numpy scalars/arrays and non-finite floats made JSON-safe (NaN/inf -> null)."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def emit_json(obj: dict) -> None:
    """Print exactly one JSON object as the last line of stdout."""
    sys.stdout.write(json.dumps(json_safe(obj), allow_nan=False) + "\n")
    sys.stdout.flush()


def parse_numbers(values, count: int, option: str, kind=int) -> list:
    """``count`` numbers given either as separate arguments (``--box 1 2 3 4``) or as one
    comma-separated one (``--box 1,2,3,4``); CliError naming ``option`` otherwise."""
    text = ",".join(values) if isinstance(values, (list, tuple)) else str(values)
    parts = [p for p in text.replace(" ", ",").split(",") if p]
    try:
        numbers = [kind(p) for p in parts]
    except ValueError:
        numbers = []
    if len(numbers) != count or not all(math.isfinite(v) for v in numbers):
        raise CliError(f"{option} takes {count} numbers, comma- or space-separated, not {text!r}")
    return numbers


def parse_box(values, option: str = "--box") -> tuple[int, int, int, int]:
    """X, Y, W, H (pixels, W and H positive) in either form of parse_numbers."""
    x, y, w, h = parse_numbers(values, 4, option)
    if w <= 0 or h <= 0:
        raise CliError(f"{option} must be X,Y,W,H with positive W and H, not {x},{y},{w},{h}")
    return x, y, w, h


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an IP literal, bracketed IPv6 too, or ``localhost``) is this machine only."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def existing_file(path: str | os.PathLike, what: str = "file") -> Path:
    p = Path(path)
    if not p.is_file():
        raise CliError(f"{what} not found: {p}")
    return p


def camera_from_arg(path: str | None):
    """The calibration named by a ``--camera`` option (a CameraModel), None when it is not
    given; CliError when the file is missing or not a calibration."""
    if not path:
        return None
    from shared.camera import CameraFileError, CameraModel

    try:
        return CameraModel.load(existing_file(path, "camera file"))
    except CameraFileError as error:
        raise CliError(str(error)) from None


def stop_process(process, timeout_s: float = 10.0) -> None:
    """End a child process (a ``subprocess.Popen``): SIGTERM, then SIGKILL if it has not
    ended within ``timeout_s``; reaped either way."""
    import subprocess

    process.terminate()
    try:
        process.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def progress(iterable: Iterable | None = None, total: int | None = None, desc: str = "", **kw):
    """A tqdm progress bar on stderr (off with FOLLOW_PROGRESS=0)."""
    from tqdm import tqdm

    disable = os.environ.get("FOLLOW_PROGRESS", "1") == "0"
    if not sys.stderr.isatty():
        kw.setdefault("mininterval", 5.0)  # a log file gets a line every few seconds, not a flood
    return tqdm(iterable, total=total, desc=desc, file=sys.stderr, disable=disable, leave=False, **kw)


def parse_cpus(text: str, option: str) -> str:
    """``text`` if it is a valid ``[bus] cpus`` value here (auto, none, "0,1"), else CliError
    naming ``option``."""
    from shared.cpus import allowed_cpus, parse_cpu_spec, supported

    if not supported():
        return text  # nothing is pinned here anyway
    try:
        parse_cpu_spec(text, allowed_cpus())
    except ValueError as error:
        raise CliError(f"{option}: {error}") from None
    return text


_RUST_SOURCE = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


def zenoh_error(error: BaseException) -> str:
    """A Zenoh error as one line for a user: its text on one line, without the Rust source
    locations Zenoh appends (``at /root/.cargo/.../tcp.rs:61.``), and an endpoint in use said
    plainly."""
    text = _RUST_SOURCE.sub("", " ".join(str(error).split())).strip()
    if "Address already in use" in text:
        return "the address is already in use (another follow run or follow sim listens there?)"
    return text.replace("[", "").replace("]", "") or type(error).__name__
