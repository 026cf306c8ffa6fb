"""`follow experiment tracker-replay FILE.mcap ...`: the tracker replayed on recorded runs'
own inputs, scored against the sim's truth (follow/tracker_replay.py).

The recordings are ``follow sim --record FILE.mcap`` runs, or ``follow record FILE.mcap --keys
perception/pose hardware/odom sim/truth`` beside one (far smaller: no frames). ``--set
tracker.KEY=VALUE`` (and ``--config``) give the tracker configuration replayed; run it twice to
compare two settings on the same detections.
"""
from __future__ import annotations

from follow.commands.common import CliError, emit_json, progress
from services.tracker.ekf import TrackerConfig
from shared import config as configlib
from shared.recording import RecordingError


def add_arguments(parser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE.mcap", help="recordings with perception/pose, hardware/odom and sim/truth")
    parser.add_argument("--config", help="a robot config (TOML) whose [tracker] section is replayed")
    parser.add_argument("--set", action="append", default=[], metavar="tracker.KEY=VALUE",
                        help="override a [tracker] value (repeatable)")
    parser.add_argument("--step", type=float, default=0.05, help="seconds between the estimates scored (default 0.05)")
    parser.add_argument("--json", action="store_true", help="print the scores as one JSON line")


def tracker_config(path: str | None, overrides: list[str]) -> TrackerConfig:
    """[tracker] of ``path`` with ``overrides`` applied; CliError naming the bad key."""
    others = [s for s in overrides if not s.strip().startswith("tracker.")]
    if others:
        raise CliError(f"--set {others[0]!r}: only tracker.KEY=VALUE is replayed here")
    try:
        raw = configlib.apply_overrides(configlib.load_file(path) if path else {}, overrides)
        return configlib.section(TrackerConfig, raw.get("tracker"), "tracker")
    except configlib.ConfigError as error:
        raise CliError(str(error)) from None


def run(args) -> int:
    from follow.tracker_replay import ReplayError, errors, read_inputs, replay, score

    if not 0.001 <= args.step <= 1.0:
        raise CliError(f"--step {args.step}: expected 0.001..1 s")
    config = tracker_config(args.config, args.set)
    per_run, counters, refused = [], [], 0
    for path in progress(args.files, desc="tracker-replay", unit="run"):
        try:
            inputs = read_inputs(path)
            refused += inputs.refused
            replayed = replay(inputs, config, args.step)
            per_run.append(errors(replayed, inputs.truth))
        except (OSError, RecordingError, ReplayError) as error:
            raise CliError(f"{path}: {error}") from None
        counters.append(replayed.counters)
    result = {"set": args.set, "model": config.model, **score(per_run, config.lost_after_s, counters),
              "refused_payloads": refused}
    if args.json:
        emit_json(result)
        return 0
    print(f"tracker-replay: {result['runs']} runs, model {config.model}" + (f", {' '.join(args.set)}" if args.set else ""))
    print("  by time since the last measurement, median / p90: position error (m), bearing error (deg)")
    for span, e in result["position_error_m"].items():
        b = result["bearing_error_deg"][span]
        print(f"    {span:>7s} s  " + (f"{e['median']:.2f} / {e['p90']:.2f} m  {b['median']:.1f} / {b['p90']:.1f} deg  ({e['n']} steps)"
                                    if e["n"] else "no steps"))
    if result["wrong_in_gap_share"] is not None:
        print(f"  nearer another person in a gap: {100 * result['wrong_in_gap_share']:.1f} % of the steps")
    if refused:
        print(f"  {refused} recorded payloads did not decode and were skipped")
    turn = result["turn_rate_error_rad_s"]
    if turn:
        print(f"  turn rate while tracking: rms error {turn['rms']:.2f} rad/s, mean {turn['mean']:+.2f} ({turn['n']} steps)")
    return 0
