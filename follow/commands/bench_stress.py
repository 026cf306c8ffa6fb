"""`follow bench stress [--dataset DIR] [--only NAMES]`: the default pipeline against plain
per-frame OpenCV SIFT on degraded versions of a real clip with ground truth
(experiments/stress.py; the README's table is its ``--markdown``)."""
from __future__ import annotations

import argparse

from follow.commands.bench_track import benchmark_command
from follow.commands.common import CliError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", default="../shared/data/pot-V25_2", help="POT-format sequence folder")
    parser.add_argument("--only", default="", help="comma-separated degradation names (default: all; see --list)")
    parser.add_argument("--list", action="store_true", help="print the degradation names and exit")
    parser.add_argument("--markdown", action="store_true", help="print the README table")
    parser.add_argument("--json", action="store_true")


def run(args: argparse.Namespace) -> int:
    from experiments.degradations import DEGRADATIONS
    from experiments.stress import frames_of, markdown, run as run_benchmark

    if args.list:
        print("\n".join(DEGRADATIONS))
        return 0
    names = [n.strip() for n in args.only.split(",") if n.strip()] or list(DEGRADATIONS)
    unknown = [n for n in names if n not in DEGRADATIONS]
    if unknown:
        raise CliError(f"--only: unknown degradation {unknown[0]!r} (follow bench stress --list)")
    def lines(report: dict) -> list[str]:
        return [f"{row['degradation']}: default {100 * row['pipeline']['precision']:.0f} % / {row['pipeline']['median_error_px']:.2f} px, "
                f"plain SIFT {100 * row['plain']['precision']:.0f} % / {row['plain']['median_error_px']:.2f} px" for row in report["rows"]]

    return benchmark_command(args, "bench stress", lambda: frames_of(args.dataset, names),
                             lambda on_frame: run_benchmark(args.dataset, names, on_frame), markdown, lines)
