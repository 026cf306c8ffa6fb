"""The run of ``follow sim``: the hub, the services, the walk, the faults, the summary.

The supervisor (this process) hosts the bus hub on a free loopback port, writes the run's
files (run_files.py), starts the world (person, emulated P3-AT and PTU on pseudo-terminals),
the hardware service (the real drivers, talking to the emulators over those ptys), capture
(rendering), perception, tracker and controller. It waits until the pipeline has locked on
to the standing person, tells the world to start the scenario, records what crosses the bus
(recorder.py), injects the requested faults (faults.py), and at the end stops everything and
computes the summary (follow/sim_metrics.py). SIGINT or SIGTERM during the walk ends it early
(``ended_early`` in the summary, ``duration_s`` how long it ran): the run is summarised, not
lost, and a caller that has seen what it needed need not wait for the whole walk.
"""
from __future__ import annotations

import asyncio
import os
import shutil
import signal
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from follow import reliability_metrics, sim_metrics
from follow.simulation.faults import SERVICES, Fault, fault_outcomes, inject
from follow.simulation.recorder import Recorder
from follow.simulation.run_files import write_run_files
from follow.sim_world import EnrolError
from follow.supervisor import ServiceSpec, Supervisor, cpu_seconds, free_port, hosted_services, rss_mb
from shared.messages import SimControl, header
from shared.world import WorldConfig

STARTUP_TIMEOUT_S = 60.0
LOCK_TIMEOUT_S = 30.0


class SimError(RuntimeError):
    """The simulation could not run (a service failed to start, bad option...)."""


@dataclass
class SimOptions:
    scenario: str = "straight"
    speed_m_s: float = 1.0
    duration_s: float = 30.0
    controller: str = "hold"  # the default law (services/controller/hold.py)
    matcher: str = "klt"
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
    #: the world's realism parts ([world]; follow/sim_world.py writes what they need)
    world: WorldConfig = field(default_factory=WorldConfig)
    #: the hub's Zenoh endpoint (``--listen``); None: a free loopback port
    listen: Optional[str] = None


async def _wait_for(predicate, timeout_s: float, what: str, supervisor: Supervisor) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise SimError(f"timed out after {timeout_s:.0f} s waiting for {what} (logs: {supervisor.log_dir})")
        await asyncio.sleep(0.1)


