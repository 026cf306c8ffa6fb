"""`follow bench track --dataset DIR`: the pipeline against plain per-frame OpenCV SIFT on a
real clip with ground-truth corners (experiments/planar_tracking.py: POT precision at 5 px,
median alignment error, time per frame, speed ratio; the README's table is its ``--markdown``)."""
from __future__ import annotations

import argparse
import os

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
    from experiments.planar_tracking import DatasetError, load_sequence, markdown, run as run_benchmark
    from services.perception.template import TemplateError

    matchers = [m for m in args.matchers.split(",") if m]
    unknown = [m for m in matchers if m not in MATCHERS]
    if unknown or not matchers:
        raise CliError(f"--matchers {args.matchers!r}: use names from {', '.join(MATCHERS)}")
    if args.step < 1:
        raise CliError("--step must be at least 1")
    cv2.setNumThreads(1)  # the perception service's setting; the baseline gets the same
    try:
        frames = len(load_sequence(args.dataset).frames)
        with progress(total=-(-frames // args.step), desc="bench track", unit="frame") as bar:
            report = run_benchmark(args.dataset, matchers, not args.no_baseline, args.step, lambda: bar.update(1))
    except (DatasetError, TemplateError) as error:
        raise CliError(str(error)) from None
    report["load_avg"] = list(os.getloadavg())
    if args.markdown:
        print(markdown(report))
    if args.json:
        emit_json(report)
    elif not args.markdown:
        for r in report["results"]:
            print(f"{r['method']}: precision {100 * r['precision']:.0f} %, median {r['median_error_px']:.2f} px, {r['ms']:.0f} ms/frame")
    return 0
