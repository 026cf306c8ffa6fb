"""`follow drive`: connect to a Pioneer, drive at a fixed velocity, print odometry from the SIPs.

``follow drive --port PORT [--vel M_S] [--rvel DEG_S] [--duration S] [--json]``

PORT is a device path or a pyserial URL (``socket://127.0.0.1:8101`` reaches a
simulator, e.g. ``python -m services.hardware.emulators --pioneer-tcp 8101``).
With ``--json`` every SIP is one JSON line (``t_s``, ``x_m``, ``y_m``, ``theta_rad``,
``v_m_s``, ``omega_rad_s``, ``left_m_s``, ``right_m_s``, ``battery_v``,
``motors_enabled``, ``stalled``, ``estop``); after the drive the robot is stopped,
the connection CLOSEd, and the last line is a summary object
(``{"sips": N, "final": {...}, "robot": {...}, "stop": {...}, ...}``).

Stopping: after the drive, STOP, then wait (``--stop-timeout``, by default long enough to
brake from the commanded speed at 0.3 m/s^2 and 1.7 rad/s^2, plus 2 s) until
:data:`STILL_SIPS` SIPs in a row report both wheels, v and omega near zero
(``odometry.is_still``: the SIP's type byte is not asked, since one peer always sends
0x32). Only then ENABLE 0 and CLOSE. A robot still moving at the timeout gets E_STOP
first. The summary's ``stop`` says what happened: ``outcome`` ``"stopped"`` or
``"e_stop"`` (the timeout ran out) or ``"no_sips"``, ``waited_s``, and the speeds of the
last SIP before closing; ``stopped`` is true only for a real stop seen in the SIPs.
"""
from __future__ import annotations

import asyncio
import contextlib
import json
import math
import sys
import time

from follow.commands.common import CliError, emit_json

#: consecutive still SIPs that make a stop (one could be a reversal passing through zero)
STILL_SIPS = 2
#: braking assumed for the default --stop-timeout (ARCOS's TransDecel/RotDecel live in the
#: robot's FLASH; a robot set to brake more gently needs a longer --stop-timeout)
BRAKE_M_S2 = 0.3
BRAKE_RAD_S2 = 1.7
STOP_MARGIN_S = 2.0


def default_stop_timeout_s(v_m_s: float, omega_rad_s: float) -> float:
    """How long to wait for a stop: braking from the commanded speeds, plus a margin."""
    return STOP_MARGIN_S + max(abs(v_m_s) / BRAKE_M_S2, abs(omega_rad_s) / BRAKE_RAD_S2)


def add_arguments(parser) -> None:
    parser.add_argument("--port", required=True, help="device path or pyserial URL (socket://HOST:PORT)")
    parser.add_argument("--vel", type=float, default=0.0, metavar="M_S", help="forward speed, m/s (default 0)")
    parser.add_argument("--rvel", type=float, default=0.0, metavar="DEG_S", help="turn rate, deg/s, counter-clockwise (default 0)")
    parser.add_argument("--duration", type=float, default=2.0, metavar="S", help="how long to drive, s (default 2)")
    parser.add_argument("--stop-timeout", type=float, default=None, metavar="S",
                        help="how long to wait for the robot to stand still after STOP before E_STOP (default: from the speed)")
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
        timeout = args.stop_timeout if args.stop_timeout is not None else default_stop_timeout_s(v, w)
        stop = await _stop(driver, timeout)
    finally:
        await driver.close()
    name, klass, subclass = driver.identity
    return {
        "port": args.port,
        "robot": {"name": name, "class": klass, "subclass": subclass},
        "commanded": {"v_m_s": v, "omega_rad_s": w},
        "duration_s": args.duration,
        "sips": len(records),
        "stopped": stop["outcome"] == "stopped",
        "stop": stop,
        "rejected_packets": driver.rejected_packets,
        "reconnects": driver.reconnects,
        "final": records[-1] if records else None,
    }


async def _stop(driver, timeout_s: float) -> dict:
    """STOP, then wait for STILL_SIPS still SIPs in a row (at most ``timeout_s``); E_STOP
    when the robot still moves then. Returns what happened (the summary's ``stop``)."""
    from services.hardware.odometry import is_still

    await driver.stop()
    t0 = time.monotonic()
    still = 0
    outcome = "no_sips"
    while time.monotonic() - t0 < timeout_s:
        try:
            state = await driver.wait_sip(max(0.01, timeout_s - (time.monotonic() - t0)))
        except asyncio.TimeoutError:
            break
        still = still + 1 if is_still(state) else 0
        if still >= STILL_SIPS:
            outcome = "stopped"
            break
    waited = time.monotonic() - t0
    if outcome != "stopped" and driver.state is not None:
        outcome = "e_stop"
        await driver.e_stop()
        print(f"follow drive: the robot still moved {waited:.1f} s after STOP (v {driver.state.v_m_s:+.3f} m/s): E_STOP",
              file=sys.stderr)
        with contextlib.suppress(asyncio.TimeoutError):
            await driver.wait_sip(1.0)
    last = driver.state
    return {
        "outcome": outcome,
        "waited_s": round(waited, 3),
        "timeout_s": round(timeout_s, 3),
        "v_m_s": None if last is None else last.v_m_s,
        "omega_rad_s": None if last is None else last.omega_rad_s,
        "left_m_s": None if last is None else last.left_m_s,
        "right_m_s": None if last is None else last.right_m_s,
    }


def run(args) -> int:
    if not args.port.strip():
        raise CliError("--port is empty")
    for name in ("vel", "rvel", "duration"):
        if not math.isfinite(getattr(args, name)):
            raise CliError(f"--{name} must be a finite number")
    if not 0.0 < args.duration <= 3600.0:
        raise CliError("--duration must be in (0, 3600] s")
    if args.stop_timeout is not None and not (math.isfinite(args.stop_timeout) and 0.0 < args.stop_timeout <= 600.0):
        raise CliError("--stop-timeout must be in (0, 600] s")
    summary = asyncio.run(_drive(args))
    if args.json:
        emit_json(summary)
    else:
        stop = summary["stop"]
        how = {"stopped": "stood still", "e_stop": "still moving at the timeout: E_STOP", "no_sips": "no SIP came"}[stop["outcome"]]
        print(f"{summary['sips']} SIPs; after STOP the robot {how} ({stop['waited_s']:.1f} s); "
              f"rejected packets {summary['rejected_packets']}", file=sys.stderr)
    return 0
