"""`follow export FILE.mcap --foxglove OUT.mcap`: a recording with Foxglove's well-known
schemas, to open in Foxglove as is (follow/foxglove_export.py: channels and why)."""
from __future__ import annotations

import argparse
from pathlib import Path

from follow.commands.common import CliError, emit_json, existing_file, progress


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", metavar="FILE.mcap", help="a recording of follow record / follow sim --record")
    parser.add_argument("--foxglove", type=Path, required=True, metavar="OUT.mcap",
                        help="write the Foxglove-schema MCAP here (overwritten)")
    parser.add_argument("--json", action="store_true", help="print the channel counts as one JSON object")


def run(args: argparse.Namespace) -> int:
    from shared import recording as rec
    from follow.foxglove_export import export

    source = existing_file(args.recording, "recording")
    out = Path(args.foxglove)
    if not out.parent.exists():
        raise CliError(f"--foxglove: folder {out.parent} does not exist")
    if out.resolve() == source.resolve():
        raise CliError("--foxglove must not overwrite the recording itself")
    try:
        total = rec.info(source).messages
        with progress(total=total or None, desc="export", unit="msg") as bar:
            result = export(source, out, progress=bar)
    except rec.RecordingError as error:
        raise CliError(str(error)) from None
    if result["messages_in"] == 0:
        raise CliError(f"{source}: no messages to export")
    result["path"] = str(out)
    if args.json:
        emit_json(result)
    else:
        print(f"exported {result['messages_in']} messages ({result['rejected']} refused) to {out}: "
              + ", ".join(f"{t} {n}" for t, n in result["channels"].items()))
    return 0
