"""`follow run --config FILE`: the real robot.

1. Reads and validates the whole config (follow/config_schema.py): an unknown section or
   key, a wrong type, a missing calibration/template file or serial device is refused
   before anything starts, with one line naming the key; then opens the started services'
   files (follow/preflight.py: the video or images and their size, the template, the
   calibrations), refusing what the service would refuse.
2. Opens the hub: this process's own Zenoh session listening on the ``[bus] connect``
   endpoints (or on ``[run] hub_zenoh_config``), which every service connects to.
3. Starts ``[run] services`` (default hardware, controller, tracker, perception, capture),
   each ``python -m services.<name> --config FILE [--set ...] --threads N`` as its own OS
   process (follow/supervisor.py: restarts with backoff, logs in ``[run] log_dir``). A service
   that exits 2 (its config, a file or a device is wrong) is not restarted: every service is
   stopped and ``follow run`` exits 2 with that service's error line.
4. Runs until Ctrl-C/SIGTERM (or ``--duration``), then stops the services in reverse order
   and closes the hub.

``--hub-only`` runs step 2 alone (the ``follow-bus`` systemd unit, when systemd starts each
service as its own unit); ``--check`` runs step 1 alone and prints the sections and where
their schemas come from. Under systemd (``Type=notify``) this process sends READY=1 once
the hub is open and WATCHDOG=1 every second while it runs.
"""
from __future__ import annotations

import argparse
import asyncio
import importlib.util
import json
import os
import sys
import time
from pathlib import Path

from follow import config_schema
from follow.commands.common import CliError, emit_json, zenoh_error
from shared.config import ConfigError, to_dict


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="robot config (TOML), e.g. deploy/config/robot.toml; default: all defaults")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a config value (passed to every service)")
    parser.add_argument("--services", help="comma-separated subset of [run] services to start")
    parser.add_argument("--hub-only", action="store_true", help="host the Zenoh hub only (the follow-bus unit)")
    parser.add_argument("--check", action="store_true", help="validate the config and exit")
    parser.add_argument("--duration", type=float, help="stop after S seconds")
    parser.add_argument("--log-dir", help="service logs (default: [run] log_dir)")
    parser.add_argument("--json", action="store_true")


def load_config(args: argparse.Namespace) -> config_schema.RobotConfig:
    """The validated config, ``--services`` standing in for ``[run] services`` (only the
    services started must have what they need)."""
    overrides = list(args.set)
    if args.hub_only:  # the hub alone starts no service: none of them needs its settings
        overrides.append("run.services=[]")
    elif args.services is not None:
        overrides.append(f"run.services={json.dumps(parse_services(args.services))}")
    try:
        cfg = config_schema.load(args.config, overrides) if args.config else config_schema.validate(
            config_schema.configlib.apply_overrides({}, overrides), "defaults")
    except ConfigError as error:
        raise CliError(str(error)) from None
    # The hub alone (the follow-bus unit) must come up whatever a service lacks: that
    # service's own unit fails and says why, and monitoring keeps working.
    problems = [] if args.hub_only else config_schema.missing_files(cfg)
    if not problems and not args.hub_only:
        from follow import preflight

        problems = preflight.problems(cfg)
    if problems:
        raise CliError(f"{cfg.source}: {problems[0]}" + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""))
    if cfg.run.hub_zenoh_config:
        check_hub_file(cfg)
    return cfg


def check_hub_file(cfg: config_schema.RobotConfig) -> None:
    """The hub's Zenoh file must parse and listen where the services connect."""
    import zenoh

    path = cfg.run.hub_zenoh_config
    try:
        listen = json.loads(zenoh.Config.from_file(path).get_json("listen/endpoints"))
    except Exception as error:  # zenoh reports parse errors as its own exception type
        detail = zenoh_error(error)  # zenoh's parse errors span several lines
        raise CliError(f"{cfg.source}: run.hub_zenoh_config: {path}: not a Zenoh config: {detail}") from None
    endpoints = listen if isinstance(listen, list) else [e for v in dict(listen).values() for e in v]
    missing = [e for e in cfg.bus.connect if e not in endpoints]
    if missing:
        raise CliError(f"{cfg.source}: bus.connect: {', '.join(missing)} is not among the listen endpoints of "
                       f"run.hub_zenoh_config ({path}: {', '.join(endpoints) or 'none'})")


def parse_services(text: str) -> list[str]:
    """``--services a,b``: known service names, or CliError naming the unknown ones."""
    wanted = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in wanted if n not in config_schema.ROBOT_SERVICES]
    if unknown or not wanted:
        raise CliError(f"--services: unknown service(s) {', '.join(unknown) or '(none given)'}; known: {', '.join(config_schema.ROBOT_SERVICES)}")
    return wanted


def services_to_start(cfg: config_schema.RobotConfig) -> list[str]:
    names = list(cfg.run.services)
    missing = [n for n in names if importlib.util.find_spec(f"services.{n}.__main__") is None]
    if missing:
        raise CliError(f"service(s) {', '.join(missing)} not installed (no services/<name>/__main__.py)")
    return names


