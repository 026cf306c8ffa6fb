"""`follow replay FILE.mcap [--only SERVICES]`: publish a recording on the bus again.

Timing: at the recorded pace (``--speed 1``), ``--speed X`` times faster, or
``--rate-unlimited`` (back to back). Stamps: each message's ``header.stamp`` and
``capture_stamp`` are moved by (publish time now - recorded log time), so that downstream
staleness checks and latency accounting behave as live (``--keep-stamps`` publishes the
bytes exactly as recorded). Malformed recorded payloads are replayed byte for byte.

Without ``--only`` the replay joins the bus of ``--config``/``--connect`` (a running
robot's or simulation's hub) and leaves out the velocity and PTU commands unless
``--with-commands`` is given: restamped to look fresh, they would drive a robot on that bus. With ``--only perception,tracker`` it hosts its own hub on a
free loopback port, launches those services (follow/supervisor.py, one OS process each,
``--config`` passed on), waits until they are alive and subscribed, and publishes only the
keys the launched services do not publish themselves (so perception and tracker run on
recorded frames, odometry, PTU states). A launched service that exits before it is ready
ends the wait at once with its error line (exit 2). Its logs go to ``--log-dir``, else to a
temporary folder removed at the end. The summary counts what the launched services
produced (``poses``: pose messages from the launched perception, ``detections``: those
with the target detected, ``states``: tracker states, ``pose_latency_ms``: capture stamp
to the pose's arrival here, i.e. perception's processing plus two bus hops).
"""
from __future__ import annotations

import argparse
import asyncio
import importlib.util
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from follow.commands.common import CliError, emit_json, progress
from follow.config_schema import ROBOT_SERVICES, add_bus_arguments, stop_event, tool_bus_config
from shared import recording
from shared.config import ConfigError
from shared.keys import TOPICS

#: Topics (shared.keys.TOPICS names) each service publishes, besides its diag/<service>.
PUBLISHES = {
    "capture": ("frame",),
    "perception": ("pose",),
    "tracker": ("state",),
    "controller": ("cmd_vel", "ptu_cmd"),
    "hardware": ("odom", "status", "ptu_state"),
}
#: Topics each service subscribes to (its service.py), used to wait until a launched service
#: is listening (any one of them matched) before the first message goes out.
CONSUMES = {
    "capture": ("ptu_state", "truth"),
    "perception": ("frame",),
    "tracker": ("pose", "odom"),
    "controller": ("state", "pose"),
    "hardware": ("cmd_vel", "ptu_cmd"),
}
REPLAYABLE_SERVICES = tuple(s for s in ROBOT_SERVICES if s in PUBLISHES)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.mcap")
    parser.add_argument("--only", metavar="SERVICES", help="launch these services (comma-separated) against the recording")
    parser.add_argument("--speed", type=float, default=1.0, help="times real time (default 1)")
    parser.add_argument("--rate-unlimited", action="store_true", help="publish back to back")
    parser.add_argument("--with-commands", action="store_true",
                        help="without --only: replay controller/cmd_vel and controller/ptu too (they would drive a live robot)")
    parser.add_argument("--keep-stamps", action="store_true", help="publish the recorded bytes, stamps unchanged")
    parser.add_argument("--keys", nargs="+", metavar="TOPIC", help="replay only these topics (e.g. camera/frame hardware/odom)")
    parser.add_argument("--drain", type=float, default=1.0,
                        help="with --only: seconds to keep the services running after the last message (default 1)")
    parser.add_argument("--ready-timeout", type=float, default=30.0, help="with --only: how long to wait for the services to start (s)")
    parser.add_argument("--wait", type=float, default=5.0,
                        help="without --only: wait up to S s for a subscriber of a replayed key before starting (default 5)")
    parser.add_argument("--log-dir", help="with --only: keep the service logs there (default: a temporary folder, removed)")
    parser.add_argument("--json", action="store_true")
    add_bus_arguments(parser)


