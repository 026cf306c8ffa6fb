"""`follow sim`: the closed loop against the simulated world (see follow/simulation.py)."""
from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
from pathlib import Path

from follow.commands.common import CliError, emit_json, is_loopback, json_safe, parse_cpus, stop_process
from services.sim.scenarios import SCENARIOS
from shared.child_python import child_env, module_command
from shared.world import WORLDS, world_preset

CONTROLLERS = ("p2p", "direction", "hybrid", "fov", "hold")
MATCHERS = ("sift", "orb", "klt", "ferns")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default="straight", choices=SCENARIOS)
    parser.add_argument("--speed", type=float, default=1.0, metavar="M_S", help="walking speed (default 1.0 m/s)")
    parser.add_argument("--duration", type=float, default=30.0, metavar="S", help="scenario length (default 30 s)")
    parser.add_argument("--controller", default="hold", choices=CONTROLLERS,
                        help="control law (default hold; p2p, direction, hybrid: the thesis's, section 3.6)")
    parser.add_argument("--matcher", default="klt", choices=MATCHERS,
                        help="default klt (SIFT detection, LK tracking between; sift: SIFT on every frame)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--inject", action="append", default=[], metavar="FAULT",
                        help="kill:SERVICE@T, stall:SERVICE@T, garbage@T, serial-noise@T, unplug:pioneer@T (repeatable; "
                             "T seconds after the walk starts; see docs/reliability.md)")
    parser.add_argument("--record", type=Path, metavar="FILE.mcap", help="record the bus to MCAP")
    parser.add_argument("--plot", type=Path, metavar="FILE.png", help="paths and errors over time")
    parser.add_argument("--run-dir", type=Path, help="keep the run's files and service logs here")
    parser.add_argument("--fps", type=float, default=20.0, help="camera frame rate (default 20)")
    parser.add_argument("--pioneer-watchdog", type=float, default=2.0, metavar="S",
                        help="the emulated P3-AT's firmware watchdog (default 2 s, as shipped)")
    parser.add_argument("--bus-cpus", default="auto", metavar="CPUS",
                        help="the CPUs of every process's bus threads (asyncio loop and Zenoh's), as [bus] cpus: "
                             "auto (default: the first CPU, when there are two or more), none, or a list such as 0; "
                             "compute threads keep every CPU (docs/bus.md)")
    parser.add_argument("--listen", metavar="ENDPOINT",
                        help="the bus hub's Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (default: a free loopback port; "
                             "either way it is printed on stderr)")
    parser.add_argument("--view", action="store_true", help="start `follow view` beside the sim (prints its address)")
    parser.add_argument("--view-port", type=int, default=0, metavar="N",
                        help="the view's HTTP port with --view (default: a free one)")
    parser.add_argument("--view-image", choices=("detected", "latest"), default="detected",
                        help="the view's --image (default detected)")
    parser.add_argument("--world", default="realistic", choices=WORLDS,
                        help="realistic (default: other people, light, cloth, sensor errors) or ideal (the best case, for regressions)")
    parser.add_argument("--summary", type=Path, metavar="FILE.json", help="also write the JSON summary to this file")
    parser.add_argument("--json", action="store_true", help="print the JSON summary instead of sentences")


def run(args: argparse.Namespace) -> int:
    from follow.simulation import Fault, SimError, SimOptions, simulate

    if not 0.0 < args.speed <= 2.5:
        raise CliError("--speed must be in (0, 2.5] m/s")
    if not 1.0 <= args.duration <= 7200:
        raise CliError("--duration must be between 1 and 7200 s")
    if not 1.0 <= args.fps <= 60:
        raise CliError("--fps must be between 1 and 60")
    try:
        faults = [Fault.parse(text) for text in args.inject]
    except ValueError as error:
        raise CliError(str(error)) from None
    if not 0.1 <= args.pioneer_watchdog <= 10.0:
        raise CliError("--pioneer-watchdog must be between 0.1 and 10 s")
    bus_cpus = parse_cpus(args.bus_cpus, "--bus-cpus")
    if args.plot is not None and not args.plot.parent.exists():
        raise CliError(f"--plot: folder {args.plot.parent} does not exist")
    if args.summary is not None and not args.summary.parent.exists():
        raise CliError(f"--summary: folder {args.summary.parent} does not exist")
    if args.record is not None and not args.record.parent.exists():
        raise CliError(f"--record: folder {args.record.parent} does not exist")
    listen = parse_listen(args.listen) if args.listen else None
    if args.view and listen is None:
        from follow.supervisor import free_port

        listen = f"tcp/127.0.0.1:{free_port()}"
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr, format="%(name)s: %(message)s")
    opts = SimOptions(scenario=args.scenario, speed_m_s=args.speed, duration_s=args.duration, controller=args.controller,
                      matcher=args.matcher, seed=args.seed, faults=faults, record=args.record, plot=args.plot,
                      run_dir=args.run_dir, fps=args.fps, pioneer_watchdog_s=args.pioneer_watchdog,
                      bus_cpus=bus_cpus, world=world_preset(args.world), listen=listen)
    viewer = start_view(listen, args.view_port, args.view_image) if args.view else None
    try:
        summary = asyncio.run(simulate(opts))
    except SimError as error:
        raise CliError(str(error)) from None
    finally:
        if viewer is not None:
            stop_process(viewer)
    if args.summary is not None:
        args.summary.write_text(json.dumps(json_safe(summary), allow_nan=False) + "\n")
    if args.json:
        emit_json(summary)
    else:
        print(human_summary(summary))
    if args.plot:
        print(f"plot: {args.plot}", file=sys.stderr)
    return 1 if summary.get("aborted") else 0


