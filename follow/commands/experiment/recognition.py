"""`follow experiment recognition`: the command of experiments/recognition.py."""
from __future__ import annotations

import cv2

from experiments import recognition
from follow.commands.common import CliError, emit_json, progress


def add_arguments(parser) -> None:
    parser.add_argument("--dataset", required=True, help="directory with img1.*, imgN.*, H1toNp")
    parser.add_argument("--matcher", default="all", help=f"one of {', '.join(recognition.MATCHERS)} or all")
    parser.add_argument("--refine", choices=("ecc", "none"), default="ecc", help="photometric refinement of the homography")
    parser.add_argument("--tolerance-px", type=float, default=4.0, help="corner error under which a pair is recognised")
    parser.add_argument("--json", action="store_true")


def run(args) -> int:
    names = list(recognition.MATCHERS) if args.matcher == "all" else [args.matcher]
    for name in names:
        if name not in recognition.MATCHERS:
            raise CliError(f"unknown matcher {name!r}; use one of {', '.join(recognition.MATCHERS)} or all")
    cv2.setNumThreads(2)
    try:
        template, pairs = recognition.load_dataset(args.dataset)
    except recognition.DatasetError as error:
        raise CliError(str(error)) from None
    results = {}
    for name in progress(names, desc="recognition"):
        try:
            results[name] = recognition.evaluate(name, template, pairs, args.refine, args.tolerance_px)
        except recognition.TemplateError as error:
            raise CliError(f"{name}: {error}") from None
    out = {"dataset": str(args.dataset), "refine": args.refine, "tolerance_px": args.tolerance_px, "matchers": results}
    if args.json:
        emit_json(out)
    else:
        for name, r in results.items():
            cells = " ".join(f"{p['pair']}:{'-' if p['corner_error_px'] is None else format(p['corner_error_px'], '.2f')}" for p in r["pairs"])
            print(f"{name:6s} rate {r['recognition_rate']:.2f} fps {r['fps']:.2f}  {cells}")
    return 0