def parse_only(text: str | None) -> list[str]:
    if text is None:
        return []
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in PUBLISHES]
    if unknown or not names:
        raise CliError(f"--only: unknown service(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(REPLAYABLE_SERVICES)}")
    return names


def topic_of(key: str) -> str:
    """``follow/<robot>/camera/frame`` -> ``camera/frame``."""
    parts = key.split("/", 2)
    return parts[2] if len(parts) == 3 and parts[0] == "follow" else key


#: Topics that move the robot: a replay onto a live bus never publishes them unless asked.
COMMAND_TOPICS = (TOPICS["cmd_vel"], TOPICS["ptu_cmd"])


def skipped_topics(only: list[str], with_commands: bool = False) -> set[str]:
    """Topics not replayed: those the launched services publish themselves and, when joining
    a live bus (no ``--only``) without ``--with-commands``, the velocity and PTU commands
    (restamped to look fresh, they would drive a robot listening on that bus)."""
    out = {TOPICS[name] for s in only for name in PUBLISHES[s]}
    out |= {f"diag/{s}" for s in only}
    if not only and not with_commands:
        out |= set(COMMAND_TOPICS)
    return out


class _Outputs:
    """Replay's raw Zenoh publishers, one per key, reliable and blocking (a replay must not
    drop what it was asked to publish)."""

    def __init__(self, session) -> None:
        import zenoh

        self._session = session
        self._cc = zenoh.CongestionControl.BLOCK
        self._pubs: dict[str, object] = {}

    def get(self, key: str):
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._session.declare_publisher(key, congestion_control=self._cc)
            self._pubs[key] = pub
        return pub

    def put(self, key: str, payload: bytes) -> None:
        self.get(key).put(payload)

    def close(self) -> None:
        for pub in self._pubs.values():
            try:
                pub.undeclare()
            except Exception:
                pass
        self._pubs.clear()


async def _wait_ready(bus, outputs: _Outputs, only: list[str], robot: str, replay_topics: set[str],
                      supervisor, timeout_s: float) -> None:
    """Until every launched service holds its liveliness token and, for each service that
    consumes a replayed topic, at least one of those topics has a matching subscriber."""
    from follow.commands.monitor import watch_alive

    alive: set[str] = set()
    sub = watch_alive(bus, f"follow/{robot}/alive/*", lambda s, up: alive.add(s) if up else alive.discard(s))
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            dead = [s for s in only if not supervisor.alive(s) and supervisor.services[s].exits]
            if dead:  # started once (restart=False): waiting longer cannot help
                name = dead[0]
                raise CliError(f"{name} exited with {supervisor.services[name].exits[-1]} before it was ready: "
                               f"{supervisor.last_error(name)}")
            missing = [s for s in only if s not in alive]
            waiting = []
            for s in only:
                inputs = [f"follow/{robot}/{TOPICS[t]}" for t in CONSUMES[s] if TOPICS[t] in replay_topics]
                if inputs and not any(outputs.get(k).matching_status.matching for k in inputs):
                    waiting.append(s)
            if not missing and not waiting:
                return
            if time.monotonic() > deadline:
                raise CliError(f"services not ready after {timeout_s:.0f} s: not alive: {', '.join(missing) or 'none'}; "
                               f"not subscribed: {', '.join(waiting) or 'none'}")
            await asyncio.sleep(0.1)
    finally:
        sub.undeclare()


