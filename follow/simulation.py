"""``follow sim``: the whole closed loop against the simulated world, every service its own
OS process over Zenoh on loopback.

The supervisor (this process) hosts the bus hub on a free loopback port, writes the run's
files (camera calibration, enrolled template, config), starts the world (person, emulated
P3-AT and PTU on pseudo-terminals), the hardware service (the real drivers, talking to the
emulators over those ptys), capture (rendering), perception, tracker and controller. It
waits until the pipeline has locked on to the standing person, tells the world to start
the scenario, records what crosses the bus, injects the requested faults, and at the end
stops everything and computes the summary (follow/sim_metrics.py).
"""
from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from follow import sim_metrics
from follow.supervisor import ServiceSpec, Supervisor, free_port, rss_mb
from shared.bus import Bus, BusConfig
from shared.messages import (
    Frame,
    MAX_SMALL_PAYLOAD_BYTES,
    Odometry,
    PlatformStatus,
    PoseMeasurement,
    PtuCommand,
    PtuState,
    ServiceStatus,
    SimControl,
    SimTruth,
    TrackerState,
    VelocityCommand,
    header,
)

log = logging.getLogger("follow.sim")

SERVICES = ("sim", "hardware", "capture", "perception", "tracker", "controller")
FAULT_KINDS = ("kill", "stall", "garbage", "serial-noise", "unplug")
STARTUP_TIMEOUT_S = 60.0
LOCK_TIMEOUT_S = 30.0


class SimError(RuntimeError):
    """The simulation could not run (a service failed to start, bad option...)."""


@dataclass
class Fault:
    """One ``--inject`` item: ``kill:SERVICE@T`` (SIGKILL), ``stall:SERVICE@T`` (SIGSTOP, then
    SIGCONT after ``duration_s``: alive but silent), ``garbage@T``, ``serial-noise@T``,
    ``unplug:pioneer@T``; every fault but kill lasts ``duration_s`` (2 s)."""

    text: str
    kind: str
    target: str
    at_s: float
    duration_s: float = 2.0

    @classmethod
    def parse(cls, text: str) -> "Fault":
        spec, sep, at = text.partition("@")
        if not sep:
            raise ValueError(f"--inject {text!r}: expected FAULT@SECONDS, e.g. kill:perception@10")
        try:
            at_s = float(at)
        except ValueError:
            raise ValueError(f"--inject {text!r}: {at!r} is not a time in seconds") from None
        if not (math.isfinite(at_s) and at_s >= 0):
            raise ValueError(f"--inject {text!r}: the time must be a non-negative number")
        kind, _, target = spec.partition(":")
        if kind in ("kill", "stall"):
            if target not in SERVICES:
                raise ValueError(f"--inject {text!r}: {kind} needs one of {', '.join(SERVICES)}")
        elif kind == "unplug":
            if target != "pioneer":
                raise ValueError(f"--inject {text!r}: only unplug:pioneer is supported")
        elif kind in ("garbage", "serial-noise"):
            if target:
                raise ValueError(f"--inject {text!r}: {kind} takes no target")
        else:
            raise ValueError(f"--inject {text!r}: unknown fault {kind!r}; known: kill:SERVICE, stall:SERVICE, garbage, serial-noise, unplug:pioneer")
        return cls(text, kind, target, at_s)


@dataclass
class SimOptions:
    scenario: str = "straight"
    speed_m_s: float = 1.0
    duration_s: float = 30.0
    controller: str = "hybrid"
    matcher: str = "sift"
    seed: int = 0
    faults: list[Fault] = field(default_factory=list)
    record: Optional[Path] = None
    plot: Optional[Path] = None
    run_dir: Optional[Path] = None
    desired_range_m: float = 1.5
    fps: float = 20.0
    keep_run_dir: bool = False
    progress: bool = True
    #: the emulated P3-AT's firmware watchdog (2 s as the real one ships; ARCOScf can lower it)
    pioneer_watchdog_s: float = 2.0
    #: the CPUs of the services' bus threads ([bus] cpus: auto, none, "0,1")
    bus_cpus: str = "auto"
    #: the hub's Zenoh endpoint (``--listen``); None: a free loopback port
    listen: Optional[str] = None


