"""`follow monitor`: live rates, latencies, tracker state, commands, battery and service
liveliness of one robot, from its bus.

Subscribes to ``follow/<robot>/**`` (``--no-frames``: all but the camera frames, for a
remote monitor on a slow link) and to the liveliness tokens ``follow/<robot>/alive/*``.
Every ``--interval`` seconds (1 s) it prints a compact table (stdout; redrawn in place on a
terminal), or with ``--json`` one JSON object per refresh on its own line; ``--duration S``
stops after S seconds and ends with a summary object (``"final": true``).

Also shown: perception's last result (``target``: detected or not, in how many of the
interval's frames, inliers, certainty), the robot's odometry pose, the sonar's nearest echo ahead and behind, and every non-zero ``*_refused`` counter of a
service's heartbeat with its reason (capture's ``frames_refused``: "size 1280x720, expected
640x480"). When nothing at all arrives for the robot, each refresh and the summary carry
``nothing_seen``: one line naming ``follow/<robot>/**``, the endpoint and the robot names
that were seen there (follow/bus_presence.py).

Per key: rate (messages/s over the last interval) and latency ``now - header.capture_stamp``
(p50 and max over the interval, milliseconds: capture to this monitor, so it includes the
clock offset between machines when the monitor runs on another one). A payload that is not
a valid message is counted in ``rejected`` and never shown as data.
"""
from __future__ import annotations

import argparse
import asyncio
import sys
import time
from collections import defaultdict
from typing import Callable, Optional

import numpy as np

from follow.bus_presence import BusPresence
from follow.commands.common import CliError, emit_json
from follow.config_schema import add_bus_arguments, stop_event, tool_bus_config
from shared.config import ConfigError
from shared.keys import TOPICS
from shared.messages import (
    FollowerState,
    MessageError,
    Odometry,
    PlatformStatus,
    PoseMeasurement,
    PtuCommand,
    PtuState,
    ServiceStatus,
    Sonar,
    TrackerState,
    VelocityCommand,
    decode_any,
)

#: A heartbeat older than this marks the service ``stale`` even while its token lives.
HEARTBEAT_STALE_S = 3.0


