"""The service runner: one asyncio main loop per OS process.

``python -m services.<name>`` calls :func:`run_service`, which

- parses the common options (``--config FILE``, ``--set section.key=value``,
  ``--robot``, ``--connect``, ``--listen``, ``--threads``, ``--log-level``) plus the
  service's own,
- sets up structured (logfmt) logging to stderr and OpenCV's thread count,
- opens the Zenoh session in this process, declares the liveliness token
  ``follow/<robot>/alive/<service>``,
- runs ``await main(ctx)`` until it returns or SIGTERM/SIGINT sets ``ctx.stop``,
- publishes a :class:`~shared.messages.ServiceStatus` heartbeat on
  ``follow/<robot>/diag/<service>`` every second (counters, rejected payloads) and
  pings the systemd watchdog (``sd_notify``) when run under systemd,
- after each heartbeat gives the C allocator's free memory back to the OS
  (shared/allocator.py: without it a compute thread's arena stays as large as its largest
  frame's temporaries and grows in steps),
- on the way out undeclares everything and closes the session, because a Python
  process that still holds an open Zenoh session can fail to exit.
"""
from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import logging
import os
import signal
import socket
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Awaitable, Callable, Optional

from shared import config as configlib
from shared.allocator import release_free_memory
from shared.bus import Bus, BusConfig
from shared.cpus import unpin_this_thread
from shared.keys import Keys
from shared.messages import ServiceStatus, header

HEARTBEAT_S = 1.0
NOTE_MAX_CHARS = 300  # a heartbeat note (a refusal reason) is one line, not a log


class LogfmtFormatter(logging.Formatter):
    def __init__(self, service: str) -> None:
        super().__init__()
        self.service = service

    def format(self, record: logging.LogRecord) -> str:
        ts = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z"
        msg = record.getMessage().replace('"', "'")
        line = f'ts={ts} level={record.levelname.lower()} service={self.service} pid={os.getpid()} logger={record.name} msg="{msg}"'
        if record.exc_info:
            line += " exc=" + repr(self.formatException(record.exc_info))
        return line


def setup_logging(service: str, level: str = "info") -> logging.Logger:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(LogfmtFormatter(service))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
    return logging.getLogger(f"follow.{service}")


