"""`follow experiment montecarlo`: the command of experiments/montecarlo.py (thesis 4.4.1.2)."""
from __future__ import annotations

import time

from experiments import montecarlo as mc
from follow.commands.common import CliError, emit_json, progress
from services.controller.laws import HYBRID_WEIGHTING


def add_arguments(parser) -> None:
    parser.add_argument("--runs", type=int, default=1000, help="number of random targets (default 1000)")
    parser.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    parser.add_argument("--plot", metavar="FILE.png", help="write a figure-4.12 style map")
    parser.add_argument("--controllers", default=",".join(mc.CONTROLLERS),
                        help=f"comma-separated subset of {','.join(mc.CONTROLLERS)}")
    parser.add_argument("--jobs", type=int, default=1,
                        help="processes to split each controller's runs over (default 1; the same outcomes)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON line")


def run(args) -> int:
    if args.runs < 1 or args.runs > mc.MAX_RUNS:
        raise CliError(f"--runs {args.runs}: expected 1..{mc.MAX_RUNS}")
    if args.seed < 0:
        raise CliError(f"--seed {args.seed}: expected a non-negative integer")
    if args.jobs < 1:
        raise CliError(f"--jobs {args.jobs}: expected a positive integer")
    names = [n.strip() for n in args.controllers.split(",") if n.strip()]
    unknown = [n for n in names if n not in mc.CONTROLLERS]
    if unknown or not names:
        raise CliError(f"--controllers: unknown {unknown or names}; choose from {','.join(mc.CONTROLLERS)}")
    if args.plot and not args.plot.lower().endswith(".png"):
        raise CliError(f"--plot {args.plot}: expected a .png file name")
    started = time.perf_counter()
    with progress(total=mc.steps_per_controller() * len(names), desc="montecarlo") as bar:
        targets, results = mc.run_all(args.runs, args.seed, names, bar=bar, jobs=args.jobs)
    summary = {
        "runs": args.runs,
        "seed": args.seed,
        "hybrid_weighting": HYBRID_WEIGHTING,
        "controllers": {name: out.summary() for name, out in results.items()},
        "elapsed_s": round(time.perf_counter() - started, 2),
    }
    # `hybrid` is the weighting chosen in docs/tracking-control.md; report it under its own name too
    if HYBRID_WEIGHTING in results:
        summary["controllers"]["hybrid"] = results[HYBRID_WEIGHTING].summary()
    if args.plot:
        try:
            mc.plot(args.plot, targets, results)
        except OSError as error:
            raise CliError(f"--plot {args.plot}: {error.strerror or error}") from None
        summary["plot"] = args.plot
    if args.json:
        emit_json(summary)
    else:
        for name, s in summary["controllers"].items():
            print(f"{name:15s} success {100 * s['success_rate']:5.1f} %  failures {s['failures']:4d}  "
                  f"{s['failure_causes']}")
    return 0