class MonitorState:
    """The monitor's core: fed samples and liveliness changes, produces snapshots (no I/O)."""

    def __init__(self, root: str) -> None:
        self.root = root.rstrip("/") + "/"
        self.window_counts: dict[str, int] = defaultdict(int)
        self.window_latency: dict[str, list[float]] = defaultdict(list)
        self.total_counts: dict[str, int] = defaultdict(int)
        self.latest: dict[str, tuple[float, object]] = {}  # topic -> (received at, message)
        self.diag: dict[str, tuple[float, ServiceStatus]] = {}
        self.alive: dict[str, bool] = {}
        self.window_poses = 0  # perception results in this window, and those with the target
        self.window_detections = 0
        self.rejected = 0
        self.rejected_by_topic: dict[str, int] = defaultdict(int)
        self.window_start = time.time()
        self.started = self.window_start
        self.refreshes = 0

    def topic(self, key: str) -> str:
        return key[len(self.root):] if key.startswith(self.root) else key

    def on_sample(self, key: str, payload: bytes, now: Optional[float] = None) -> None:
        now = time.time() if now is None else now
        topic = self.topic(key)
        try:
            msg = decode_any(payload)
        except MessageError:
            self.rejected += 1
            self.rejected_by_topic[topic] += 1
            return
        self.window_counts[topic] += 1
        self.total_counts[topic] += 1
        if isinstance(msg, PoseMeasurement):
            self.window_poses += 1
            self.window_detections += int(msg.detected)
        self.window_latency[topic].append(now - msg.header.capture_stamp)
        if isinstance(msg, ServiceStatus):
            self.diag[msg.service or topic.rsplit("/", 1)[-1]] = (now, msg)
        elif not hasattr(msg, "data"):  # keep small messages (not frames) for the state columns
            self.latest[topic] = (now, msg)

    def on_alive(self, service: str, alive: bool) -> None:
        self.alive[service] = alive

    def seen_anything(self) -> bool:
        """Whether anything of this robot showed up: a message (valid or not) or a service."""
        return bool(self.total_counts or self.rejected or self.alive or self.diag)

    def _latest(self, cls, now: float) -> tuple[Optional[float], Optional[object]]:
        for at, msg in self.latest.values():
            if isinstance(msg, cls):
                return now - at, msg
        return None, None

    def snapshot(self, now: Optional[float] = None) -> dict:
        """The state over the window since the last snapshot (then the window restarts)."""
        now = time.time() if now is None else now
        span = max(1e-6, now - self.window_start)
        rates = {t: self.window_counts.get(t, 0) / span for t in sorted(self.total_counts)}
        latency = {}
        for topic, values in sorted(self.window_latency.items()):
            if values:
                ms = np.asarray(values) * 1e3
                latency[topic] = {"p50": float(np.percentile(ms, 50)), "max": float(ms.max()), "n": int(ms.size)}
        out: dict = {"t": now, "interval_s": span, "rates_hz": rates, "latency_ms": latency}
        age, pose = self._latest(PoseMeasurement, now)
        out["target"] = None if pose is None else {
            "detected": pose.detected, "inliers": pose.inliers, "matches": pose.matches, "certainty": pose.certainty,
            "tz_m": pose.tz, "poses": self.window_poses, "detections": self.window_detections, "age_s": age}
        age, state = self._latest(TrackerState, now)
        out["tracker"] = None if state is None else {
            "status": state.status, "tx_m": state.tx, "tz_m": state.tz, "phi_rad": state.phi,
            "bearing_rad": state.bearing_rad, "since_measurement_s": state.since_measurement_s, "age_s": age}
        age, follower = self._latest(FollowerState, now)
        out["follower"] = None if follower is None else {
            "state": follower.state, "for_s": max(now - follower.since, 0.0), "bearing_rad": follower.bearing_rad,
            "age_s": age}
        age, cmd = self._latest(VelocityCommand, now)
        out["cmd_vel"] = None if cmd is None else {
            "v_m_s": cmd.v_m_s, "omega_rad_s": cmd.omega_rad_s, "law": cmd.law, "reason": cmd.reason, "age_s": age}
        age, ptu = self._latest(PtuCommand, now)
        out["ptu_cmd"] = None if ptu is None else {"pan_rad": ptu.pan_rad, "tilt_rad": ptu.tilt_rad, "age_s": age}
        age, ptu_state = self._latest(PtuState, now)
        out["ptu_state"] = None if ptu_state is None else {
            "connected": ptu_state.connected, "pan_rad": ptu_state.pan_rad, "tilt_rad": ptu_state.tilt_rad, "age_s": age}
        age, odom = self._latest(Odometry, now)
        out["odom"] = None if odom is None else {
            "x_m": odom.x_m, "y_m": odom.y_m, "theta_rad": odom.theta_rad, "v_m_s": odom.v_m_s,
            "omega_rad_s": odom.omega_rad_s, "age_s": age}
        age, status = self._latest(PlatformStatus, now)
        out["battery_v"] = None if status is None else status.battery_v
        out["platform"] = None if status is None else {
            "connected": status.connected, "motors_enabled": status.motors_enabled, "estop": status.estop,
            "stall": status.stall_left or status.stall_right, "watchdog_stopped": status.watchdog_stopped, "age_s": age}
        age, ring = self._latest(Sonar, now)
        out["sonar"] = None if ring is None else sonar_summary(ring, age)
        services = {}
        for name in sorted(set(self.alive) | set(self.diag)):
            entry: dict = {"alive": self.alive.get(name, False)}
            if name in self.diag:
                at, beat = self.diag[name]
                entry.update(heartbeat_age_s=now - at, pid=beat.pid, uptime_s=beat.uptime_s, rejected=beat.rejected,
                             counters=dict(beat.counters), notes=dict(beat.notes), refused=refusals(beat))
                entry["stale"] = now - at > HEARTBEAT_STALE_S
            services[name] = entry
        out["services"] = services
        out["rejected"] = self.rejected
        self.window_counts.clear()
        self.window_latency.clear()
        self.window_poses = self.window_detections = 0
        self.window_start = now
        self.refreshes += 1
        return out

    def summary(self, now: Optional[float] = None) -> dict:
        """Totals since the start (the final JSON line)."""
        now = time.time() if now is None else now
        span = max(1e-6, now - self.started)
        return {
            "final": True,
            "duration_s": span,
            "refreshes": self.refreshes,
            "messages": dict(sorted(self.total_counts.items())),
            "mean_rates_hz": {t: n / span for t, n in sorted(self.total_counts.items())},
            "services": {name: self.alive.get(name, False) for name in sorted(set(self.alive) | set(self.diag))},
            "rejected": self.rejected,
            "rejected_by_key": dict(self.rejected_by_topic),
        }


