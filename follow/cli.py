"""The `follow` command: a thin dispatcher.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``. Modules are imported only when their command runs, so
``follow --help`` stays fast and a broken optional dependency of one command
cannot break the others.

Contract (../shared/docs/contract.md): a bad argument, a missing file or a
malformed input exits 2 with a one-line error on stderr, never a traceback;
``--json`` prints exactly one JSON object as the last line of stdout.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from follow.commands.common import CliError

# name -> (module, one-line help). Groups map to a nested table.
COMMANDS: dict[str, tuple[str, str] | dict[str, tuple[str, str]]] = {
    "sim": ("follow.commands.sim", "closed-loop simulation of the whole pipeline"),
    "experiment": {
        "pose-sim": ("follow.commands.experiment.pose_sim", "pose-estimation simulation (thesis 4.2)"),
        "recognition": ("follow.commands.experiment.recognition", "matchers on an Oxford-format dataset"),
        "montecarlo": ("follow.commands.experiment.montecarlo", "controller Monte Carlo (thesis 4.4.1.2)"),
        "controller-design": ("follow.commands.experiment.controller_design", "z-domain loop design (thesis 3.6)"),
        "ibvs": ("follow.commands.experiment.ibvs", "IBVS simulations (thesis 3.1.1)"),
        "tracker-replay": ("follow.commands.experiment.tracker_replay", "the tracker on recorded runs' inputs, against the sim's truth"),
    },
    "match": ("follow.commands.match", "match a template against one image"),
    "track": ("follow.commands.track", "the perception pipeline over a video, image folder or MCAP"),
    "bench": {
        "bus": ("follow.commands.bench_bus", "frame latency and throughput between two processes"),
        "perception": ("follow.commands.bench_perception", "perception speed on 640x480 frames"),
        "view": ("follow.commands.bench_view", "CPU cost of the live view; sim fps and latency with and without it"),
        "codec": ("follow.commands.bench_codec", "hot and cold cost of encoding and decoding each bus message"),
        "track": ("follow.commands.bench_track", "the pipeline vs plain OpenCV SIFT on a real clip with ground truth"),
        "stress": ("follow.commands.bench_stress", "the pipeline vs plain OpenCV SIFT on degraded versions of that clip"),
    },
    "drive": ("follow.commands.drive", "drive a Pioneer and print odometry"),
    "ptu": ("follow.commands.ptu", "query and move a PTU-D46"),
    "run": ("follow.commands.run", "launch the services for the real robot"),
    "monitor": ("follow.commands.monitor", "live rates, latencies and state from the bus"),
    "view": ("follow.commands.view", "live view of the camera, detection, paths and plots in a browser"),
    "export": ("follow.commands.export", "a recording with Foxglove's schemas"),
    "record": ("follow.commands.record", "record bus keys to MCAP"),
    "replay": ("follow.commands.replay", "replay an MCAP recording, optionally with services"),
    "calibrate": ("follow.commands.calibrate", "chessboard camera calibration"),
    "enrol": ("follow.commands.enrol", "enrol a shirt template"),
}


class _Parser(argparse.ArgumentParser):
    """argparse exits 2 on bad arguments already; keep its message to one line."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def _add(sub: argparse._SubParsersAction, name: str, entry) -> None:
    if isinstance(entry, dict):
        group = sub.add_parser(name, help=f"{name} subcommands")
        group_sub = group.add_subparsers(dest=f"{name}_command", metavar="SUBCOMMAND", parser_class=_Parser)
        group_sub.required = True
        for child, child_entry in entry.items():
            _add(group_sub, child, child_entry)
        return
    module_name, help_text = entry
    parser = sub.add_parser(name, help=help_text, description=help_text)
    parser.set_defaults(_module=module_name)
    # Arguments are declared by the module; importing it here keeps one source of truth.
    # A module that fails to import still gets a parser, so that `--help` of the others works.
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:  # pragma: no cover - shown to the user
        parser.set_defaults(_import_error=str(error))
        return
    module.add_arguments(parser)


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = _Parser(prog="follow", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    # Only build the parsers on the path the user typed, so unrelated modules are not imported.
    wanted = [a for a in argv if not a.startswith("-")][:2]
    for name, entry in COMMANDS.items():
        if wanted and wanted[0] != name:
            sub.add_parser(name, help=entry[1] if isinstance(entry, tuple) else f"{name} subcommands")
            continue
        if isinstance(entry, dict) and len(wanted) > 1 and wanted[1] in entry:
            entry = {wanted[1]: entry[wanted[1]]}
        _add(sub, name, entry)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if getattr(args, "_import_error", None):
        print(f"follow {args.command}: cannot load: {args._import_error}", file=sys.stderr)
        return 2
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except CliError as error:
        print(f"follow {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"follow {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
