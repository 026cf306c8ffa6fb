"""`follow record FILE.mcap`: record bus keys to an MCAP file (format: shared/recording.py).

Records every sample under ``follow/<robot>/**`` by default, or the key expressions
given with ``--keys`` (relative ones are taken under ``follow/<robot>/``: ``--keys
camera/frame perception/pose``). Stops on Ctrl-C/SIGTERM, after ``--duration`` seconds,
or after ``--count`` messages, and closes the file properly (summary and index). A recording
of nothing says why on stderr: nothing on those keys at the endpoint, and the robot names
seen there (follow/bus_presence.py).
"""
from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path

from follow.bus_presence import BusPresence
from follow.commands.common import CliError, emit_json, progress
from follow.config_schema import add_bus_arguments, stop_event, tool_bus_config
from shared.recording import COMPRESSIONS, Recorder, RecordingError
from shared.config import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap", help="the recording to write (overwritten)")
    parser.add_argument("--keys", nargs="+", metavar="KEYEXPR", help="key expressions to record (default follow/<robot>/**)")
    parser.add_argument("--duration", type=float, help="stop after S seconds")
    parser.add_argument("--count", type=int, help="stop after N messages")
    parser.add_argument("--compression", choices=COMPRESSIONS, default="lz4",
                        help="chunk compression (default lz4: the cheapest on a busy robot CPU)")
    parser.add_argument("--json", action="store_true")
    add_bus_arguments(parser)


def key_expressions(keys: list[str] | None, root: str) -> list[str]:
    """Absolute key expressions: ``None`` -> ``<root>/**``; relative ones go under ``root``."""
    if not keys:
        return [f"{root}/**"]
    out = []
    for key in keys:
        key = key.strip().strip("/")
        if not key:
            raise CliError("--keys: empty key expression")
        out.append(key if key.startswith("follow/") else f"{root}/{key}")
    return out


async def record(bus, path: Path, exprs: list[str], stop: asyncio.Event, compression: str = "lz4",
                 count: int | None = None) -> Recorder:
    """Record ``exprs`` from ``bus`` into ``path`` until ``stop`` is set (or ``count`` messages)."""
    recorder = Recorder(path, bus.keys.robot, exprs, compression)
    bar = progress(total=count, desc="record", unit="msg")

    def on_sample(key: str, payload: bytes) -> None:
        if recorder.closed:
            return
        recorder.write(key, payload)
        bar.update(1)
        if count is not None and recorder.messages >= count:
            stop.set()

    try:
        for expr in exprs:
            bus.subscribe_raw(expr, on_sample)
        await stop.wait()
    finally:
        recorder.close()
        bar.close()
    return recorder


async def _main(args: argparse.Namespace) -> dict:
    from shared.bus import Bus

    cfg = tool_bus_config(args)
    exprs = key_expressions(args.keys, f"follow/{cfg.robot}")
    bus = Bus.open(cfg)
    stop = stop_event(args.duration)
    print(f"follow record: recording {', '.join(exprs)} to {args.file} (Ctrl-C stops)", file=sys.stderr)
    started = time.monotonic()
    presence = None
    hint = None
    try:
        presence = BusPresence(bus, cfg)
        recorder = await record(bus, Path(args.file), exprs, stop, args.compression, args.count)
        if recorder.messages == 0:
            hint = presence.hint(exprs)
    finally:
        if presence is not None:
            presence.close()
        bus.close()
    if hint:
        print(f"follow record: {hint}", file=sys.stderr)
    return {
        "file": str(args.file),
        "keys": exprs,
        "messages": recorder.messages,
        "bytes": recorder.bytes,
        "undecodable": recorder.undecodable,
        "duration_s": time.monotonic() - started,
        "counts": dict(sorted(recorder.counts.items())),
        "nothing_seen": hint,
    }


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise CliError("--duration must be positive")
    if args.count is not None and args.count < 1:
        raise CliError("--count must be at least 1")
    if not Path(args.file).parent.exists() and str(Path(args.file).parent) not in ("", "."):
        raise CliError(f"folder not found: {Path(args.file).parent}")
    try:
        result = asyncio.run(_main(args))
    except (ConfigError, RecordingError) as error:
        raise CliError(str(error)) from None
    if args.json:
        emit_json(result)
    else:
        print(f"recorded {result['messages']} messages ({result['bytes'] / 1e6:.1f} MB) in {result['duration_s']:.1f} s to {result['file']}")
        for key, n in result["counts"].items():
            print(f"  {n:8d}  {key}")
    return 0