def sonar_summary(ring: Sonar, age_s: float) -> dict:
    """The nearest echo ahead (transducers with x > 0 on the base) and behind, the oldest reading."""
    def nearest(indices: list[int]) -> Optional[dict]:
        if not indices:
            return None
        i = min(indices, key=lambda k: ring.ranges_m[k])
        return {"range_m": ring.ranges_m[i], "transducer": i, "echo": ring.ranges_m[i] < ring.max_range_m}

    front = [i for i, x in enumerate(ring.x_m) if x > 0]
    rear = [i for i, x in enumerate(ring.x_m) if x <= 0]
    return {"front": nearest(front), "rear": nearest(rear), "ranges_m": list(ring.ranges_m),
            "max_range_m": ring.max_range_m, "oldest_reading_s": max(ring.ages_s, default=0.0), "age_s": age_s}


def refusals(beat: ServiceStatus) -> dict[str, dict]:
    """The refusal counters of a heartbeat (``*_refused``, e.g. capture's ``frames_refused``)
    that are not zero: name -> {count, reason} (reason: the service's note, or null)."""
    return {name: {"count": int(n), "reason": beat.notes.get(name)}
            for name, n in sorted(beat.counters.items()) if name.endswith("_refused") and n > 0}


def render_table(snap: dict, robot: str) -> str:
    """The compact terminal view of one snapshot."""
    lines = [f"follow monitor: robot {robot}   {time.strftime('%H:%M:%S', time.localtime(snap['t']))}"]
    lines.append(f"{'key':<24}{'rate Hz':>9}{'lat p50 ms':>12}{'lat max ms':>12}")
    for topic, rate in snap["rates_hz"].items():
        if topic.startswith("diag/"):
            continue
        lat = snap["latency_ms"].get(topic)
        p50 = f"{lat['p50']:.1f}" if lat else "-"
        mx = f"{lat['max']:.1f}" if lat else "-"
        lines.append(f"{topic:<24}{rate:>9.1f}{p50:>12}{mx:>12}")
    tg = snap.get("target")
    lines.append("target   " + ("-" if tg is None else
                 f"{'DETECTED' if tg['detected'] else 'not seen'}  in {tg['detections']} of {tg['poses']} frames  "
                 f"inliers {tg['inliers']}/{tg['matches']}  certainty {tg['certainty']:.2f}"
                 + (f"  tz {tg['tz_m']:.2f} m" if tg["detected"] else "")))
    tr = snap["tracker"]
    lines.append("tracker  " + ("-" if tr is None else
                 f"{tr['status']:<10} tx {tr['tx_m']:+.2f} m  tz {tr['tz_m']:.2f} m  phi {np.degrees(tr['phi_rad']):+.0f} deg"))
    fs = snap.get("follower")
    lines.append("follower " + ("-" if fs is None else f"{fs['state']:<10} for {fs['for_s']:.1f} s" + (
        f"  searching at {np.degrees(fs['bearing_rad']):+.0f} deg" if fs["state"] != "following" else "")))
    cmd = snap["cmd_vel"]
    lines.append("cmd_vel  " + ("-" if cmd is None else
                 f"v {cmd['v_m_s']:+.2f} m/s  omega {np.degrees(cmd['omega_rad_s']):+.0f} deg/s  {cmd['law']} {cmd['reason']}"))
    ptu = snap["ptu_cmd"]
    lines.append("ptu      " + ("-" if ptu is None else f"pan {np.degrees(ptu['pan_rad']):+.0f} deg  tilt {np.degrees(ptu['tilt_rad']):+.0f} deg"))
    odom = snap.get("odom")
    lines.append("odom     " + ("-" if odom is None else
                 f"x {odom['x_m']:+.2f} m  y {odom['y_m']:+.2f} m  theta {np.degrees(odom['theta_rad']):+.0f} deg  "
                 f"v {odom['v_m_s']:+.2f} m/s"))
    pl = snap["platform"]
    lines.append("platform " + ("-" if pl is None else
                 f"battery {snap['battery_v']:.1f} V  {'connected' if pl['connected'] else 'DISCONNECTED'}"
                 f"{'  ESTOP' if pl['estop'] else ''}{'  STALL' if pl['stall'] else ''}{'  watchdog-stop' if pl['watchdog_stopped'] else ''}"))
    sonar = snap.get("sonar")

    def echo(side: Optional[dict]) -> str:
        if side is None:
            return "-"
        return f"{side['range_m']:.2f} m (#{side['transducer']})" if side["echo"] else f"nothing within {sonar['max_range_m']:.1f} m"

    lines.append("sonar    " + ("-" if sonar is None else
                 f"front {echo(sonar['front'])}  rear {echo(sonar['rear'])}  oldest reading {sonar['oldest_reading_s']:.1f} s"))
    cells = []
    for name, s in snap["services"].items():
        state = "alive" if s["alive"] and not s.get("stale") else ("stale" if s["alive"] else "DOWN")
        cells.append(f"{name}:{state}")
    lines.append("services " + ("  ".join(cells) or "-") + (f"   rejected {snap['rejected']}" if snap["rejected"] else ""))
    for name, s in snap["services"].items():
        for counter, refused in s.get("refused", {}).items():
            what = counter.removesuffix("_refused").replace("_", " ")
            lines.append(f"REFUSED  {name}: {refused['count']} {what} refused" + (f": {refused['reason']}" if refused["reason"] else ""))
    if snap.get("nothing_seen"):
        lines.append(snap["nothing_seen"])
    return "\n".join(lines)


