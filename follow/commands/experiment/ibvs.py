"""`follow experiment ibvs`: the command of experiments/ibvs.py."""
from __future__ import annotations

import math
import sys
from pathlib import Path

from experiments import ibvs
from follow.commands.common import CliError, emit_json


def add_arguments(parser) -> None:
    parser.add_argument("--duration", type=float, default=ibvs.DURATION_S, help="simulated seconds per case (default 5)")
    parser.add_argument("--plot", metavar="FILE.png", help="feature trajectories and camera paths")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def run(args) -> int:
    if not (math.isfinite(args.duration) and 0.1 <= args.duration <= 120.0):
        raise CliError(f"--duration must be between 0.1 and 120 s, not {args.duration}")
    if args.plot and not Path(args.plot).resolve().parent.is_dir():
        raise CliError(f"cannot write plot {args.plot}: no such directory")
    runs = ibvs.run_all(args.duration)
    summaries = {name: run.summary() for name, run in runs.items()}
    out = sys.stderr if args.json else sys.stdout
    print(f"{'case':<22}{'final err px':>13}{'settle s':>10}{'path m':>9}{'pos err m':>10}{'rot err deg':>12}", file=out)
    for name, s in summaries.items():
        final = "diverged" if s["diverged"] else f"{s['final_feature_error_px']:.3g}"
        settle = "-" if s["settling_time_s"] is None else f"{s['settling_time_s']:.3f}"
        print(f"{name:<22}{final:>13}{settle:>10}{s['camera_path_length_m']:>9.3f}"
              f"{s['final_position_error_m']:>10.3g}{s['final_rotation_error_deg']:>12.3g}", file=out)
    out.flush()
    if args.plot:
        try:
            ibvs.plot_runs(runs, args.plot)
        except OSError as error:
            raise CliError(f"cannot write plot {args.plot}: {error.strerror or error}") from None
        print(f"plot written to {args.plot}", file=sys.stderr)
    if args.json:
        emit_json({
            "focal_px": ibvs.FOCAL_PX,
            "sim_step_s": ibvs.SIM_STEP_S,
            "duration_s": args.duration,
            "settling_band": ibvs.SETTLING_FRACTION,
            "initial_pose": ibvs.INITIAL_POSE_W.tolist(),
            "desired_pose": ibvs.DESIRED_POSE_W.tolist(),
            "cases": summaries,
        })
    return 0
