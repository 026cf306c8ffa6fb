"""The stop guardian: a tiny process that stops the Pioneer when the hardware service dies.

A SIGKILLed (or crashed) hardware service cannot send STOP, and the firmware watchdog
(about 2 s) is slow. So when the driver has connected (handshake done) it starts
``python -m services.hardware.guard --fd N --pipe M`` (:class:`StopGuard`; a fresh
interpreter through ``subprocess``, never a fork of a process holding a Zenoh session).
The guardian inherits a duplicate of the serial port's file descriptor and the read end
of a pipe whose write end only the service holds, then blocks reading the pipe:

- **EOF** (the service died, even by SIGKILL: the kernel closes its end of the pipe),
  **SIGTERM** or **SIGABRT** (systemd's default ``KillMode=control-group`` signals every
  process of the unit: SIGTERM on stop, the ``WatchdogSignal`` SIGABRT on a watchdog kill)
  -> write VEL 0, RVEL 0 and STOP to the port, twice
  (a byte lost to line noise must not cost the stop), and exit;
- the byte ``q`` -> exit quietly: the service let go of this port on purpose (a clean
  shutdown, which sends STOP and CLOSE itself, or a reconnection, whose old descriptor
  is dead anyway);
- **silence**: the driver writes a heartbeat byte (``.``) at every tick of its session
  (at least every 50 ms). None for ``silence_s`` (0.4 s) means the service is alive but
  not running: stopped (SIGSTOP), hung, or starved of the CPU. Write the same STOP once,
  log it, and keep guarding; the next heartbeat re-arms the check. The driver's own
  commands take over again when it runs, and its host watchdog zeroes the velocity then
  unless fresh commands have come. ``silence_s`` 0 turns this off.

The guardian runs in its own session, and ignores SIGINT and SIGHUP besides: a Ctrl-C in
a terminal is the service's to handle (when it dies of it, the EOF follows). A SIGTERM
in the first few tens of milliseconds, before the handler is installed, ends it without a
STOP; only a stopping service sends one then, and that service sends STOP itself. The guardian imports
only the standard library and services/hardware/arcos.py (pure framing code), so it
starts in a few tens of milliseconds and holds no Zenoh session, no event loop and no
other descriptor (``close_fds``). It does not CLOSE the server connection: the robot
stays open, stopped, until the restarted driver finds it so and CLOSEs it.

Hand-written: it is a pipe, a select and two writes; systemd's ``ExecStopPost`` runs only
after the whole unit is down and not on a SIGSTOP, and ``PR_SET_PDEATHSIG`` would need
``preexec_fn`` (unsafe in a threaded process, and Zenoh's threads are running).
"""
from __future__ import annotations

import argparse
import os
import select
import signal
import subprocess
import sys
import time

from services.hardware import arcos
from shared.child_python import child_env, module_command
from shared.cpus import every_cpu

QUIT = b"q"
BEAT = b"."
#: what the guardian writes: zero set-points, then STOP (decelerate to zero, motors stay
#: enabled so that the robot holds still rather than rolling)
STOP_BYTES = arcos.velocity_commands(0.0, 0.0) + arcos.command(arcos.STOP)
REPEATS = 2
REPEAT_GAP_S = 0.02
#: signals that mean "the unit is being stopped or killed": stop the robot, then exit
STOP_SIGNALS = (signal.SIGTERM, signal.SIGABRT)


def write_stop(fd: int) -> int:
    """Write :data:`STOP_BYTES` ``REPEATS`` times to ``fd``; returns the bytes written (a port
    that is gone yields fewer: nothing more can be done from this side)."""
    written = 0
    for i in range(REPEATS):
        if i:
            time.sleep(REPEAT_GAP_S)
        try:
            written += os.write(fd, STOP_BYTES)
        except OSError:
            break
    return written