def monitored_keys(keys, no_frames: bool = False) -> list[str]:
    """Everything under the robot's root, or with ``no_frames`` every known topic but the
    camera frames, and the heartbeats (Zenoh has no "all but" key expression)."""
    if not no_frames:
        return [keys.everything]
    return [keys.topic(name) for name in TOPICS if name != "frame"] + [keys.diag("*")]


def watch_alive(bus, key_expr: str, on_change: Callable[[str, bool], None]):
    """Call ``on_change(service, alive)`` in ``bus``'s loop for every liveliness token under
    ``key_expr`` (present ones first). Returns the subscriber; undeclare it before closing."""
    return bus.watch_alive(key_expr, on_change)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--interval", type=float, default=1.0, help="refresh period in seconds (default 1)")
    parser.add_argument("--duration", type=float, help="stop after S seconds")
    parser.add_argument("--no-frames", action="store_true",
                        help="do not subscribe to camera frames (a remote monitor on a slow link: about 27 MB/s at 30 Hz)")
    parser.add_argument("--json", action="store_true", help="one JSON object per refresh; a summary object last")
    add_bus_arguments(parser)


async def _main(args: argparse.Namespace) -> int:
    from shared.bus import Bus

    cfg = tool_bus_config(args)
    bus = Bus.open(cfg)
    state = MonitorState(bus.keys.root)
    stop = stop_event()
    deadline = None if args.duration is None else time.monotonic() + args.duration
    tty = sys.stdout.isatty() and not args.json
    alive_sub = None
    presence = None
    hint = None
    try:
        presence = BusPresence(bus, cfg)
        for expr in monitored_keys(bus.keys, args.no_frames):
            bus.subscribe_raw(expr, state.on_sample)
        alive_sub = watch_alive(bus, bus.keys.alive("*"), state.on_alive)
        while not stop.is_set():
            wait = args.interval if deadline is None else min(args.interval, deadline - time.monotonic())
            if wait > 0:
                try:
                    await asyncio.wait_for(stop.wait(), wait)
                except asyncio.TimeoutError:
                    pass
            if stop.is_set():
                break
            hint = None if state.seen_anything() else presence.hint()
            snap = state.snapshot()
            snap["nothing_seen"] = hint
            if args.json:
                emit_json(snap)
            else:
                text = render_table(snap, cfg.robot)
                sys.stdout.write(("\x1b[H\x1b[2J" if tty else "") + text + "\n" + ("" if tty else "\n"))
                sys.stdout.flush()
            if deadline is not None and time.monotonic() >= deadline - 1e-3:
                break
        if not state.seen_anything():  # the last word, also when stopped before the first refresh
            hint = presence.hint()
    finally:
        if presence is not None:
            presence.close()
        if alive_sub is not None:
            try:
                alive_sub.undeclare()
            except Exception:
                pass
        bus.close()
    final = state.summary()
    final["nothing_seen"] = hint
    if hint:
        print(f"follow monitor: {hint}", file=sys.stderr)
    if args.json:
        emit_json(final)
    else:
        counts = ", ".join(f"{t} {n}" for t, n in final["messages"].items())
        print(f"monitored {final['duration_s']:.1f} s: " + (counts or "no messages"))
    return 0


def run(args: argparse.Namespace) -> int:
    if not args.interval > 0:
        raise CliError("--interval must be positive")
    if args.duration is not None and not args.duration > 0:
        raise CliError("--duration must be positive")
    try:
        return asyncio.run(_main(args))
    except ConfigError as error:
        raise CliError(str(error)) from None