def sd_notify(state: str) -> bool:
    """Send ``state`` to systemd's notify socket when there is one (hand-written: the
    protocol is one datagram; no maintained library is needed for it)."""
    address = os.environ.get("NOTIFY_SOCKET")
    if not address:
        return False
    if address.startswith("@"):
        address = "\0" + address[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.connect(address)
            sock.sendall(state.encode())
        return True
    except OSError:
        return False


@dataclass
class ServiceContext:
    name: str
    bus: Bus
    keys: Keys
    config: dict[str, Any]
    log: logging.Logger
    stop: asyncio.Event
    args: argparse.Namespace
    counters: dict[str, float] = field(default_factory=dict)
    #: counter name -> the latest reason behind it (why frames are refused), in the heartbeat
    notes: dict[str, str] = field(default_factory=dict)
    started: float = field(default_factory=time.monotonic)

    def section(self, cls, name: Optional[str] = None):
        """This service's config section as ``cls`` (a dataclass or msgspec Struct; strict: ConfigError on bad keys)."""
        name = name or self.name
        return configlib.section(cls, self.config.get(name), name)

    def count(self, counter: str, n: float = 1) -> None:
        self.counters[counter] = self.counters.get(counter, 0) + n


def common_parser(name: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=f"python -m services.{name}", description=f"the {name} service")
    parser.add_argument("--config", help="TOML config file")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a config value")
    parser.add_argument("--robot", help="robot name in key expressions (default: FOLLOW_ROBOT or 'robot')")
    parser.add_argument("--connect", help="comma-separated Zenoh endpoints to connect to")
    parser.add_argument("--listen", help="comma-separated Zenoh endpoints to listen on")
    parser.add_argument("--threads", type=int, help="OpenCV thread count for this process")
    parser.add_argument("--log-level", default=os.environ.get("FOLLOW_LOG_LEVEL", "info"))
    return parser


def compute_executor(name: str, workers: int = 1) -> concurrent.futures.ThreadPoolExecutor:
    """A thread pool for a service's heavy work (rendering, perception): its threads may use
    every CPU of the process, also when the bus threads are pinned (``[bus] cpus``)."""
    return concurrent.futures.ThreadPoolExecutor(max_workers=workers, thread_name_prefix=name, initializer=unpin_this_thread)


def bus_config(raw: dict[str, Any], args: argparse.Namespace) -> BusConfig:
    """[bus] section, then FOLLOW_* environment, then command-line options."""
    cfg = configlib.section(BusConfig, raw.get("bus"), "bus")
    cfg = BusConfig.from_env(cfg)
    if getattr(args, "robot", None):
        cfg.robot = args.robot
    if getattr(args, "connect", None) is not None:
        cfg.connect = [e for e in args.connect.split(",") if e]
    if getattr(args, "listen", None) is not None:
        cfg.listen = [e for e in args.listen.split(",") if e]
    return cfg


async def _heartbeat(ctx: ServiceContext) -> None:
    pub = ctx.bus.publisher(ctx.keys.diag(ctx.name))
    watchdog = "WATCHDOG_USEC" in os.environ
    while not ctx.stop.is_set():
        status = ServiceStatus(
            header(0),
            service=ctx.name,
            pid=os.getpid(),
            uptime_s=time.monotonic() - ctx.started,
            rejected=ctx.bus.rejected,
            counters={k: float(v) for k, v in ctx.counters.items()},
            notes={k: v[:NOTE_MAX_CHARS] for k, v in ctx.notes.items()},
        )
        try:
            pub.put(status)
        except Exception as error:  # the bus going away must not kill the service
            ctx.log.warning("heartbeat not published: %s", error)
        if watchdog:
            sd_notify("WATCHDOG=1")
        # Off the loop's thread (ctypes releases the GIL): trimming a 50 MB arena takes a few
        # ms, which frames arriving meanwhile need not wait for.
        await asyncio.to_thread(release_free_memory)
        try:
            await asyncio.wait_for(ctx.stop.wait(), HEARTBEAT_S)
        except asyncio.TimeoutError:
            pass


async def _amain(name: str, main: Callable[[ServiceContext], Awaitable[None]], args: argparse.Namespace, raw: dict) -> int:
    log = logging.getLogger(f"follow.{name}")
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    cfg = bus_config(raw, args)
    bus = Bus.open(cfg, loop)
    ctx = ServiceContext(name, bus, bus.keys, raw, log, stop, args)
    bus.liveliness_token(ctx.keys.alive(name))
    heartbeat = asyncio.create_task(_heartbeat(ctx))
    service = asyncio.create_task(main(ctx))
    log.info("started robot=%s connect=%s listen=%s", cfg.robot, ",".join(cfg.connect), ",".join(cfg.listen))
    sd_notify("READY=1")
    status = 0
    try:
        stopper = asyncio.create_task(stop.wait())
        done, _ = await asyncio.wait({service, stopper}, return_when=asyncio.FIRST_COMPLETED)
        if service in done:
            error = service.exception()
            if error is not None:
                if isinstance(error, configlib.ConfigError):
                    log.error("config: %s", error)
                    status = 2
                else:
                    log.error("service failed: %r", error, exc_info=error)
                    status = 1
        stop.set()
        stopper.cancel()
        if not service.done():
            try:
                await asyncio.wait_for(service, 2.0)
            except (asyncio.TimeoutError, asyncio.CancelledError):
                service.cancel()
            except Exception as error:  # noqa: BLE001 - logged, we are exiting anyway
                log.error("service failed while stopping: %r", error)
        heartbeat.cancel()
    finally:
        sd_notify("STOPPING=1")
        bus.close()
        log.info("stopped")
    return status


def run_service(
    name: str,
    main: Callable[[ServiceContext], Awaitable[None]],
    add_arguments: Optional[Callable[[argparse.ArgumentParser], None]] = None,
    argv: Optional[list[str]] = None,
) -> int:
    """Run service ``name``; returns the process exit status (0 ok, 1 crash, 2 bad config)."""
    parser = common_parser(name)
    if add_arguments:
        add_arguments(parser)
    args = parser.parse_args(argv)
    log = setup_logging(name, args.log_level)
    if args.threads is not None:
        try:
            import cv2

            cv2.setNumThreads(args.threads)
        except ImportError:
            pass
    try:
        raw = configlib.apply_overrides(configlib.load_file(args.config), args.set)
    except configlib.ConfigError as error:
        print(f"{name}: config error: {error}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_amain(name, main, args, raw))
    except configlib.ConfigError as error:
        log.error("config: %s", error)
        return 2
    except KeyboardInterrupt:
        return 130