def guard(port_fd: int, pipe_fd: int, label: str = "", silence_s: float = 0.0) -> str:
    """Block on ``pipe_fd``; on EOF or SIGTERM/SIGABRT stop the robot on ``port_fd`` and
    return why (``parent gone`` or the signal's name); on ``q`` return ``quit``. With
    ``silence_s`` > 0, no byte for that long also sends STOP (once per silence)."""
    why = ["parent gone"]
    silent = False

    def on_term(signum, frame):
        why[0] = signal.Signals(signum).name
        raise InterruptedError

    for signum in STOP_SIGNALS:
        signal.signal(signum, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        while True:
            if silence_s > 0 and not silent:
                ready, _, _ = select.select([pipe_fd], [], [], silence_s)
                if not ready:
                    silent = True
                    written = write_stop(port_fd)
                    print(f"guard {label}: no heartbeat for {silence_s:.2f} s (the service is stopped or hung): "
                          f"sent STOP ({written} bytes)", file=sys.stderr, flush=True)
                    continue
            data = os.read(pipe_fd, 4096)
            if not data:
                break  # EOF: the service is gone
            if QUIT in data:
                return "quit"
            if silent:
                silent = False
                print(f"guard {label}: heartbeat back", file=sys.stderr, flush=True)
    except InterruptedError:
        pass
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)  # one stop is enough
    written = write_stop(port_fd)
    print(f"guard {label}: {why[0]}: sent STOP ({written} bytes)", file=sys.stderr, flush=True)
    return why[0]


class StopGuard:
    """The service's side: spawn the guardian for an open port, dismiss it quietly.

    ``StopGuard.spawn(fd, label)`` duplicates nothing itself: ``pass_fds`` hands the child
    its own copies of ``fd`` and of the pipe's read end; the write end stays in this
    process only (``os.pipe`` descriptors are not inheritable), so its death is the EOF.
    """

    def __init__(self, process: subprocess.Popen, write_fd: int) -> None:
        self.process = process
        self._write_fd: int | None = write_fd

    @classmethod
    def spawn(cls, port_fd: int, label: str = "", silence_s: float = 0.0) -> "StopGuard":
        read_fd, write_fd = os.pipe()
        os.set_blocking(write_fd, False)  # a heartbeat must never block the driver's loop
        try:
            with every_cpu():  # not on the pinned CPU of the threads it must outlive (shared/cpus.py)
                process = subprocess.Popen(
                    module_command("services.hardware.guard", "--fd", str(port_fd), "--pipe", str(read_fd),
                                   "--label", label, "--silence", str(silence_s)),
                    env=child_env(), pass_fds=(port_fd, read_fd), stdin=subprocess.DEVNULL, close_fds=True,
                    start_new_session=True,  # a terminal's Ctrl-C or hangup is not for it
                )
        except BaseException:
            os.close(write_fd)
            raise
        finally:
            os.close(read_fd)
        return cls(process, write_fd)

    @property
    def pid(self) -> int:
        return self.process.pid

    def beat(self) -> None:
        """The heartbeat: the service is running (a full pipe means the guardian is behind, not
        that the service stopped, so a dropped beat is harmless)."""
        if self._write_fd is not None:
            try:
                os.write(self._write_fd, BEAT)
            except (BlockingIOError, BrokenPipeError):
                pass

    def dismiss(self) -> None:
        """Tell the guardian to exit without stopping anything (it exits as soon as it reads that)."""
        if self._write_fd is None:
            return
        try:
            os.write(self._write_fd, QUIT)
        except OSError:  # a full pipe (cannot be: it reads all the time) or a dead guardian
            pass
        os.close(self._write_fd)
        self._write_fd = None
        self.process.poll()  # no waiting in the caller's event loop: it exits on its own

    def wait(self, timeout_s: float) -> int:
        """The guardian's exit status (subprocess.TimeoutExpired when it is still running)."""
        return self.process.wait(timeout_s)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.hardware.guard", description=__doc__.splitlines()[0])
    parser.add_argument("--fd", type=int, required=True, help="the serial port's descriptor (inherited)")
    parser.add_argument("--pipe", type=int, required=True, help="read end of the service's pipe (inherited)")
    parser.add_argument("--label", default="", help="the port's name, for the log line")
    parser.add_argument("--silence", type=float, default=0.0, help="STOP after this long without a heartbeat (0: off)")
    args = parser.parse_args(argv)
    guard(args.fd, args.pipe, args.label, args.silence)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