async def simulate(opts: SimOptions) -> dict:
    """Run the closed loop as ``opts`` says; the summary (the contract's JSON fields)."""
    run_dir = Path(opts.run_dir or tempfile.mkdtemp(prefix="follow-sim-"))
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        config_path = write_run_files(opts, run_dir)
    except EnrolError as error:
        raise SimError(str(error)) from None
    threads = {"perception": 1, "capture": 1}
    specs = [ServiceSpec(name, ["--config", str(config_path)] + (["--threads", str(threads[name])] if name in threads else []))
             for name in SERVICES]
    hub = opts.listen or f"tcp/127.0.0.1:{free_port()}"
    bus, supervisor = hosted_services("sim", opts.bus_cpus, specs, run_dir / "logs", listen=hub)
    print(f"bus: {hub} (robot sim); watch it with: follow monitor --connect {hub} --robot sim", file=sys.stderr, flush=True)
    recorder = Recorder(bus)
    rec = recorder.recording
    control = bus.publisher(bus.keys.sim_control)
    aborted: Optional[str] = None
    fault_reports: list[dict] = []
    own_rss: list[tuple[float, int, float]] = []  # the supervisor's own (this process)
    own_cpu: list[tuple[float, int, float]] = []
    started_wall = 0.0
    recording_stop = asyncio.Event()
    end_early = asyncio.Event()
    loop = asyncio.get_running_loop()
    recording = None
    if opts.record is not None:
        from follow.commands.record import record as record_bus

        recording = asyncio.create_task(record_bus(bus, Path(opts.record), [bus.keys.everything], recording_stop))
    try:
        await supervisor.start()
        await _wait_for(lambda: set(SERVICES) <= set(recorder.status), STARTUP_TIMEOUT_S, "every service's heartbeat", supervisor)
        # locked on: perception sees the person and the tracker is tracking them (the walk's metrics
        # count from its start, so a tracker still without an estimate then would count as a loss,
        # and one merely predicting from a detection a second old, as a loaded machine's first
        # frames can leave it, would start the walk with the follower already searching)
        def locked() -> bool:
            return any(p.detected for p in rec.poses[-5:]) and bool(rec.states) and rec.states[-1].status == "tracking"

        await _wait_for(locked, LOCK_TIMEOUT_S, "the first detection of the person", supervisor)
        started_wall = time.time()
        _sample_usage(supervisor, own_cpu)  # the walk's CPU counts from here
        for _ in range(3):  # a lost control message would stall the run: repeat, the world starts once
            control.put(SimControl(header(0), command="start"))
            await asyncio.sleep(0.05)
        faults = sorted(opts.faults, key=lambda f: f.at_s)
        injector = asyncio.create_task(inject(faults, started_wall, supervisor, bus, control, fault_reports))
        for sig in (signal.SIGINT, signal.SIGTERM):  # from now on: end the walk, summarise what ran
            loop.add_signal_handler(sig, end_early.set)
        last_print = 0.0
        sim_pid = supervisor.pids().get("sim")
        while (now := time.time()) - started_wall < opts.duration_s and not end_early.is_set():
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
            failed = supervisor.failures()  # exit 2: a config or file error, never restarted
            if failed:
                aborted = "; ".join(f"{name} exited with 2: {line}" for name, line in failed.items())
                break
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
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        ended_wall = time.time()
        _sample_usage(supervisor, own_cpu)
        pids = supervisor.pids()
        restarts = supervisor.restarts()
        await supervisor.stop()
        recording_stop.set()
        recorded = await recording if recording is not None else None
        bus.close()
    rec = recorder.finish()
    t_ref = started_wall or ended_wall
    setup = {"scenario": opts.scenario, "controller": opts.controller, "matcher": opts.matcher,
             "speed_m_s": opts.speed_m_s, "world": opts.world.summary()}
    summary = sim_metrics.summarise(rec, setup, opts.desired_range_m, t_ref, ended_wall, aborted)
    summary["processes"] = pids
    summary["restarts"] = restarts
    summary["ended_early"] = end_early.is_set()
    series = {**supervisor.rss, "supervisor": own_rss}
    summary["memory"] = reliability_metrics.memory_summary(series, t_ref)
    summary["memory_series"] = {name: [[round(t - t_ref, 1), round(mb, 1)] for t, _, mb in rows] for name, rows in series.items()}
    # CPU per service over the walk (none when it never started): where each frame's time went
    processed = {"perception": sum(1 for p in rec.poses if started_wall <= p.capture_stamp <= ended_wall)}
    summary["cpu"] = reliability_metrics.cpu_summary({**supervisor.cpu, "supervisor": own_cpu}, started_wall, ended_wall,
                                                     summary["frames"], processed) if started_wall else {}
    summary["run_dir"] = str(run_dir)
    if recorded is not None:
        summary["recording"] = {"path": str(opts.record), "messages": recorded.messages}
    if opts.faults:
        summary["faults"] = fault_outcomes(opts.faults, fault_reports, rec, supervisor, ended_wall)
    if opts.plot:
        from follow.sim_plot import plot_run

        plot_run(opts, rec, started_wall, summary, Path(opts.plot))
    if aborted is None and not opts.keep_run_dir and opts.run_dir is None:
        shutil.rmtree(run_dir, ignore_errors=True)
        summary["run_dir"] = None
    return summary


def _sample_usage(supervisor: Supervisor, own_cpu: list) -> None:
    """A memory and CPU sample of every service, and of this process's CPU (into ``own_cpu``)."""
    supervisor.sample_usage()
    own_cpu.append((time.time(), os.getpid(), cpu_seconds() or 0.0))


def _progress_line(recorder: Recorder, elapsed: float, total: float) -> None:
    rec = recorder.recording
    detected = sum(1 for p in rec.poses if p.detected)
    state = rec.states[-1].status if rec.states else "-"
    cmd = rec.commands[-1] if rec.commands else None
    cmd_text = f"v {cmd.v:+.2f} m/s w {cmd.omega:+.2f} rad/s" if cmd else "no command"
    tty = sys.stderr.isatty()
    lead = "\r" if tty else ""
    print(f"{lead}sim {elapsed:5.1f}/{total:.0f} s  frames {len(rec.frame_stamps)}  detections {detected}  "
          f"tracker {state:<10} {cmd_text}   ", end="" if tty else "\n", file=sys.stderr, flush=True)
