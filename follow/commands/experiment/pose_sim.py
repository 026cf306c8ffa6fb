"""`follow experiment pose-sim`: the command of experiments/pose_sim.py (thesis 4.2)."""
from __future__ import annotations

from experiments import pose_sim
from follow.commands.common import CliError, emit_json, progress


def add_arguments(parser) -> None:
    parser.add_argument("--trials", type=int, default=10000, help="number of trials (thesis: 10000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--method", choices=pose_sim.POSE_METHODS, default="thesis", help="pose from the homography")
    parser.add_argument(
        "--template-noise", action="store_true",
        help="also add the pixel noise to the template features (an alternative reading of 4.2; default: image only)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def run(args) -> int:
    if args.trials < 1:
        raise CliError("--trials must be at least 1")
    try:
        result = pose_sim.simulate(args.trials, args.seed, args.method, template_noise=args.template_noise,
                                   progress=lambda it: progress(it, desc=f"pose-sim {args.method}"))
    except ValueError as error:
        raise CliError(str(error)) from None
    if args.json:
        emit_json(result)
    else:
        print(f"pose-sim method={result['method']} trials={result['trials']} used={result['used']}")
        for group in ("rotation_deg", "translation_m"):
            for name, s in result[group].items():
                th = result["thesis"][group][name]
                print(f"  {name:5s} mean_abs {s['mean_abs']:.4f} std {s['std']:.4f}   (thesis {th['mean_abs']:.4f} / {th['std']:.4f}) [{group.split('_')[1]}]")
        print(f"  pearson yaw/features {result['pearson']['yaw_vs_features']:.4f}  yaw/certainty {result['pearson']['yaw_vs_certainty']:.4f}")
    return 0
