"""The simulated world process: runs the emulated P3-AT and PTU on pseudo-terminals (the
real drivers in the hardware service open them at ``pioneer_link`` / ``ptu_link``),
steps the world in real time (simulated time = wall-clock time since start) and
publishes :class:`~shared.messages.SimTruth` on ``sim/truth`` at ``truth_hz``.

Config section ``[sim]`` (:class:`~services.sim.world.SimConfig`); the command-line
options (``--scenario``, ``--speed``, ``--seed``, ``--pioneer-link``, ``--ptu-link``,
``--duration``, ``--follow-distance``, ``--inject``) override it. With ``duration_s``
the process exits by itself after that many seconds.
"""
from __future__ import annotations

import asyncio
import dataclasses

from services.hardware.emulators import PioneerEmulator, PtuEmulator, PtyEndpoint
from services.sim.world import SimConfig, World, parse_fault
from shared import config as configlib
from shared.messages import header


def add_arguments(parser) -> None:
    parser.add_argument("--scenario", help="straight, turn, circle, figure8, zigzag, stop-go")
    parser.add_argument("--speed", type=float, help="walking speed, m/s")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--pioneer-link", help="symlink path for the emulated P3-AT's pty")
    parser.add_argument("--ptu-link", help="symlink path for the emulated PTU-D46's pty")
    parser.add_argument("--duration", type=float, help="seconds to run, then exit (0: until stopped)")
    parser.add_argument("--follow-distance", type=float, help="start distance camera to torso, m")
    parser.add_argument("--inject", action="append", metavar="FAULT",
                        help="serial-noise[:pioneer|ptu]@T[:NBYTES] or unplug:pioneer|ptu@T[:SECONDS] (repeatable)")


def sim_config(ctx) -> SimConfig:
    cfg = ctx.section(SimConfig, "sim")
    a = ctx.args
    overrides = {"scenario": a.scenario, "speed_m_s": a.speed, "seed": a.seed, "pioneer_link": a.pioneer_link,
                 "ptu_link": a.ptu_link, "duration_s": a.duration, "follow_distance_m": a.follow_distance,
                 "faults": (cfg.faults + a.inject) if a.inject else None}
    cfg = dataclasses.replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
    try:
        cfg.validate()
    except ValueError as error:
        raise configlib.ConfigError(f"sim: {error}") from None
    return cfg


async def main(ctx) -> None:
    cfg = sim_config(ctx)
    pioneer = PioneerEmulator(watchdog_s=cfg.pioneer_watchdog_s)
    ptu = PtuEmulator()
    endpoints = {}
    if cfg.pioneer_link:
        endpoints["pioneer"] = PtyEndpoint(pioneer, cfg.pioneer_link, advance_hz=None, seed=cfg.seed)
    if cfg.ptu_link:
        endpoints["ptu"] = PtyEndpoint(ptu, cfg.ptu_link, advance_hz=None, seed=cfg.seed + 1)
    devices = [endpoints["pioneer"].step if "pioneer" in endpoints else pioneer.advance,
               endpoints["ptu"].step if "ptu" in endpoints else ptu.advance]
    world = World(cfg, pioneer, ptu, devices)
    faults = sorted((parse_fault(f) for f in cfg.faults), key=lambda f: f.at_s)
    publisher = ctx.bus.publisher(ctx.keys.truth)
    loop = asyncio.get_running_loop()
    for endpoint in endpoints.values():
        await endpoint.start()
        ctx.log.info("emulator ready: %s", endpoint.describe())
    ctx.log.info("world: scenario=%s speed=%.2f m/s seed=%d follow_distance=%.2f m duration=%s",
                 cfg.scenario, cfg.speed_m_s, cfg.seed, cfg.follow_distance_m, cfg.duration_s or "until stopped")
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
            while faults and faults[0].at_s <= world.t_s:
                apply_fault(ctx, endpoints, faults.pop(0))
            if world.t_s >= next_truth:
                publisher.put(world.truth(header(0)))
                ctx.count("truth_out")
                next_truth += truth_s
                if next_truth <= world.t_s:  # the loop fell behind: do not burst
                    next_truth = world.t_s + truth_s
            ctx.counters["sim_time_s"] = world.t_s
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
        for endpoint in endpoints.values():
            await endpoint.close()
        ctx.counters.update({f"{name}_bytes_to_host": ep.bytes_to_host for name, ep in endpoints.items()})


def apply_fault(ctx, endpoints: dict, fault) -> None:
    endpoint = endpoints.get(fault.device)
    if endpoint is None:
        ctx.log.warning("fault %s: no %s link to apply it to", fault.text, fault.device)
        ctx.count("faults_skipped")
        return
    if fault.kind == "serial-noise":
        endpoint.inject_noise(int(fault.amount))
    else:
        endpoint.unplug(fault.amount)
    ctx.log.info("fault applied: %s", fault.text)
    ctx.count("faults_applied")
