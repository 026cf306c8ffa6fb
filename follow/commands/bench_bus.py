"""`follow bench bus`: latency and throughput of 640x480x3 frames between two OS processes.

The bench process listens on a free loopback port (the hub) and spawns a child
process (this module with ``--child``) that connects to it and publishes frames as
the capture service does (``Frame.from_image(..., copy=False)``, a frame publisher:
the shared-memory ring of shared/bus/frames.py unless ``--no-shm``). Latency is measured
where perception sees a frame: an asyncio task awaiting the latest-value-wins slot
``bus.latest(keys.frame, Frame)``, after strict decoding, as
``time.time() - header.stamp`` (both processes read the same system clock). Two
phases: a paced phase at ``--rate`` Hz (latency), and a back-to-back phase
(throughput: frames that arrived; the slot keeps only the newest, and the ring
refuses frames overwritten before they were read, counted in ``bus``).
Figures and what they mean: docs/bus.md.
"""
from __future__ import annotations

import argparse
import asyncio
import os
import subprocess
import sys
import time

import numpy as np

from follow.commands.common import CliError, emit_json, parse_cpus, progress
from shared.child_python import child_env, module_command
from shared.cpus import every_cpu
from follow.supervisor import free_port


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=600, help="frames per phase (default 600)")
    parser.add_argument("--rate", type=float, default=30.0, help="paced phase rate in Hz (default 30)")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--no-shm", action="store_true", help="plain TCP, no Zenoh shared memory")
    parser.add_argument("--publish", choices=("loan", "copy"), default="loan",
                        help="loan: the child writes each frame into a loaned ring slot, as capture does "
                             "(default); copy: it puts an existing array, which put() copies into the ring")
    parser.add_argument("--receive", choices=("view", "copy"), default="view",
                        help="view: frames read in place from the ring, as perception does (default); "
                             "copy: copied out into the receiver's own bytes")
    parser.add_argument("--cpu-latency-us", type=int, metavar="US",
                        help="hold a PM QoS CPU wake-up latency request during the bench (root; 0: idle CPUs "
                             "poll, as deploy/systemd/follow-cpu-latency.service does on the robot)")
    parser.add_argument("--bus-cpus", default="auto", metavar="CPUS",
                        help="the CPUs of every process's bus threads (asyncio loop and Zenoh's), as [bus] cpus: "
                             "auto (default: the first CPU, when there are two or more), none, or a list such as 0; "
                             "compute threads keep every CPU (docs/bus.md)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--child", help=argparse.SUPPRESS)


async def _child(endpoint: str, frames: int, rate: float, width: int, height: int, shm: bool, publish: str,
                 cpus: str) -> None:
    from shared.bus import Bus, BusConfig
    from shared.messages import Frame, Header

    bus = Bus.open(BusConfig(robot="bench", connect=[endpoint], listen=["tcp/127.0.0.1:0"], shared_memory=shm, cpus=cpus))
    try:
        pub = bus.publisher(bus.keys.frame, shared_memory=shm)
        go = asyncio.Event()
        bus.subscribe_raw(bus.keys.root + "/bench/go", lambda key, payload: go.set())
        # Announce until the parent says go, so that no frame is lost to discovery.
        ready = bus.publisher(bus.keys.root + "/bench/ready")
        while not go.is_set():
            ready.put_raw(b"ready")
            await asyncio.sleep(0.05)
        image = np.random.default_rng(0).integers(0, 255, (height, width, 3), dtype=np.uint8)
        for phase, period in (("paced", 1.0 / rate), ("burst", 0.0)):
            start = time.perf_counter()
            for i in range(frames):
                if period:
                    delay = start + i * period - time.perf_counter()
                    if delay > 0:
                        await asyncio.sleep(delay)
                if publish == "loan":  # as capture does: the frame is written into the slot, stamped, put
                    loan = pub.loan_frame(width, height)
                    np.copyto(loan.image, image)  # the camera's decode or the renderer's last step
                    stamp = time.time()
                    pub.put(loan.frame(Header(0, stamp, stamp), source=phase))
                else:  # a frame that exists already: put() copies it into the ring
                    stamp = time.time()
                    pub.put(Frame.from_image(image, Header(0, stamp, stamp), source=phase, copy=False))
                if not period and i % 8 == 0:
                    await asyncio.sleep(0)  # let zenoh's threads breathe, as a real service would
            await asyncio.sleep(0.3)
        bus.publisher(bus.keys.root + "/bench/end").put_raw(b"end")
        await asyncio.sleep(0.3)
    finally:
        bus.close()


