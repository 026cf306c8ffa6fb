"""`follow bench track --dataset DIR`: the pipeline against plain per-frame OpenCV SIFT on a
real clip with ground-truth corners (experiments/planar_tracking.py: POT precision at 5 px,
median alignment error, time per frame, speed ratio; the README's table is its ``--markdown``)."""
from __future__ import annotations

import argparse
import os
from typing import Callable

import cv2

from follow.commands.common import CliError, emit_json, progress
from services.perception.matchers import MATCHERS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dataset", default="../shared/data/pot-V25_2", help="POT-format sequence folder")
    parser.add_argument("--matchers", default="sift,klt", help="comma-separated pipeline matchers (default sift,klt)")
    parser.add_argument("--step", type=int, default=1, help="take every STEP-th frame (default 1: all)")
    parser.add_argument("--no-baseline", action="store_true", help="skip plain OpenCV SIFT")
    parser.add_argument("--markdown", action="store_true", help="print the README table")
    parser.add_argument("--json", action="store_true")


def run(args: argparse.Namespace) -> int:
    from experiments.planar_tracking import load_sequence, markdown, run as run_benchmark

    matchers = [m for m in args.matchers.split(",") if m]
    unknown = [m for m in matchers if m not in MATCHERS]
    if unknown or not matchers:
        raise CliError(f"--matchers {args.matchers!r}: use names from {', '.join(MATCHERS)}")
    if args.step < 1:
        raise CliError("--step must be at least 1")
    def lines(report: dict) -> list[str]:
        return [f"{r['method']}: precision {100 * r['precision']:.0f} %, median {r['median_error_px']:.2f} px, {r['ms']:.0f} ms/frame"
                for r in report["results"]]

    return benchmark_command(args, "bench track", lambda: -(-len(load_sequence(args.dataset).frames) // args.step),
                             lambda on_frame: run_benchmark(args.dataset, matchers, not args.no_baseline, args.step, on_frame),
                             markdown, lines)


def benchmark_command(args: argparse.Namespace, desc: str, frames: Callable[[], int], benchmark: Callable[[Callable[[], None]], dict],
                      markdown: Callable[[dict], str], lines: Callable[[dict], list[str]]) -> int:
    """Run a clip benchmark with a progress bar over ``frames()`` frames; print its markdown
    table, JSON or summary ``lines``. A bad dataset or template: CliError."""
    from experiments.planar_tracking import DatasetError
    from services.perception.template import TemplateError

    cv2.setNumThreads(1)  # the perception service's setting; the baseline gets the same
    try:
        with progress(total=frames(), desc=desc, unit="frame") as bar:
            report = benchmark(lambda: bar.update(1))
    except (DatasetError, TemplateError) as error:
        raise CliError(str(error)) from None
    report["load_avg"] = list(os.getloadavg())
    if args.markdown:
        print(markdown(report))
    if args.json:
        emit_json(report)
    elif not args.markdown:
        print("\n".join(lines(report)))
    return 0
