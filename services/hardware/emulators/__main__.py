"""Standalone emulators: ``python -m services.hardware.emulators --pioneer-link /tmp/p3at --ptu-link /tmp/ptu``.

``--pioneer-tcp 8101`` also (or instead) serves the Pioneer on TCP for
``follow drive --port socket://127.0.0.1:8101``. Runs until SIGINT/SIGTERM.
"""
from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys

from services.hardware.emulators import PioneerEmulator, PtuEmulator, PtyEndpoint, TcpEndpoint


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m services.hardware.emulators", description=__doc__.splitlines()[0])
    parser.add_argument("--pioneer-link", help="symlink path for the emulated P3-AT's pty")
    parser.add_argument("--pioneer-tcp", type=int, metavar="PORT", help="also serve the P3-AT on 127.0.0.1:PORT (8101 like MobileSim)")
    parser.add_argument("--ptu-link", help="symlink path for the emulated PTU-D46's pty")
    parser.add_argument("--subclass", default="p3at", choices=["p3at", "p3at-sh"])
    parser.add_argument("--watchdog", type=float, default=2.0, help="firmware watchdog, s")
    parser.add_argument("--rate", type=float, default=100.0, help="emulation steps per second")
    args = parser.parse_args(argv)
    if not (args.pioneer_link or args.pioneer_tcp or args.ptu_link):
        parser.error("give at least one of --pioneer-link, --pioneer-tcp, --ptu-link")
    if args.pioneer_link and args.pioneer_tcp:
        parser.error("one robot, one link: give --pioneer-link or --pioneer-tcp")
    return args


async def serve(args: argparse.Namespace) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    endpoints = []
    if args.pioneer_link or args.pioneer_tcp:
        robot = PioneerEmulator(subclass=args.subclass, watchdog_s=args.watchdog)
        if args.pioneer_link:
            endpoints.append(PtyEndpoint(robot, args.pioneer_link, advance_hz=args.rate))
        else:
            endpoints.append(TcpEndpoint(robot, "127.0.0.1", args.pioneer_tcp, advance_hz=args.rate))
    if args.ptu_link:
        endpoints.append(PtyEndpoint(PtuEmulator(), args.ptu_link, advance_hz=args.rate))
    try:
        for endpoint in endpoints:
            await endpoint.start()
            print(f"emulator ready: {endpoint.describe()}", file=sys.stderr, flush=True)
        await stop.wait()
    finally:
        for endpoint in endpoints:
            await endpoint.close()


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(name)s %(message)s")
    args = parse_args(argv)
    try:
        asyncio.run(serve(args))
    except OSError as error:
        print(f"emulators: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
