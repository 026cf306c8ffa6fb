"""The simulated world process: runs the emulated P3-AT and PTU on pseudo-terminals (the
real drivers in the hardware service open them at ``pioneer_link`` / ``ptu_link``),
steps the world in real time (simulated time = wall-clock time since start) and
publishes :class:`~shared.messages.SimTruth` on ``sim/truth`` at ``truth_hz``.

Config sections ``[sim]`` (:class:`~services.sim.world.SimConfig`) and ``[world]``
(:class:`~shared.world.WorldConfig`: the realism parts; default the realistic world); the command-line
options (``--scenario``, ``--speed``, ``--seed``, ``--pioneer-link``, ``--ptu-link``,
``--duration``, ``--start-distance``, ``--autostart``, ``--inject``) override it.

The person stands at the start pose until a :class:`~shared.messages.SimControl`
``start`` arrives on ``sim/control`` (or at once with ``autostart``). ``serial-noise``
and ``unplug:pioneer`` controls fault the Pioneer's link for their ``duration_s``;
``--inject`` schedules the same faults at times after the start. With ``duration_s``
the process exits by itself after that many seconds.
"""
from __future__ import annotations

import asyncio

import msgspec

from services.hardware.emulators import PioneerEmulator, PtuEmulator, PtyEndpoint
from services.sim.world import Fault, NoisyLine, SimConfig, World, parse_fault
from shared import config as configlib
from shared.messages import SimControl, header
from shared.world import WorldConfig

NOISE_BURST_BYTES = 8
NOISE_PERIOD_S = 0.05


def add_arguments(parser) -> None:
    parser.add_argument("--scenario", help="straight, turn, circle, figure8, zigzag, stop-go")
    parser.add_argument("--speed", type=float, help="walking speed, m/s")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--pioneer-link", help="symlink path for the emulated P3-AT's pty")
    parser.add_argument("--ptu-link", help="symlink path for the emulated PTU-D46's pty")
    parser.add_argument("--duration", type=float, help="seconds to run, then exit (0: until stopped)")
    parser.add_argument("--start-distance", type=float, help="start distance camera to torso, m")
    parser.add_argument("--autostart", action="store_true", default=None, help="walk at once, do not wait for a start control")
    parser.add_argument("--inject", action="append", metavar="FAULT",
                        help="serial-noise[:pioneer|ptu]@T[:SECONDS] or unplug:pioneer|ptu@T[:SECONDS], T after the start (repeatable)")


def sim_config(ctx) -> SimConfig:
    cfg = ctx.section(SimConfig, "sim")
    a = ctx.args
    overrides = {"scenario": a.scenario, "speed_m_s": a.speed, "seed": a.seed, "pioneer_link": a.pioneer_link,
                 "ptu_link": a.ptu_link, "duration_s": a.duration, "start_distance_m": a.start_distance,
                 "autostart": a.autostart, "faults": (cfg.faults + a.inject) if a.inject else None}
    cfg = msgspec.structs.replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
    try:
        cfg.validate()
    except ValueError as error:
        raise configlib.ConfigError(f"sim: {error}") from None
    return cfg


class LinkFaults:
    """Applies link faults to the emulators' pty endpoints, logged and counted."""

    def __init__(self, ctx, endpoints: dict, lines: dict) -> None:
        self.ctx = ctx
        self.endpoints = endpoints
        self.lines = lines
        self.tasks: set[asyncio.Task] = set()

    def apply(self, fault: Fault) -> None:
        endpoint = self.endpoints.get(fault.device)
        if endpoint is None:
            self.ctx.log.warning("fault %s: no %s link to apply it to", fault.text, fault.device)
            self.ctx.count("faults_skipped")
            return
        self.ctx.log.info("fault: %s on %s for %.1f s", fault.kind, endpoint.describe(), fault.duration_s)
        self.ctx.count("faults_applied")
        if fault.kind == "unplug":
            endpoint.unplug(fault.duration_s)
        else:
            self.lines[fault.device].add_noise(fault.duration_s)
            task = asyncio.create_task(self._noise(endpoint, fault.duration_s))
            self.tasks.add(task)
            task.add_done_callback(self.tasks.discard)

    async def _noise(self, endpoint, duration_s: float) -> None:
        loop = asyncio.get_running_loop()
        end = loop.time() + duration_s
        while loop.time() < end:
            endpoint.inject_noise(NOISE_BURST_BYTES)
            self.ctx.count("noise_bytes", NOISE_BURST_BYTES)
            await asyncio.sleep(NOISE_PERIOD_S)

    def cancel(self) -> None:
        for task in list(self.tasks):
            task.cancel()


