"""The faults ``follow sim --inject`` knows: parsing, injecting them into a running sim, the
malformed payloads of ``garbage``, and what each fault did (its report in the summary)."""
from __future__ import annotations

import asyncio
import logging
import math
import signal
import time
from dataclasses import dataclass

import numpy as np

from follow import reliability_metrics
from follow.sim_records import CommandSample, PlatformSample, Recording
from follow.supervisor import Supervisor
from shared.bus import Bus
from shared.messages import (
    FollowerState,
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

#: The services of a sim run, in start order (the targets of kill and stall).
SERVICES = ("sim", "hardware", "capture", "perception", "tracker", "controller")
FAULT_KINDS = ("kill", "stall", "garbage", "serial-noise", "unplug")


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


async def inject(faults, started_wall: float, supervisor: Supervisor, bus: Bus, control, reports: list[dict]) -> None:
    """Inject ``faults`` (sorted by time) at their times after ``started_wall``; append
    ``{fault, wall}`` to ``reports`` as each one goes in."""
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
                   "follower": FollowerState, "ptu_cmd": PtuCommand, "odom": Odometry, "status": PlatformStatus, "ptu_state": PtuState,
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


def _link_up(platform: list[PlatformSample], t: float, within_s: float = 0.5) -> bool:
    """The hardware service reported a connected platform within ``within_s`` before ``t``
    (it reports at every SIP, 10 Hz, while connected)."""
    return any(p.connected and t - within_s <= p.stamp <= t for p in platform)


def _reasons(commands: list[CommandSample], t0: float, t1: float) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in commands:
        if t0 <= c.stamp < t1:
            out[c.reason] = out.get(c.reason, 0) + 1
    return out


def fault_outcomes(faults: list[Fault], reports: list[dict], rec: Recording, supervisor: Supervisor,
                   ended_wall: float) -> list[dict]:
    """The summary's ``faults``: one report per ``--inject`` item, in time order (those the run
    ended before are ``injected: false``)."""
    truth = np.array([(t.stamp, t.cmd_v, t.cmd_omega) for t in rec.truth], dtype=float).reshape(-1, 3)
    detections = [p.capture_stamp for p in rec.poses if p.detected]
    commands = [(c.stamp, c.v == 0.0 and c.omega == 0.0) for c in rec.commands]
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
        outcome = reliability_metrics.fault_outcome(t0, cleared, window_end, truth[:, 0], truth[:, 1], truth[:, 2],
                                            detections, commands)
        if outcome["stopped_by"] == "controller" and not _link_up(rec.platform, t0 + outcome["stop_latency_s"]):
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
            "command_reasons": _reasons(rec.commands, t0, window_end),
        })
    return out