def hub_bus_config(cfg: config_schema.RobotConfig):
    """The hub's own session: listening where the services connect."""
    from shared.bus import BusConfig

    bus = cfg.bus
    return BusConfig(robot=bus.robot, connect=[], listen=list(bus.connect), multicast_scouting=bus.multicast_scouting,
                     shared_memory=bus.shared_memory, zenoh_config_file=cfg.run.hub_zenoh_config, cpus=bus.cpus)


async def _watchdog(stop: asyncio.Event) -> None:
    from shared.runner import sd_notify

    while not stop.is_set():
        sd_notify("WATCHDOG=1")
        try:
            await asyncio.wait_for(stop.wait(), 1.0)
        except asyncio.TimeoutError:
            pass


async def _main(args: argparse.Namespace, cfg: config_schema.RobotConfig, names: list[str]) -> dict:
    from follow.commands.monitor import watch_alive
    from follow.supervisor import ServiceSpec, Supervisor
    from shared.bus import Bus, BusConfig
    from shared.runner import sd_notify

    stop = config_schema.stop_event(args.duration)
    try:
        hub = Bus.open(hub_bus_config(cfg))
    except Exception as error:  # zenoh refuses the endpoint (in use, bad TLS files)
        raise CliError(f"cannot open the hub on {', '.join(cfg.bus.connect) or cfg.run.hub_zenoh_config}: "
                       f"{zenoh_error(error)}; give it another [bus] connect") from None
    print(f"follow run: hub on {', '.join(cfg.bus.connect)} (robot {cfg.bus.robot})", file=sys.stderr)
    alive: dict[str, bool] = {}
    alive_sub = None
    supervisor = None
    started = time.monotonic()
    watchdog = asyncio.create_task(_watchdog(stop)) if "WATCHDOG_USEC" in os.environ else None
    try:
        alive_sub = watch_alive(hub, hub.keys.alive("*"), lambda s, up: alive.__setitem__(s, up))
        if names:
            child_bus = BusConfig(robot=cfg.bus.robot, connect=list(cfg.bus.connect), listen=list(cfg.bus.listen),
                                  zenoh_config_file=cfg.bus.zenoh_config_file)
            common = (["--config", str(Path(args.config).resolve())] if args.config else []) + [a for s in args.set for a in ("--set", s)]
            specs = [ServiceSpec(n, common + (["--threads", str(cfg.run.threads[n])] if n in cfg.run.threads else [])) for n in names]
            log_dir = Path(args.log_dir or cfg.run.log_dir)
            supervisor = Supervisor(specs, child_bus.env(), log_dir, restart=cfg.run.restart)
            await supervisor.start()
            print(f"follow run: started {', '.join(f'{n} (pid {p})' for n, p in supervisor.pids().items())}; logs in {log_dir}", file=sys.stderr)
        sd_notify("READY=1")
        announced = False
        while not stop.is_set():
            try:
                await asyncio.wait_for(stop.wait(), 1.0)
            except asyncio.TimeoutError:
                pass
            failures = supervisor.failures() if supervisor is not None else {}
            if failures:
                name, line = next(iter(failures.items()))
                raise CliError(f"{name} exited with 2, not restarted: {line} (log: {supervisor.log_path(name)}); "
                               "every service stopped")
            if names and not announced and all(alive.get(n) for n in names):
                announced = True
                print(f"follow run: all services alive after {time.monotonic() - started:.1f} s", file=sys.stderr)
    finally:
        sd_notify("STOPPING=1")
        if supervisor is not None:
            await supervisor.stop()
        stop.set()
        if watchdog is not None:
            await watchdog
        if alive_sub is not None:
            try:
                alive_sub.undeclare()
            except Exception:
                pass
        hub.close()
    result = {
        "robot": cfg.bus.robot,
        "hub": list(cfg.bus.connect),
        "services": names,
        "duration_s": time.monotonic() - started,
        "alive_seen": {n: n in alive for n in names},
    }
    if supervisor is not None:
        result.update(processes=supervisor.pids(), restarts=supervisor.restarts(),
                      exits={n: r.exits for n, r in supervisor.services.items()}, log_dir=str(supervisor.log_dir))
    return result


def restarts_sentence(restarts: dict[str, int]) -> str:
    """``{"capture": 2, "hardware": 0}`` -> "restarted capture 2 times"."""
    done = [f"{name} {n} time{'s' if n != 1 else ''}" for name, n in restarts.items() if n]
    return f"restarted {', '.join(done)}" if done else "no service restarted"


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise CliError("--duration must be positive")
    if args.config and not Path(args.config).is_file():
        raise CliError(f"config not found: {args.config}")
    cfg = load_config(args)
    if args.check:
        sections = {name: to_dict(obj) for name, obj in cfg.sections.items()}
        if args.json:
            emit_json({"config": cfg.source, "valid": True, "sources": config_schema.section_sources(), "sections": sections})
        else:
            print(f"{cfg.source}: valid")
            for name, source in config_schema.section_sources().items():
                print(f"  [{name}] {source}")
        return 0
    names = [] if args.hub_only else services_to_start(cfg)
    result = asyncio.run(_main(args, cfg, names))
    if args.json:
        emit_json(result)
    else:
        print(f"stopped after {result['duration_s']:.1f} s" + (f"; {restarts_sentence(result['restarts'])}" if names else ""))
    return 0