async def _wait_any_subscriber(outputs: _Outputs, keys: list[str], timeout_s: float) -> bool:
    """Joining a live bus: until some replayed key has a subscriber (routes take a moment to
    propagate after the session opens), at most ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if any(outputs.get(k).matching_status.matching for k in keys):
            await asyncio.sleep(0.2)
            return True
        await asyncio.sleep(0.05)
    print(f"follow replay: no subscriber for any replayed key after {timeout_s:.1f} s; replaying anyway", file=sys.stderr)
    return False


async def replay_file(path: Path, outputs: _Outputs, robot: str, speed: float, keep_stamps: bool,
                      skip: set[str], keys: set[str] | None, stop: asyncio.Event, total: int = 0) -> Counter:
    """Publish the recording; returns the count per topic replayed."""
    replayed: Counter[str] = Counter()
    start_ns = None
    start = time.monotonic()
    bar = progress(total=total or None, desc="replay", unit="msg")
    try:
        for sample in recording.read(path):
            if stop.is_set():
                break
            topic = topic_of(sample.key)
            if topic in skip or (keys is not None and topic not in keys):
                continue
            if start_ns is None:
                start_ns = sample.log_time_ns
            due = start + recording.schedule_s(sample.log_time_ns, start_ns, speed)
            delay = due - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                await asyncio.sleep(0)  # let zenoh's callbacks into the loop between messages
            payload = sample.payload
            if not keep_stamps:
                payload = recording.restamp(payload, time.time() - sample.log_time_ns / 1e9) or payload
            outputs.put(recording.retarget(sample.key, robot), payload)
            replayed[topic] += 1
            bar.update(1)
    finally:
        bar.close()
    return replayed


async def _main(args: argparse.Namespace, only: list[str], speed: float) -> dict:
    from follow.supervisor import ServiceSpec, hosted_services
    from shared.bus import Bus
    from shared.messages import MessageError, decode_any

    meta = recording.info(args.file)
    cfg = tool_bus_config(args)
    robot = args.robot or (cfg.robot if cfg.robot != "robot" or not meta.robot else meta.robot)
    cfg.robot = robot
    supervisor = None
    temporary = None
    if only:
        threads = {}
        if args.config:  # validated before any session opens: a bad key is one line, nothing started
            from follow import config_schema

            threads = config_schema.load(args.config).run.threads
        specs = []
        for name in only:
            argv = (["--threads", str(threads[name])] if name in threads else []) + (
                ["--config", str(Path(args.config).resolve())] if args.config else [])
            specs.append(ServiceSpec(name, argv))
        if args.log_dir:
            log_dir = Path(args.log_dir)
        else:  # the logs only matter while it runs: a failing service's line is printed, then it goes
            temporary = tempfile.TemporaryDirectory(prefix="follow-replay-")
            log_dir = Path(temporary.name)
        bus, supervisor = hosted_services(robot, cfg.cpus, specs, log_dir, restart=False)
    else:
        bus = Bus.open(cfg)
    outputs = _Outputs(bus.session)
    skip = skipped_topics(only, args.with_commands)
    keys = set(args.keys) if args.keys else None
    replay_topics = {topic_of(k) for k in meta.counts} - skip
    if keys is not None:
        replay_topics &= keys
    produced: Counter[str] = Counter()
    rejected = 0
    detected = 0
    pose_latency: list[float] = []
    produced_topics = {TOPICS[t] for s in only for t in PUBLISHES[s]}

    def on_output(key: str, payload: bytes) -> None:
        nonlocal rejected, detected
        topic = topic_of(key)
        if topic not in produced_topics:
            return
        try:
            msg = decode_any(payload)
        except MessageError:
            rejected += 1
            return
        produced[topic] += 1
        if topic == TOPICS["pose"]:
            pose_latency.append(time.time() - msg.header.capture_stamp)
            detected += int(msg.detected)

    stop = stop_event()
    started = time.monotonic()
    replayed: Counter = Counter()
    pids: dict[str, int] = {}
    try:
        if supervisor is not None:
            for topic in produced_topics:
                bus.subscribe_raw(f"{bus.keys.root}/{topic}", on_output)
            await supervisor.start()
            pids = supervisor.pids()
            await _wait_ready(bus, outputs, only, robot, replay_topics, supervisor, args.ready_timeout)
            await asyncio.sleep(0.3)  # the last subscriptions' routes reach every peer
        else:
            await _wait_any_subscriber(outputs, [f"follow/{robot}/{t}" for t in sorted(replay_topics)], args.wait)
        started = time.monotonic()
        total = sum(n for k, n in meta.counts.items() if topic_of(k) in replay_topics)
        replayed = await replay_file(Path(args.file), outputs, robot, speed, args.keep_stamps, skip, keys, stop, total)
        if supervisor is not None:
            # The services' last results (perception on the last frame) arrive within the
            # drain; the tracker and controller publish at a fixed rate, so there is no quiet.
            try:
                await asyncio.wait_for(stop.wait(), args.drain)
            except asyncio.TimeoutError:
                pass
        else:
            await asyncio.sleep(0.2)  # let the last puts leave the process
    finally:
        outputs.close()
        if supervisor is not None:
            await supervisor.stop()
        bus.close()
        if temporary is not None:
            temporary.cleanup()
    lat = np.asarray(pose_latency) * 1e3
    result = {
        "file": str(args.file),
        "robot": robot,
        "speed": None if speed == float("inf") else speed,
        "rate_unlimited": speed == float("inf"),
        "only": only,
        "messages": int(sum(replayed.values())),
        "frames": int(replayed.get(TOPICS["frame"], 0)),
        "poses": int(produced.get(TOPICS["pose"], 0)),
        "detections": detected,
        "states": int(produced.get(TOPICS["state"], 0)),
        "replayed": dict(sorted(replayed.items())),
        "produced": dict(sorted(produced.items())),
        "skipped_topics": sorted(skip),
        "rejected_messages": rejected,
        "recorded_duration_s": meta.duration_s,
        "duration_s": time.monotonic() - started,
        "pose_latency_ms": None if lat.size == 0 else {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)), "max": float(lat.max())},
        "processes": pids,
    }
    if supervisor is not None:
        result["exits"] = {n: r.exits for n, r in supervisor.services.items()}
        result["log_dir"] = str(supervisor.log_dir) if temporary is None else None  # a temporary one is gone
    return result


def counts_sentence(counts: dict[str, int]) -> str:
    """``{"perception/pose": 20, "tracker/state": 80}`` -> "20 perception/pose and 80 tracker/state"."""
    items = [f"{n} {topic}" for topic, n in counts.items()]
    if not items:
        return "nothing"
    return items[0] if len(items) == 1 else f"{', '.join(items[:-1])} and {items[-1]}"


def run(args: argparse.Namespace) -> int:
    only = parse_only(args.only)
    if args.rate_unlimited:
        speed = float("inf")
    else:
        if not (args.speed > 0 and np.isfinite(args.speed)):
            raise CliError("--speed must be a positive number")
        speed = args.speed
    if args.drain < 0 or args.ready_timeout <= 0 or args.wait < 0:
        raise CliError("--drain and --wait must be >= 0 and --ready-timeout > 0")
    if not Path(args.file).is_file():
        raise CliError(f"recording not found: {args.file}")
    beside = Path(args.file).with_suffix(".toml")
    if only and not args.config and beside.is_file():
        # `follow sim --record X.mcap` writes X.toml: the services' config of that run
        print(f"follow replay: using the recording's config {beside}", file=sys.stderr)
        args.config = str(beside)
    missing = [s for s in only if importlib.util.find_spec(f"services.{s}.__main__") is None]
    if missing:
        raise CliError(f"--only: service(s) {', '.join(missing)} not installed (no services/<name>/__main__.py)")
    try:
        result = asyncio.run(_main(args, only, speed))
    except (ConfigError, recording.RecordingError) as error:
        raise CliError(str(error)) from None
    if args.json:
        emit_json(result)
    else:
        print(f"replayed {result['messages']} messages ({result['frames']} frames) in {result['duration_s']:.1f} s"
              + (f"; {', '.join(only)} produced {counts_sentence(result['produced'])}" if only else ""))
        failed = {n: codes for n, codes in result.get("exits", {}).items() if any(codes)}
        if failed:
            print("follow replay: " + "; ".join(f"{n} exited with {', '.join(map(str, codes))}" for n, codes in failed.items())
                  + (f" (logs: {result['log_dir']})" if result["log_dir"] else " (--log-dir keeps the logs)"), file=sys.stderr)
    return 0
