"""`follow ptu`: query a PTU-D46's resolution and limits, move it, report the position reached.

``follow ptu --port PORT [--pan DEG] [--tilt DEG] [--speed DEG_S] [--json]``

Angles in degrees, pan positive to the left, tilt positive up. A target outside the
limits the unit reports exits 2 without moving. JSON: ``resolution_deg`` {pan, tilt}
(queried, degrees per count), ``limits_deg`` {pan: [min, max], tilt: [min, max]},
``target_deg`` {pan, tilt} (null when not moving), ``pan_deg``, ``tilt_deg``,
``pan_rad``, ``tilt_rad`` (measured after the move).
"""
from __future__ import annotations

import asyncio
import math

from follow.commands.common import CliError, emit_json


def add_arguments(parser) -> None:
    parser.add_argument("--port", required=True, help="device path or pyserial URL")
    parser.add_argument("--pan", type=float, metavar="DEG", help="absolute pan, degrees (positive left)")
    parser.add_argument("--tilt", type=float, metavar="DEG", help="absolute tilt, degrees (positive up)")
    parser.add_argument("--speed", type=float, metavar="DEG_S", help="axis speed, deg/s")
    parser.add_argument("--baud", type=int, default=9600)
    parser.add_argument("--timeout", type=float, default=20.0, metavar="S", help="longest wait for the move, s")
    parser.add_argument("--json", action="store_true")


async def _ptu(args) -> dict:
    from services.hardware.ptu_d46 import PtuD46, PtuError, PtuLinkError

    ptu = PtuD46(args.port, args.baud)
    try:
        await ptu.open()
        target = None
        if args.speed is not None:
            await ptu.set_speed(math.radians(args.speed), math.radians(args.speed))
        if args.pan is not None or args.tilt is not None:
            pan_now, tilt_now = await ptu.get_position()
            pan = math.radians(args.pan) if args.pan is not None else pan_now
            tilt = math.radians(args.tilt) if args.tilt is not None else tilt_now
            target = {"pan": math.degrees(pan), "tilt": math.degrees(tilt)}
            await ptu.move_and_wait(pan, tilt, timeout_s=args.timeout)
        pan_rad, tilt_rad = await ptu.get_position()
    except (PtuError, PtuLinkError) as error:
        raise CliError(str(error)) from None
    finally:
        await ptu.close()
    return {
        "port": args.port,
        "resolution_deg": {"pan": ptu.pan.resolution_arcsec / 3600.0, "tilt": ptu.tilt.resolution_arcsec / 3600.0},
        "limits_deg": {
            "pan": [math.degrees(ptu.pan.min_rad), math.degrees(ptu.pan.max_rad)],
            "tilt": [math.degrees(ptu.tilt.min_rad), math.degrees(ptu.tilt.max_rad)],
        },
        "target_deg": target,
        "pan_deg": math.degrees(pan_rad),
        "tilt_deg": math.degrees(tilt_rad),
        "pan_rad": pan_rad,
        "tilt_rad": tilt_rad,
        "rejected_lines": ptu.rejected_lines,
    }


def run(args) -> int:
    if not args.port.strip():
        raise CliError("--port is empty")
    for name in ("pan", "tilt", "speed", "timeout"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            raise CliError(f"--{name} must be a finite number")
    if args.speed is not None and args.speed <= 0:
        raise CliError("--speed must be positive")
    result = asyncio.run(_ptu(args))
    if args.json:
        emit_json(result)
    else:
        print(
            f"pan {result['pan_deg']:+.3f} deg, tilt {result['tilt_deg']:+.3f} deg "
            f"(resolution {result['resolution_deg']['pan']:.4f} / {result['resolution_deg']['tilt']:.4f} deg per count)"
        )
    return 0