async def _parent(args: argparse.Namespace) -> dict:
    from shared.bus import Bus, BusConfig
    from shared.messages import Frame

    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    bus = Bus.open(BusConfig(robot="bench", connect=[], listen=[endpoint], shared_memory=not args.no_shm,
                             cpus=parse_cpus(args.bus_cpus, "--bus-cpus")))
    child = None
    try:
        latencies: dict[str, list[float]] = {"paced": [], "burst": []}
        arrivals: dict[str, list[tuple[int, float]]] = {"paced": [], "burst": []}  # (slot.count, arrival)
        done = asyncio.Event()
        bar = progress(total=2 * args.frames, desc="bench bus", unit="frame")
        # Received as perception receives them: a latest-value-wins slot, awaited by a task.
        slot = bus.latest(bus.keys.frame, Frame, copy=args.receive == "copy")
        torn = [0]

        async def consume() -> None:
            while True:
                msg = await slot.wait_new()
                now = time.time()
                if not msg.intact():  # read in place and already rewritten (cannot happen at 30 Hz)
                    torn[0] += 1
                    continue
                latencies[msg.source].append(now - msg.header.stamp)
                arrivals[msg.source].append((slot.count, slot.received_at))
                bar.update(1)

        consumer = asyncio.get_running_loop().create_task(consume())
        bus.subscribe_raw(bus.keys.root + "/bench/end", lambda k, p: done.set())
        ready = asyncio.Event()
        bus.subscribe_raw(bus.keys.root + "/bench/ready", lambda k, p: ready.set())
        with every_cpu():  # it pins its own bus threads, as a service does
            child = subprocess.Popen(
                module_command("follow.commands.bench_bus", "--child", endpoint, "--frames", str(args.frames),
                               "--rate", str(args.rate), "--width", str(args.width), "--height", str(args.height),
                               "--publish", args.publish, "--bus-cpus", args.bus_cpus)
                + (["--no-shm"] if args.no_shm else []),
                stdin=subprocess.DEVNULL, env=child_env(),
            )
        try:
            await asyncio.wait_for(ready.wait(), 20)
        except asyncio.TimeoutError:
            raise CliError("the publishing process never connected") from None
        go = bus.publisher(bus.keys.root + "/bench/go")
        while not arrivals["paced"] and child.poll() is None:
            go.put_raw(b"go")  # repeated until the first frame: the child may not be subscribed yet
            await asyncio.sleep(0.05)
        timeout = args.frames / args.rate + 30 + args.frames * 0.05
        try:
            await asyncio.wait_for(done.wait(), timeout)
        except asyncio.TimeoutError:
            pass
        bar.close()
        consumer.cancel()
        counts = {"rejected": bus.rejected, "frames_overwritten": bus.frames_overwritten,
                  "frame_refs_unreadable": bus.frame_refs_unreadable, "arrived": slot.count, "rewritten_in_use": torn[0]}
    finally:
        bus.close()
        if child is not None:
            try:
                child.wait(timeout=10)
            except subprocess.TimeoutExpired:
                child.kill()
    paced = np.array(latencies["paced"]) * 1e3
    burst = arrivals["burst"]
    frame_bytes = args.width * args.height * 3
    if paced.size == 0 or not burst:
        raise CliError("no frames arrived")
    # Back to back, the slot keeps only the newest: count arrivals (slot.count), not takes.
    span = burst[-1][1] - burst[0][1]
    burst_received = burst[-1][0] - burst[0][0] + 1
    fps = (burst_received - 1) / span if span > 0 else float("nan")  # nan: all in one loop turn
    return {
        "transport": "tcp" if args.no_shm else "shared-memory",
        "frame_path": "whole frame over zenoh" if args.no_shm else "frame ring + descriptor over zenoh",
        "publish": args.publish,
        "bus_cpus": args.bus_cpus,
        "receive": args.receive,
        "received_at": "asyncio task awaiting a latest-value-wins slot (as perception)",
        "frame_size": [args.width, args.height, 3],
        "frame_bytes": frame_bytes,
        "frames_sent": args.frames,
        "latency_ms": {
            "rate_hz": args.rate,
            "received": int(paced.size),
            "p50": float(np.percentile(paced, 50)),
            "p95": float(np.percentile(paced, 95)),
            "p99": float(np.percentile(paced, 99)),
            "max": float(paced.max()),
        },
        "bus": counts,
        "throughput": {
            "received": int(burst_received),
            "taken": len(burst),
            "fps": float(fps),
            "mb_s": float(fps * frame_bytes / 1e6),
            "burst_latency_p50_ms": float(np.percentile(np.array(latencies["burst"]) * 1e3, 50)),
        },
    }


def run(args: argparse.Namespace) -> int:
    if args.frames < 10:
        raise CliError("--frames must be at least 10")
    if args.rate <= 0:
        raise CliError("--rate must be positive")
    parse_cpus(args.bus_cpus, "--bus-cpus")  # a bad list is refused before anything starts
    from follow.cpu_latency import CpuLatencyError, hold

    try:
        with hold(args.cpu_latency_us):
            result = _run(args)
    except CpuLatencyError as error:
        raise CliError(f"--cpu-latency-us: {error}") from None
    result["cpu_latency_us"] = args.cpu_latency_us
    if args.json:
        emit_json(result)
    else:
        lat, thr = result["latency_ms"], result["throughput"]
        print(f"frame {args.width}x{args.height}x3 ({result['frame_bytes']} bytes) between two processes over Zenoh ({result['transport']})")
        print(f"latency at {lat['rate_hz']:.0f} Hz: p50 {lat['p50']:.3f} ms, p95 {lat['p95']:.3f} ms, max {lat['max']:.3f} ms ({lat['received']}/{args.frames} received)")
        print(f"throughput: {thr['fps']:.0f} frames/s, {thr['mb_s']:.0f} MB/s ({thr['received']}/{args.frames} received)")
    return 0


def _run(args):
    return asyncio.run(_parent(args))


def _child_main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(argv)
    asyncio.run(_child(args.child, args.frames, args.rate, args.width, args.height, not args.no_shm, args.publish,
                       parse_cpus(args.bus_cpus, "--bus-cpus")))


if __name__ == "__main__":
    _child_main(sys.argv[1:])
