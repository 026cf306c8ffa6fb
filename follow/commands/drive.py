"""`follow drive`: connect to a Pioneer, drive at a fixed velocity, print odometry from the SIPs.

``follow drive --port PORT [--vel M_S] [--rvel DEG_S] [--duration S] [--json]``

PORT is a device path or a pyserial URL (``socket://127.0.0.1:8101`` reaches a
simulator, e.g. ``python -m services.hardware.emulators --pioneer-tcp 8101``).
With ``--json`` every SIP is one JSON line (``t_s``, ``x_m``, ``y_m``, ``theta_rad``,
``v_m_s``, ``omega_rad_s``, ``left_m_s``, ``right_m_s``, ``battery_v``,
``motors_enabled``, ``stalled``, ``estop``); after the drive the robot is stopped,
the connection CLOSEd, and the last line is a summary object
(``{"sips": N, "final": {...}, "robot": {...}, ...}``).
"""
from __future__ import annotations

import asyncio
import json
import math
import sys
import time

from follow.commands.common import CliError, emit_json

STOP_WAIT_S = 3.0


def add_arguments(parser) -> None:
    parser.add_argument("--port", required=True, help="device path or pyserial URL (socket://HOST:PORT)")
    parser.add_argument("--vel", type=float, default=0.0, metavar="M_S", help="forward speed, m/s (default 0)")
    parser.add_argument("--rvel", type=float, default=0.0, metavar="DEG_S", help="turn rate, deg/s, counter-clockwise (default 0)")
    parser.add_argument("--duration", type=float, default=2.0, metavar="S", help="how long to drive, s (default 2)")
    parser.add_argument("--baud", type=int, default=9600)
    parser.add_argument("--json", action="store_true", help="one JSON line per SIP, then a summary object")


def _sip_record(state, t0: float) -> dict:
    return {
        "t_s": round(time.monotonic() - t0, 4),
        "x_m": state.x_m,
        "y_m": state.y_m,
        "theta_rad": state.theta_rad,
        "v_m_s": state.v_m_s,
        "omega_rad_s": state.omega_rad_s,
        "left_m_s": state.left_m_s,
        "right_m_s": state.right_m_s,
        "battery_v": state.battery_v,
        "motors_enabled": state.motors_enabled,
        "stalled": state.stalled,
        "estop": state.estop,
    }


async def _drive(args) -> dict:
    from services.hardware.pioneer import PioneerConfig, PioneerDriver, PioneerError

    t0 = time.monotonic()
    records: list[dict] = []

    def on_sip(state) -> None:
        record = _sip_record(state, t0)
        records.append(record)
        if args.json:
            sys.stdout.write(json.dumps(record) + "\n")
        else:
            sys.stdout.write(
                f"t={record['t_s']:7.2f}s x={state.x_m:+.3f} y={state.y_m:+.3f} theta={math.degrees(state.theta_rad):+7.2f}deg "
                f"v={state.v_m_s:+.3f} l={state.left_m_s:+.3f} r={state.right_m_s:+.3f} battery={state.battery_v:.1f}V\n"
            )
        sys.stdout.flush()

    driver = PioneerDriver(args.port, PioneerConfig(baud=args.baud, sync_attempts=3), on_sip=on_sip)
    try:
        await driver.start()
    except PioneerError as error:
        raise CliError(str(error)) from None
    try:
        v, w = driver.set_velocity(args.vel, math.radians(args.rvel))
        if (v, w) != (args.vel, math.radians(args.rvel)):
            print(f"follow drive: clamped to {v:.3f} m/s, {math.degrees(w):.1f} deg/s", file=sys.stderr)
        end = time.monotonic() + args.duration
        while time.monotonic() < end:
            driver.set_velocity(args.vel, math.radians(args.rvel))  # fresh commands keep the host watchdog quiet
            await asyncio.sleep(min(0.1, max(0.0, end - time.monotonic())))
        await driver.stop()
        stop_deadline = time.monotonic() + STOP_WAIT_S
        while time.monotonic() < stop_deadline and driver.state is not None and driver.state.moving:
            await asyncio.sleep(0.05)
        stopped = driver.state is not None and not driver.state.moving
    finally:
        await driver.close()
    name, klass, subclass = driver.identity
    return {
        "port": args.port,
        "robot": {"name": name, "class": klass, "subclass": subclass},
        "commanded": {"v_m_s": v, "omega_rad_s": w},
        "duration_s": args.duration,
        "sips": len(records),
        "stopped": stopped,
        "rejected_packets": driver.rejected_packets,
        "reconnects": driver.reconnects,
        "final": records[-1] if records else None,
    }


def run(args) -> int:
    if not args.port.strip():
        raise CliError("--port is empty")
    for name in ("vel", "rvel", "duration"):
        if not math.isfinite(getattr(args, name)):
            raise CliError(f"--{name} must be a finite number")
    if not 0.0 < args.duration <= 3600.0:
        raise CliError("--duration must be in (0, 3600] s")
    summary = asyncio.run(_drive(args))
    if args.json:
        emit_json(summary)
    else:
        print(f"{summary['sips']} SIPs; stopped={summary['stopped']}; rejected packets {summary['rejected_packets']}", file=sys.stderr)
    return 0
