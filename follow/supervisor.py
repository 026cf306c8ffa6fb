"""Start, watch and stop the services, each as its own OS process.

Used by ``follow sim``, ``follow run`` and ``follow replay --only``. Every service is
started with ``python -m services.<name>`` (a fresh interpreter: no Zenoh session
is ever inherited through fork), with the bus given through ``FOLLOW_*``
environment variables. A service that exits unexpectedly is restarted with
exponential backoff; every start and exit is logged, and each service's stderr
goes to ``<log_dir>/<name>.log``.

Restart policy: exit status 2 (``EXIT_CONFIG``: a bad config, file or device, which the
service names in its log) is never restarted, as under systemd: the same start would fail
the same way; :meth:`Supervisor.failures` gives that service's error line. After any other
unexpected exit wait the next delay of its :class:`shared.backoff.Backoff` (0.5 s, doubling to 8 s;
back to the first delay once a run lasted more than 10 s), then start again; the hardware
service's first delay is 0.05 s (``FIRST_RESTART_S``). Memory: every
``rss_period_s`` the resident set size of every running child (``VmRSS`` in
``/proc/<pid>/status``) is appended to :attr:`Supervisor.rss` as ``(wall time, pid, MB)``, and
its CPU time so far (user + system, ``/proc/<pid>/stat``) to :attr:`Supervisor.cpu` as ``(wall
time, pid, CPU seconds)``; :meth:`Supervisor.sample_usage` takes both samples at once (``follow
sim`` also at the walk's start and end, so the walk's CPU per service is exact).
"""
from __future__ import annotations

import asyncio
import logging
import os
import re
import signal
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Optional

from shared.backoff import Backoff
from shared.child_python import child_env, module_command
from shared.cpus import every_cpu

if TYPE_CHECKING:
    from shared.bus import Bus

log = logging.getLogger("follow.supervisor")

#: The exit status of a service refusing its config, a file or a device (shared/runner.py).
EXIT_CONFIG = 2
_LOGFMT_MSG = re.compile(r'msg="((?:[^"\\]|\\.)*)"')


def error_line(log_text: str) -> str:
    """The line that says why a service stopped, from its log: the message of its last
    ``level=error`` record (logfmt, shared/runner.py), else its last non-empty line."""
    lines = [line for line in log_text.splitlines() if line.strip()]
    for line in reversed(lines):
        if "level=error" in line:
            found = _LOGFMT_MSG.search(line)
            return found.group(1).replace('\\"', '"') if found else line.strip()
    return lines[-1].strip() if lines else "(nothing in its log)"


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


#: Services restarted sooner than the rest after a crash. A SIGKILLed hardware service leaves
#: the platform running at its last set-point until the firmware watchdog (2 s) or a new
#: driver, whose first act is to stop it (CLOSE on finding the robot still open).
FIRST_RESTART_S = {"services.hardware": 0.05}


def rss_mb(pid: int | str = "self") -> float | None:
    """Resident set size of process ``pid`` in MB (VmRSS of /proc/<pid>/status), None when
    the process is gone or /proc is unavailable."""
    try:
        with open(f"/proc/{pid}/status") as status:
            for line in status:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except (OSError, ValueError, IndexError):
        return None
    return None