async def main(ctx) -> None:
    cfg = sim_config(ctx)
    pioneer = PioneerEmulator(watchdog_s=cfg.pioneer_watchdog_s)
    ptu = PtuEmulator()
    lines = {"pioneer": NoisyLine(pioneer, seed=cfg.seed), "ptu": NoisyLine(ptu, seed=cfg.seed + 1)}
    endpoints = {}
    if cfg.pioneer_link:
        endpoints["pioneer"] = PtyEndpoint(lines["pioneer"], cfg.pioneer_link, advance_hz=None, seed=cfg.seed)
    if cfg.ptu_link:
        endpoints["ptu"] = PtyEndpoint(lines["ptu"], cfg.ptu_link, advance_hz=None, seed=cfg.seed + 1)
    devices = [endpoints["pioneer"].step if "pioneer" in endpoints else pioneer.advance,
               endpoints["ptu"].step if "ptu" in endpoints else ptu.advance]
    world_cfg = ctx.section(WorldConfig, "world")
    world = World(cfg, pioneer, ptu, devices, world=world_cfg)
    scheduled = sorted((parse_fault(f) for f in cfg.faults), key=lambda f: f.at_s)
    faults = LinkFaults(ctx, endpoints, lines)

    def on_control(msg: SimControl) -> None:
        ctx.count("controls_in")
        if msg.command == "start":
            if world.start():
                ctx.log.info("start: the person walks the %s scenario at %.2f m/s", cfg.scenario, cfg.speed_m_s)
        else:
            kind, _, device = msg.command.partition(":")
            faults.apply(Fault(kind, device or "pioneer", world.scenario_t_s, msg.duration_s or 2.0, msg.command))

    publisher = ctx.bus.publisher(ctx.keys.truth)
    ctx.bus.subscribe(ctx.keys.sim_control, SimControl, on_control)
    loop = asyncio.get_running_loop()
    for endpoint in endpoints.values():
        await endpoint.start()
        ctx.log.info("emulator ready: %s", endpoint.describe())
    ctx.log.info("world %s (%s): scenario=%s speed=%.2f m/s seed=%d start_distance=%.2f m duration=%s %s",
                 world_cfg.name, world_cfg.summary(), cfg.scenario, cfg.speed_m_s, cfg.seed, cfg.start_distance_m,
                 cfg.duration_s or "until stopped",
                 "walking" if world.started else "standing until a start control")
    step_s, truth_s = 1.0 / cfg.step_hz, 1.0 / cfg.truth_hz
    t0 = loop.time()
    next_truth = 0.0
    tick = 0
    try:
        while not ctx.stop.is_set():
            now = loop.time() - t0
            if cfg.duration_s and now >= cfg.duration_s:
                ctx.log.info("duration %.1f s reached", cfg.duration_s)
                break
            world.step_to(now)
            while scheduled and world.started and scheduled[0].at_s <= world.scenario_t_s:
                faults.apply(scheduled.pop(0))
            if world.t_s >= next_truth:
                publisher.put(world.truth(header(0)))
                ctx.count("truth_out")
                next_truth += truth_s
                if next_truth <= world.t_s:  # the loop fell behind: do not burst
                    next_truth = world.t_s + truth_s
            ctx.counters["sim_time_s"] = round(world.t_s, 3)
            ctx.counters["scenario_time_s"] = round(world.scenario_t_s, 3)
            tick += 1
            delay = t0 + tick * step_s - loop.time()
            if delay < 0:
                tick = int((loop.time() - t0) / step_s) + 1
                ctx.count("late_steps")
                delay = t0 + tick * step_s - loop.time()
            try:
                await asyncio.wait_for(ctx.stop.wait(), max(0.0, delay))
            except asyncio.TimeoutError:
                pass
    finally:
        faults.cancel()
        for endpoint in endpoints.values():
            await endpoint.close()
        ctx.counters.update({f"{name}_corrupted_bytes": line.corrupted_bytes for name, line in lines.items()})