class Recorder:
    """Everything the summary needs, gathered from the bus in the supervisor's loop."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.truth: list[tuple] = []
        self.poses: list[tuple] = []
        self.states: list[tuple] = []
        self.commands: list[tuple] = []
        self.frames = 0
        self.frame_times: list[float] = []
        self.status: dict[str, ServiceStatus] = {}
        self.rejected_by_process: dict[tuple[str, int], int] = {}
        k = bus.keys
        bus.subscribe(k.truth, SimTruth, self._on_truth)
        bus.subscribe(k.pose, PoseMeasurement, self._on_pose)
        bus.subscribe(k.state, TrackerState, self._on_state)
        bus.subscribe(k.cmd_vel, VelocityCommand, self._on_cmd)
        bus.subscribe(k.diag("*"), ServiceStatus, self._on_status)
        self.platform: list[tuple[float, bool]] = []  # (stamp, the driver has the link)
        bus.subscribe(k.status, PlatformStatus, lambda m: self.platform.append((m.header.stamp, m.connected)))
        # Frames are only counted, but decoded (on Zenoh's thread: about a copy of the pixels) so
        # that malformed payloads on the frame key are refused and not counted as frames.
        bus.subscribe(k.frame, Frame, self._on_frame)

    def _on_truth(self, m: SimTruth) -> None:
        self.truth.append((m.header.stamp, m.person_x_m, m.person_y_m, m.person_heading_rad, m.robot_x_m, m.robot_y_m,
                           m.robot_theta_rad, m.pan_rad, m.tilt_rad, m.cmd_v_m_s, m.cmd_omega_rad_s, m.t_s))

    def _on_pose(self, m: PoseMeasurement) -> None:
        self.poses.append((m.header.capture_stamp, m.header.stamp, m.detected, m.tx, m.tz, m.yaw, m.inliers))

    def _on_state(self, m: TrackerState) -> None:
        self.states.append((m.header.stamp, m.header.capture_stamp, m.status, m.tx, m.tz, m.phi, m.bearing_rad))

    def _on_cmd(self, m: VelocityCommand) -> None:
        self.commands.append((m.header.stamp, m.header.capture_stamp, m.v_m_s, m.omega_rad_s, m.reason))

    def _on_status(self, m: ServiceStatus) -> None:
        self.status[m.service] = m
        self.rejected_by_process[(m.service, m.pid)] = m.rejected  # cumulative per process: restarts do not lose counts

    def _on_frame(self, m: Frame) -> None:
        self.frames += 1
        self.frame_times.append(time.time())

    def rejected_by_service(self) -> dict[str, int]:
        """Malformed bus payloads dropped, per service (every process it ran as) and by this
        supervisor (``supervisor``)."""
        out: dict[str, int] = {"supervisor": int(self.bus.rejected)}
        for (service, _pid), count in self.rejected_by_process.items():
            out[service] = out.get(service, 0) + int(count)
        return out

    def rejected_total(self) -> int:
        return sum(self.rejected_by_service().values())


def _write_run_files(opts: SimOptions, run_dir: Path) -> Path:
    """Camera file, enrolled template and the TOML config every service reads."""
    import cv2

    from services.capture import render
    from shared.camera import sim_camera

    camera = sim_camera()
    camera.save(run_dir / "camera.json")
    template = render.fronto_parallel_template(opts.desired_range_m)
    cv2.imwrite(str(run_dir / "template.png"), template.image)
    links = {"pioneer": str(run_dir / "pioneer.pty"), "ptu": str(run_dir / "ptu.pty")}
    config = {
        "sim": {"scenario": opts.scenario, "speed_m_s": opts.speed_m_s, "seed": opts.seed,
                "pioneer_link": links["pioneer"], "ptu_link": links["ptu"],
                "start_distance_m": opts.desired_range_m, "pioneer_watchdog_s": opts.pioneer_watchdog_s},
        "hardware": {"pioneer_port": links["pioneer"], "ptu_port": links["ptu"]},
        "capture": {"source": "sim", "fps": opts.fps, "camera_file": str(run_dir / "camera.json"), "seed": opts.seed},
        "perception": {"matcher": opts.matcher, "template": str(run_dir / "template.png"),
                       "template_width_m": template.size_m[0], "camera": str(run_dir / "camera.json")},
        "tracker": {},
        "controller": {"law": opts.controller, "desired_range_m": opts.desired_range_m},
    }
    path = run_dir / "config.toml"
    path.write_text(_to_toml(config))
    if opts.record is not None:
        # Beside the recording, a config that needs no run files, for `follow replay --only`.
        portable = {"tracker": config["tracker"], "controller": config["controller"], "perception": {**config["perception"], "template": f"sim:{opts.desired_range_m}", "camera": "sim"},
                    "capture": {k: v for k, v in config["capture"].items() if k != "camera_file"}}
        Path(opts.record).with_suffix(".toml").write_text(_to_toml(portable))
    return path


def _to_toml(config: dict) -> str:
    lines = []
    for section, values in config.items():
        lines.append(f"[{section}]")
        for key, value in values.items():
            lines.append(f"{key} = {json.dumps(value)}")
        lines.append("")
    return "\n".join(lines)


async def _wait_for(predicate, timeout_s: float, what: str, supervisor: Supervisor) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise SimError(f"timed out after {timeout_s:.0f} s waiting for {what} (logs: {supervisor.log_dir})")
        await asyncio.sleep(0.1)


async def simulate(opts: SimOptions) -> dict:
    run_dir = Path(opts.run_dir or tempfile.mkdtemp(prefix="follow-sim-"))
    run_dir.mkdir(parents=True, exist_ok=True)
    robot = "sim"
    hub = opts.listen or f"tcp/127.0.0.1:{free_port()}"
    config_path = _write_run_files(opts, run_dir)
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub], cpus=opts.bus_cpus))
    if opts.progress:
        print(f"bus: {hub} (robot {robot}); watch it with: follow monitor --connect {hub} --robot {robot}", file=sys.stderr, flush=True)
    child_bus = BusConfig(robot=robot, connect=[hub], listen=["tcp/127.0.0.1:0"], cpus=opts.bus_cpus)
    env = {**child_bus.env(), "FOLLOW_PROGRESS": "0", "PYTHONUNBUFFERED": "1"}
    threads = {"perception": 2, "capture": 1}
    specs = [ServiceSpec(name, ["--config", str(config_path)] + (["--threads", str(threads[name])] if name in threads else []))
             for name in SERVICES]
    supervisor = Supervisor(specs, env, run_dir / "logs")
    recorder = Recorder(bus)
    control = bus.publisher(bus.keys.sim_control)
    aborted: Optional[str] = None
    fault_reports: list[dict] = []
    own_rss: list[tuple[float, int, float]] = []  # the supervisor's own (this process)
    started_wall = 0.0
    recording_stop = asyncio.Event()
    recording = None
    if opts.record is not None:
        from follow.commands.record import record as record_bus

        recording = asyncio.create_task(record_bus(bus, Path(opts.record), [bus.keys.everything], recording_stop))
    try:
        await supervisor.start()
        await _wait_for(lambda: set(SERVICES) <= set(recorder.status), STARTUP_TIMEOUT_S, "every service's heartbeat", supervisor)
        await _wait_for(lambda: any(p[2] for p in recorder.poses[-5:]), LOCK_TIMEOUT_S, "the first detection of the person", supervisor)
        started_wall = time.time()
        for _ in range(3):  # a lost control message would stall the run: repeat, the world starts once
            control.put(SimControl(header(0), command="start"))
            await asyncio.sleep(0.05)
        faults = sorted(opts.faults, key=lambda f: f.at_s)
        injector = asyncio.create_task(_inject(faults, started_wall, supervisor, bus, control, fault_reports))
        last_print = 0.0
        sim_pid = supervisor.pids().get("sim")
        while (now := time.time()) - started_wall < opts.duration_s:
            await asyncio.sleep(0.2)
            if now - (own_rss[-1][0] if own_rss else 0.0) >= supervisor.rss_period_s:
                own_rss.append((now, os.getpid(), rss_mb() or 0.0))
            status = recorder.status.get("sim")
            if supervisor.pids().get("sim") != sim_pid and status is not None and status.pid == supervisor.pids().get("sim"):
                # a restarted world is a new world: its person stands until told to walk again
                sim_pid = status.pid
                control.put(SimControl(header(0), command="start"))
            if opts.progress and now - last_print >= (1.0 if sys.stderr.isatty() else 5.0):
                last_print = now
                _progress_line(recorder, now - started_wall, opts.duration_s)
            crashed = [n for n in SERVICES if not supervisor.alive(n) and not any(f.kind == "kill" for f in faults)]
            if crashed and all(supervisor.services[n].starts > 5 for n in crashed):
                aborted = f"{', '.join(crashed)} keep crashing"
                break
        injector.cancel()
        if opts.progress and sys.stderr.isatty():
            print(file=sys.stderr)
    except SimError as error:
        aborted = str(error)
    finally:
        ended_wall = time.time()
        pids = supervisor.pids()
        restarts = supervisor.restarts()
        await supervisor.stop()
        recording_stop.set()
        recorded = await recording if recording is not None else None
        bus.close()
    summary = summarise(opts, recorder, started_wall or ended_wall, ended_wall, aborted)
    summary["processes"] = pids
    summary["restarts"] = restarts
    series = {**supervisor.rss, "supervisor": own_rss}
    summary["memory"] = sim_metrics.memory_summary(series, started_wall or ended_wall)
    t_ref = started_wall or ended_wall
    summary["memory_series"] = {name: [[round(t - t_ref, 1), round(mb, 1)] for t, _, mb in rows] for name, rows in series.items()}
    summary["run_dir"] = str(run_dir)
    if recorded is not None:
        summary["recording"] = {"path": str(opts.record), "messages": recorded.messages}
    if opts.faults:
        summary["faults"] = _fault_outcomes(opts.faults, fault_reports, recorder, supervisor, ended_wall)
    if opts.plot:
        from follow.sim_plot import plot_run

        plot_run(opts, recorder, started_wall, summary, Path(opts.plot))
    if aborted is None and not opts.keep_run_dir and opts.run_dir is None:
        shutil.rmtree(run_dir, ignore_errors=True)
        summary["run_dir"] = None
    return summary


def _progress_line(recorder: Recorder, elapsed: float, total: float) -> None:
    detected = sum(1 for p in recorder.poses if p[2])
    state = recorder.states[-1][2] if recorder.states else "-"
    cmd = recorder.commands[-1] if recorder.commands else None
    cmd_text = f"v {cmd[2]:+.2f} m/s w {cmd[3]:+.2f} rad/s" if cmd else "no command"
    tty = sys.stderr.isatty()
    lead = "\r" if tty else ""
    print(f"{lead}sim {elapsed:5.1f}/{total:.0f} s  frames {recorder.frames}  detections {detected}  "
          f"tracker {state:<10} {cmd_text}   ", end="" if tty else "\n", file=sys.stderr, flush=True)


async def _inject(faults, started_wall, supervisor, bus, control, reports) -> None:
    for fault in faults:
        delay = started_wall + fault.at_s - time.time()
        if delay > 0:
            await asyncio.sleep(delay)
        reports.append({"fault": fault.text, "wall": time.time()})
        log.info("injecting %s", fault.text)
        if fault.kind == "kill":
            supervisor.kill(fault.target, signal.SIGKILL)
        elif fault.kind == "stall":
            supervisor.kill(fault.target, signal.SIGSTOP)
            asyncio.get_running_loop().call_later(fault.duration_s, supervisor.kill, fault.target, signal.SIGCONT)
        elif fault.kind == "garbage":
            asyncio.create_task(_garbage(bus, fault.duration_s))
        elif fault.kind == "serial-noise":
            control.put(SimControl(header(0), command="serial-noise", duration_s=fault.duration_s))
        elif fault.kind == "unplug":
            control.put(SimControl(header(0), command="unplug:pioneer", duration_s=fault.duration_s))


#: The message type on each key ``garbage`` attacks (the pipeline's keys and a heartbeat key).
GARBAGE_TARGETS = {"frame": Frame, "pose": PoseMeasurement, "state": TrackerState, "cmd_vel": VelocityCommand,
                   "ptu_cmd": PtuCommand, "odom": Odometry, "status": PlatformStatus, "ptu_state": PtuState,
                   "truth": SimTruth, "sim_control": SimControl}


def garbage_payloads(msg_type: type) -> list[bytes]:
    """Malformed payloads for a key carrying ``msg_type``, one of each kind a receiver must
    refuse: not msgpack, truncated, the wrong schema version, the wrong message type, a missing
    field, an unknown field, a field of the wrong type, NaN and infinity in a float field
    (for cmd_vel: the velocity), a payload over the size limit; for frames also pixel data of
    the wrong size and an unknown encoding. None of them may be obeyed."""
    import msgpack

    from shared.messages import MAX_SMALL_PAYLOAD_BYTES, SCHEMA_VERSION

    def pack(raw: dict) -> bytes:
        return msgpack.packb(raw, use_bin_type=True)

    good = msg_type(header(1))
    if msg_type is Frame:
        good = Frame.from_image(np.zeros((4, 4, 3), np.uint8), header(1))
    elif msg_type is SimControl:
        good = SimControl(header(1), command="start")
    raw = good.to_dict()
    floats = [k for k, v in raw.items() if isinstance(v, float)]
    number = "v_m_s" if "v_m_s" in raw else (floats[0] if floats else None)
    other = next(m for m in GARBAGE_TARGETS.values() if m is not msg_type)
    encoded = good.encode()
    out = [b"", b"\xc1", b"{not msgpack}", bytes(range(256)), encoded[: len(encoded) // 2],
           pack({**raw, "v": SCHEMA_VERSION + 1}), pack({**raw, "t": other.TYPE}),
           pack({k: v for k, v in raw.items() if k != "header"}), pack({**raw, "surplus": 1}),
           pack({**raw, "header": "now"})]
    if number is not None:
        out += [pack({**raw, number: float("nan")}), pack({**raw, number: float("inf")}), pack({**raw, number: "fast"})]
    if msg_type is Frame:
        out += [pack({**raw, "width": 640, "height": 480}), pack({**raw, "encoding": "rgba9"}),
                b"\x00" * (msg_type.MAX_BYTES + 1)]
    else:
        out.append(pack({**raw, "padding": "x" * MAX_SMALL_PAYLOAD_BYTES}))
    return out


async def _garbage(bus: Bus, duration_s: float) -> None:
    """Malformed payloads (``garbage_payloads``) on every key the pipeline uses, for ``duration_s``:
    one of each kind per key every 0.1 s (the oversized frame once a second)."""
    targets = [(bus.publisher(bus.keys.topic(name)), garbage_payloads(t)) for name, t in GARBAGE_TARGETS.items()]
    targets.append((bus.publisher(bus.keys.diag("garbage")), garbage_payloads(ServiceStatus)))
    end = time.monotonic() + duration_s
    i = 0
    while time.monotonic() < end:
        for pub, payloads in targets:
            for payload in payloads:
                if len(payload) > MAX_SMALL_PAYLOAD_BYTES * 2 and i % 10:
                    continue
                pub.put_raw(payload)
        i += 1
        await asyncio.sleep(0.1)


def _cleared_at(fault: Fault, t0: float, supervisor: Supervisor) -> float:
    """When the fault's cause was gone: a killed service started again, or the fault's duration."""
    if fault.kind == "kill":
        restarts = [t for t, name, what in supervisor.events if name == fault.target and what.startswith("started") and t >= t0]
        return restarts[0] if restarts else math.inf
    return t0 + fault.duration_s


#: What the design does for each fault (docs/reliability.md): True = the platform must stop.
EXPECTS_STOP = {"garbage": False, "serial-noise": False, "unplug": True, "kill": True, "stall": True}


def _link_up(platform: list[tuple[float, bool]], t: float, within_s: float = 0.5) -> bool:
    """The hardware service reported a connected platform within ``within_s`` before ``t``
    (it reports at every SIP, 10 Hz, while connected)."""
    return any(connected and t - within_s <= stamp <= t for stamp, connected in platform)


def _reasons(commands, t0: float, t1: float) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in commands:
        if t0 <= c[0] < t1:
            out[c[4]] = out.get(c[4], 0) + 1
    return out


def _fault_outcomes(faults, reports, recorder: Recorder, supervisor: Supervisor, ended_wall: float) -> list[dict]:
    truth = np.array([(t[0], t[9], t[10]) for t in recorder.truth], dtype=float).reshape(-1, 3)
    detections = [p[0] for p in recorder.poses if p[2]]
    commands = [(c[0], c[2] == 0.0 and c[3] == 0.0) for c in recorder.commands]
    injected_at = [r["wall"] for r in reports]
    out = []
    ordered = sorted(faults, key=lambda f: f.at_s)
    for fault in ordered[len(reports):]:  # the run ended (or aborted) before their time
        out.append({"fault": fault.text, "at_s": fault.at_s, "stop_latency_s": None, "recovered": False,
                    "expects_stop": EXPECTS_STOP[fault.kind], "injected": False})
    for i, (fault, report) in enumerate(zip(ordered, reports)):
        t0 = report["wall"]
        window_end = injected_at[i + 1] if i + 1 < len(injected_at) else ended_wall
        cleared = _cleared_at(fault, t0, supervisor)
        outcome = sim_metrics.fault_outcome(t0, cleared, window_end, truth[:, 0], truth[:, 1], truth[:, 2],
                                            detections, commands)
        if outcome["stopped_by"] == "controller" and not _link_up(recorder.platform, t0 + outcome["stop_latency_s"]):
            outcome["stopped_by"] = "platform"  # the controller's zero could not reach it: the firmware stopped it
        out.insert(i, {
            "fault": fault.text,
            "at_s": fault.at_s,
            "injected": True,
            "stop_latency_s": outcome["stop_latency_s"],
            "recovered": outcome["recovered"],
            "expects_stop": EXPECTS_STOP[fault.kind] and fault.target != "sim",
            "stopped_by": outcome["stopped_by"],
            "resumed_after_s": outcome["resumed_after_s"],
            "cleared_after_s": None if not math.isfinite(cleared) else round(cleared - t0, 3),
            "window_s": round(window_end - t0, 3),
            "longest_detection_gap_s": outcome["longest_detection_gap_s"],
            "moving_at_fault": outcome["moving_at_fault"],
            # what the controller said in the window (track, predict, stale, ramp, lost, invalid)
            "command_reasons": _reasons(recorder.commands, t0, window_end),
        })
    return out


def summarise(opts: SimOptions, rec: Recorder, start: float, end: float, aborted: Optional[str]) -> dict:
    from services.capture import render

    in_run = lambda t: start <= t <= end  # noqa: E731
    poses = [p for p in rec.poses if in_run(p[0])]
    detections = [p[0] for p in poses if p[2]]
    longest = sim_metrics.longest_gap(detections, start, end)
    truth_rows = [t for t in rec.truth if in_run(t[0])]
    result: dict = {
        "scenario": opts.scenario,
        "controller": opts.controller,
        "matcher": opts.matcher,
        "speed_m_s": opts.speed_m_s,
        "duration_s": round(end - start, 3),
        "frames": sum(1 for t in rec.frame_times if in_run(t)),
        "frames_with_detection": len(detections),
        "longest_loss_s": round(longest, 3),
        "lost": bool(aborted) or longest > sim_metrics.LOSS_LIMIT_S,
        "perception_fps": len(poses) / (end - start) if end > start else 0.0,
    }
    errors = {"range_error_rms_m": None, "bearing_error_rms_deg": None, "orientation_error_rms_deg": None}
    following = None
    if len(truth_rows) >= 2:
        arr = np.array(truth_rows)
        cams = np.array([render.camera_pose(r[4], r[5], r[6], r[7], r[8])[:3, 3] for r in arr])
        truth = sim_metrics.Truth(t=arr[:, 0], person_x=arr[:, 1], person_y=arr[:, 2], person_heading=arr[:, 3],
                                  camera_x=cams[:, 0], camera_y=cams[:, 1], robot_theta=arr[:, 6], pan=arr[:, 7])
        states = [s for s in rec.states if in_run(s[0]) and s[2] not in ("lost", "blind")]  # blind: upstream silent
        if states:
            s = np.array([(x[0], x[3], x[4], x[5], x[6]) for x in states], dtype=float)
            est_range = np.hypot(s[:, 1], s[:, 2])
            errors = sim_metrics.estimation_errors(truth, s[:, 0], est_range, s[:, 4], _orientation_estimate(s, truth))
            errors.pop("series", None)
        following = sim_metrics.following_error_rms(truth, opts.desired_range_m, start, end)
        result["robot_distance_m"] = sim_metrics.path_length(arr[:, 4], arr[:, 5])
        result["target_distance_m"] = sim_metrics.path_length(arr[:, 1], arr[:, 2])
    else:
        result["robot_distance_m"] = 0.0
        result["target_distance_m"] = 0.0
    result.update(errors)
    result["following_error_rms_m"] = following
    tracked = [c for c in rec.commands if in_run(c[0]) and c[4] == "track"]
    # latency_ms: per frame, capture to the first command that acted on it (the pipeline's
    # latency); command_age_ms: every command, the age of the frame behind it (the fixed-rate
    # ticks between frames re-issue the newest state, so this adds up to one frame interval).
    result["latency_ms"] = sim_metrics.percentiles_ms(sim_metrics.first_command_latencies(tracked))
    result["command_age_ms"] = sim_metrics.percentiles_ms([c[0] - c[1] for c in tracked])
    result["latency_windows_ms"] = sim_metrics.latency_windows([c[0] for c in tracked], [c[0] - c[1] for c in tracked], start, end)
    # Where the latency goes: capture -> pose published -> state published -> command.
    result["latency_breakdown_ms"] = {
        "perception": sim_metrics.percentiles_ms([p[1] - p[0] for p in poses if p[2]]),
        "tracker": sim_metrics.percentiles_ms([s[0] - s[1] for s in rec.states if in_run(s[0]) and s[2] == "tracking"]),
        "controller": result["latency_ms"],
    }
    result["rejected_messages"] = rec.rejected_total()
    result["rejected_by_service"] = rec.rejected_by_service()
    # The last heartbeat's counters of each service (its latest process): watchdog stops,
    # serial noise skipped, rejected packets, reconnections, bad frames...
    result["counters"] = {name: dict(status.counters) for name, status in sorted(rec.status.items())}
    if aborted:
        result["aborted"] = aborted
    return result


def _orientation_estimate(states: np.ndarray, truth: "sim_metrics.Truth") -> np.ndarray:
    """The tracker state lives in the base-aligned frame (shared.messages.TrackerState):
    phi = robot heading - target heading, so the torso's heading relative to the robot is -phi."""
    return sim_metrics.wrap(-states[:, 3])