def cpu_seconds(pid: int | str = "self") -> float | None:
    """CPU time process ``pid`` has used so far, all its threads, user + system (``utime`` +
    ``stime`` of /proc/<pid>/stat), None when the process is gone or /proc is unavailable."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            fields = stat.read().rpartition(")")[2].split()  # after the command name, which may hold spaces
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # fields 14 and 15 of proc(5)
    except (OSError, ValueError, IndexError):
        return None


@dataclass
class ServiceSpec:
    name: str
    argv: list[str]  # arguments after `python -m services.<module>`
    module: str = ""  # defaults to services.<name>
    env: dict[str, str] = field(default_factory=dict)
    restart: bool = True
    #: first restart delay for this service (None: the supervisor's); the hardware service's is
    #: short because its new driver's first act is to stop a platform left running by the crash
    backoff_min_s: Optional[float] = None

    def command(self) -> list[str]:
        return module_command(self.module or f"services.{self.name}", *self.argv)


@dataclass
class _Running:
    spec: ServiceSpec
    process: Optional[asyncio.subprocess.Process] = None
    starts: int = 0
    exits: list[int] = field(default_factory=list)
    backoff: Backoff = field(default_factory=lambda: Backoff(0.5, 8.0))
    started_at: float = 0.0
    log_file: Optional[object] = None
    log_offset: int = 0  # where this start's lines begin in its log
    failure: Optional[str] = None  # exited EXIT_CONFIG: its error line; not restarted


class Supervisor:
    """Runs a set of services; ``restart`` crashed ones with backoff (0.5 s doubling to 8 s,
    reset after 10 s of healthy running)."""

    def __init__(self, specs: list[ServiceSpec], env: dict[str, str], log_dir: Path, restart: bool = True,
                 rss_period_s: float = 5.0, backoff_min_s: float = 0.5, backoff_max_s: float = 8.0) -> None:
        self.services = {spec.name: _Running(spec, backoff=Backoff(self._first_backoff(spec, backoff_min_s), backoff_max_s))
                         for spec in specs}
        self.rss_period_s = rss_period_s
        self.rss: dict[str, list[tuple[float, int, float]]] = {spec.name: [] for spec in specs}
        self.cpu: dict[str, list[tuple[float, int, float]]] = {spec.name: [] for spec in specs}
        self.env = {**os.environ, **env}
        self.log_dir = Path(log_dir)
        self.restart = restart
        self._stopping = False
        self._watchers: list[asyncio.Task] = []
        self.events: list[tuple[float, str, str]] = []  # (time, service, what)

    async def start(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for running in self.services.values():
            await self._spawn(running)
            self._watchers.append(asyncio.create_task(self._watch(running)))
        if self.rss_period_s > 0:
            self._watchers.append(asyncio.create_task(self._sample_usage()))

    @staticmethod
    def _first_backoff(spec: ServiceSpec, default: float) -> float:
        if spec.backoff_min_s is not None:
            return spec.backoff_min_s
        return FIRST_RESTART_S.get(spec.module or f"services.{spec.name}", default)

    def sample_usage(self) -> None:
        """Append one RSS sample of every running service to :attr:`rss` and one CPU time sample to :attr:`cpu`."""
        now = time.time()
        for name, running in self.services.items():
            p = running.process
            if p is not None and p.returncode is None:
                mb, seconds = rss_mb(p.pid), cpu_seconds(p.pid)
                if mb is not None:
                    self.rss[name].append((now, p.pid, mb))
                if seconds is not None:
                    self.cpu[name].append((now, p.pid, seconds))

    async def _sample_usage(self) -> None:
        while not self._stopping:
            self.sample_usage()
            await asyncio.sleep(self.rss_period_s)

    async def _spawn(self, running: _Running) -> None:
        spec = running.spec
        if running.log_file is None:
            running.log_file = open(self.log_path(spec.name), "ab")
        running.log_file.flush()
        running.log_offset = self.log_path(spec.name).stat().st_size
        with every_cpu():  # a child inherits our thread's CPUs: not our bus threads' pin
            running.process = await asyncio.create_subprocess_exec(
                *spec.command(),
                env=child_env({**self.env, **spec.env}),
                stdin=asyncio.subprocess.DEVNULL,
                stdout=running.log_file,
                stderr=running.log_file,
                start_new_session=True,  # a terminal's Ctrl-C goes to us; we stop the children in order
            )
        running.starts += 1
        running.started_at = time.monotonic()
        self.events.append((time.time(), spec.name, f"started pid {running.process.pid}"))
        log.info("started %s pid %d", spec.name, running.process.pid)

    async def _watch(self, running: _Running) -> None:
        while True:
            assert running.process is not None
            code = await running.process.wait()
            running.exits.append(code)
            if self._stopping:
                return
            self.events.append((time.time(), running.spec.name, f"exited {code}"))
            if code == EXIT_CONFIG:
                running.failure = self.last_error(running.spec.name)
                # info: the caller reports failures() (follow run and replay exit 2 with the line)
                log.info("%s exited with %d, not restarted: %s", running.spec.name, code, running.failure)
                return
            log.warning("%s exited with %d (log: %s)", running.spec.name, code, self.log_path(running.spec.name))
            if not (self.restart and running.spec.restart):
                return
            if time.monotonic() - running.started_at > 10.0:
                running.backoff.reset()
            delay = running.backoff.next_delay()
            self.events.append((time.time(), running.spec.name, f"restart in {delay:g} s"))
            await asyncio.sleep(delay)
            if self._stopping:
                return
            await self._spawn(running)

    def log_path(self, name: str) -> Path:
        return self.log_dir / f"{name}.log"

    def last_error(self, name: str) -> str:
        """:func:`error_line` of the latest start of service ``name``."""
        try:
            with open(self.log_path(name), "rb") as log_file:
                log_file.seek(self.services[name].log_offset)
                return error_line(log_file.read().decode(errors="replace"))
        except OSError as error:
            return f"(its log is unreadable: {error.strerror or error})"

    def failures(self) -> dict[str, str]:
        """Services that exited ``EXIT_CONFIG`` (never restarted) -> their error line."""
        return {name: r.failure for name, r in self.services.items() if r.failure is not None}

    def pids(self) -> dict[str, int]:
        return {name: r.process.pid for name, r in self.services.items() if r.process is not None}

    def restarts(self) -> dict[str, int]:
        return {name: max(0, r.starts - 1) for name, r in self.services.items()}

    def alive(self, name: str) -> bool:
        r = self.services[name]
        return r.process is not None and r.process.returncode is None

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        r = self.services[name]
        if r.process is not None and r.process.returncode is None:
            self.events.append((time.time(), name, f"signal {sig}"))
            r.process.send_signal(sig)

    async def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM every service (reverse start order), wait, SIGKILL stragglers."""
        self._stopping = True
        for running in reversed(list(self.services.values())):
            p = running.process
            if p is not None and p.returncode is None:
                p.send_signal(signal.SIGTERM)
                p.send_signal(signal.SIGCONT)  # a stalled (SIGSTOPped) service must see it too
        deadline = time.monotonic() + timeout_s
        for running in self.services.values():
            p = running.process
            if p is None:
                continue
            try:
                await asyncio.wait_for(p.wait(), max(0.1, deadline - time.monotonic()))
            except asyncio.TimeoutError:
                log.warning("%s did not stop in %.1f s: killed", running.spec.name, timeout_s)
                p.kill()
                await p.wait()
        for task in self._watchers:
            task.cancel()
        for running in self.services.values():
            if running.log_file is not None:
                running.log_file.close()
                running.log_file = None


def hosted_services(robot: str, cpus: str, specs: list[ServiceSpec], log_dir: Path,
                    restart: bool = True, listen: str | None = None) -> tuple["Bus", Supervisor]:
    """This process's bus, hosting a hub on ``listen`` (default: a free loopback port), and a :class:`Supervisor`
    (not started) whose services connect to it, their bus threads on ``cpus`` as this
    process's ([bus] cpus): how ``follow sim`` and ``follow replay --only`` bring up their
    services. Call inside the running loop; close the bus after ``supervisor.stop()``."""
    from shared.bus import Bus, BusConfig

    hub = listen or f"tcp/127.0.0.1:{free_port()}"
    bus = Bus.open(BusConfig(robot=robot, connect=[], listen=[hub], cpus=cpus))
    child_bus = BusConfig(robot=robot, connect=[hub], listen=["tcp/127.0.0.1:0"], cpus=cpus)
    env = {**child_bus.env(), "FOLLOW_PROGRESS": "0", "PYTHONUNBUFFERED": "1"}
    return bus, Supervisor(specs, env, log_dir, restart=restart)