def parse_listen(text: str) -> str:
    """``tcp/HOST:PORT`` with a port that is free now (a clash is a one-line error, not a
    Zenoh traceback); a host other than loopback exposes the bus unencrypted, so it is
    refused: remote access goes through TLS (docs/operations.md)."""
    import socket

    proto, _, rest = text.partition("/")
    host, _, port = rest.rpartition(":")
    if proto != "tcp" or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise CliError(f"--listen {text!r}: expected tcp/HOST:PORT, e.g. tcp/127.0.0.1:7447")
    if not is_loopback(host):
        raise CliError(f"--listen {text!r}: the sim's bus stays on loopback; reach it remotely over TLS "
                       "(docs/operations.md, remote monitoring)")
    with socket.socket(socket.AF_INET6 if ":" in host.strip("[]") else socket.AF_INET) as probe:
        try:
            probe.bind((host.strip("[]"), int(port)))
        except OSError as error:
            raise CliError(f"--listen {text}: cannot listen there ({error.strerror})") from None
    return text


def start_view(listen: str, port: int, image: str = "detected"):
    """`follow view` as its own OS process on the sim's bus (it must not share the sim's
    CPU time slice, and its cost is then measurable on its own)."""
    import subprocess

    command = module_command("follow", "view", "--connect", listen, "--robot", "sim", "--port", str(port), "--image", image)
    return subprocess.Popen(command, stdin=subprocess.DEVNULL, env=child_env())


def _num(value, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{format(value, spec)}{unit}"


def human_summary(s: dict) -> str:
    """A few sentences a person reads after a run: followed or not, the errors, occlusions,
    speed and latency (the JSON has everything)."""
    world = (s.get("world") or {}).get("name")
    lines = [f"{'LOST the person' if s['lost'] else 'Followed the person'}: {s['scenario']} at {s['speed_m_s']:g} m/s "
             f"for {s['duration_s']:.1f} s ({s['controller']} controller, {s['matcher']} matcher"
             + (f", {world} world)." if world else ").")]
    tracker = ("the tracker never said lost" if not s.get("tracker_lost_s")
               else f"the tracker said lost for {s['tracker_lost_s']:.1f} s")
    lines.append(f"Longest time without a detection {_num(s['longest_loss_s'], '.1f', ' s')}; {tracker}; "
                 f"{s['frames_with_detection']} of {s['frames']} frames detected.")
    lines.append(f"Following error {_num(s.get('following_error_rms_m'), '.2f', ' m')} rms (the distance kept against the "
                 f"one wanted); estimation error {_num(s.get('range_error_rms_m'), '.3f', ' m')} in range, "
                 f"{_num(s.get('bearing_error_rms_deg'), '.1f', ' deg')} in bearing, "
                 f"{_num(s.get('orientation_error_rms_deg'), '.1f', ' deg')} in orientation (rms).")
    occlusions = s.get("occlusions") or []
    if occlusions:
        parts = [f"{o['duration_s']:.1f} s at {o['start_s']:.1f} s, "
                 + ("never re-acquired" if o["reacquired_after_s"] is None else f"re-acquired after {o['reacquired_after_s']:.1f} s")
                 for o in occlusions]
        lines.append(f"Occlusions: {len(occlusions)} ({'; '.join(parts)}).")
    else:
        lines.append("Occlusions: none.")
    if s.get("wrong_target_s") or s.get("min_distance_m") is not None:
        lines.append(f"On another person: {_num(s.get('wrong_target_s'), '.1f', ' s')}; nearest person to the camera "
                     f"{_num(s.get('min_distance_m'), '.2f', ' m')}.")
    for search in s.get("searches") or []:
        found = "gave up or not found" if search["found_after_s"] is None else f"found after {search['found_after_s']:.1f} s"
        lines.append(f"Searched from {search['lost_at_s']:.1f} s: {found}.")
    lat = s.get("latency_ms") or {}
    lines.append(f"Perception {_num(s.get('perception_fps'), '.1f', ' fps')}; capture to command "
                 f"{_num(lat.get('p50'), '.0f')} ms median, {_num(lat.get('p95'), '.0f')} ms p95.")
    for fault in s.get("faults", []):
        lines.append(f"Fault {fault['fault']}: stopped after {_num(fault['stop_latency_s'], '.2f', ' s')}, "
                     f"{'recovered' if fault['recovered'] else 'did not recover'}.")
    if s.get("aborted"):
        lines.append(f"ABORTED: {s['aborted']}")
    return "\n".join(lines)
