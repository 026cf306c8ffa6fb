"""The whole-robot config: one TOML file, one section per service plus ``[bus]`` and ``[run]``.

``follow run --config FILE`` validates the file with :func:`validate` before it starts
anything: an unknown section, an unknown key or a wrong type is refused with a message
naming the key (``controller.gains.k1: expected a number, got 'fast'``), and every
service then reads its own section from the same file (``--config FILE``).

Sections and where their schema lives (each service owns its section's class; this
module only assembles them, and defines here only what a service does not define yet):

- ``[bus]``: :class:`shared.bus.BusConfig` (robot name, Zenoh endpoints, a Zenoh JSON5 file);
- ``[run]``: :class:`RunConfig` (this module: which services, the hub's Zenoh file, logs);
- ``[capture]``, ``[perception]``, ``[tracker]``, ``[controller]``, ``[hardware]``: the
  class each service reads its section with (:data:`SECTION_CLASSES`; msgspec Structs like
  ``[bus]`` and ``[run]``, but ``[perception]``, a dataclass still: shared.config builds both).
"""
from __future__ import annotations

import argparse
import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from shared import config as configlib
from shared.bus import BusConfig
from shared.config import ConfigError

#: The services of the real robot, in start order (producers after their consumers would
#: lose nothing, but hardware first means the platform is stopped and listening early).
ROBOT_SERVICES = ("hardware", "controller", "tracker", "perception", "capture")


class RunConfig(msgspec.Struct, forbid_unknown_fields=True):
    """``[run]``: how ``follow run`` launches the robot.

    The hub (the supervisor's own Zenoh session, or the ``follow-bus`` unit) listens on
    the endpoints of ``[bus] connect``, which is where every service connects; with
    ``hub_zenoh_config`` (a Zenoh JSON5 file, e.g. deploy/zenoh/hub-remote.json5 for remote
    monitoring over TLS with access control) the hub takes that file instead, whose
    listen endpoints must then include ``[bus] connect``. ``threads``: OpenCV threads
    per service process (``--threads``); ``log_dir``: one ``<service>.log`` each.
    """

    services: list[str] = msgspec.field(default_factory=lambda: list(ROBOT_SERVICES))
    hub_zenoh_config: str = ""
    log_dir: str = "logs"
    restart: bool = True
    threads: dict[str, int] = msgspec.field(default_factory=dict)

    def validate(self) -> None:
        unknown = [s for s in self.services if s not in ROBOT_SERVICES]
        if unknown:
            raise ValueError(f"services: unknown service(s) {', '.join(unknown)}; known: {', '.join(ROBOT_SERVICES)}")
        if len(set(self.services)) != len(self.services):
            raise ValueError("services: a service is listed twice")
        bad = [s for s in self.threads if s not in ROBOT_SERVICES]
        if bad:
            raise ValueError(f"threads: unknown service(s) {', '.join(bad)}")
        if any(n < 1 or n > 64 for n in self.threads.values()):
            raise ValueError("threads: each count must be 1..64")


#: Where each service defines its section's class (the one its service.py reads with
#: ``ctx.section``). Imported lazily: validating a config needs the service packages, not
#: their running.
SECTION_CLASSES = {
    "capture": ("services.capture.service", "CaptureConfig"),
    "perception": ("services.perception.service", "PerceptionServiceConfig"),
    "tracker": ("services.tracker.ekf", "TrackerConfig"),
    "controller": ("services.controller.loop", "ControllerConfig"),
    "hardware": ("services.hardware.service", "HardwareConfig"),
}


def _section_class(name: str) -> type:
    module_name, class_name = SECTION_CLASSES[name]
    return getattr(importlib.import_module(module_name), class_name)


def section_classes() -> dict[str, type]:
    """Section name -> section class, for every section a robot config may have."""
    out: dict[str, type] = {"bus": BusConfig, "run": RunConfig}
    for name in ROBOT_SERVICES:
        out[name] = _section_class(name)
    return out


def section_sources() -> dict[str, str]:
    """Section name -> the class behind it (``follow run --check`` prints this)."""
    return {"bus": "shared.bus.BusConfig", "run": "follow.config_schema.RunConfig",
            **{name: ".".join(SECTION_CLASSES[name]) for name in ROBOT_SERVICES}}


@dataclass
class RobotConfig:
    """A validated robot config: the sections as their section classes, and the raw mapping
    the services read."""

    raw: dict[str, Any]
    sections: dict[str, Any]
    source: str = "config"

    @property
    def bus(self) -> BusConfig:
        return self.sections["bus"]

    @property
    def run(self) -> RunConfig:
        return self.sections["run"]


def validate(raw: dict[str, Any], source: str = "config") -> RobotConfig:
    """Check ``raw`` against the section classes; ConfigError names the first bad key
    (``source: section.key: ...``). Checked: ``[bus]``, ``[run]``, the section of every
    service ``[run] services`` starts (defaults fill what the file leaves out), and every
    other section the file has (a typo in a service not started is still an error)."""
    classes = section_classes()
    configlib.check_sections(raw, classes, source)
    try:
        run = configlib.section(RunConfig, raw.get("run"), "run")
    except ConfigError as error:
        raise ConfigError(f"{source}: {error}") from None
    sections = {}
    # The sections the file has first, in its order: the user's own typos are reported
    # before what a started service misses from its defaults.
    for name in [n for n in raw if n in classes] + [n for n in classes if n not in raw]:
        cls = classes[name]
        if name in ROBOT_SERVICES and name not in raw and name not in run.services:
            continue
        try:
            sections[name] = configlib.section(cls, raw.get(name), name)
        except ConfigError as error:
            raise ConfigError(f"{source}: {error}") from None
    return RobotConfig(raw, sections, source)


#: Keys whose non-empty string value names a file that must exist before anything starts
#: (besides every ``*_file`` key); ``perception.camera`` may also be ``"sim"``.
FILE_KEYS = ("perception.template", "perception.camera", "run.hub_zenoh_config")


def missing_files(cfg: RobotConfig) -> list[str]:
    """``section.key: ...`` for every file-valued key (FILE_KEYS, ``*_file``) naming a file
    that does not exist, and every serial port given as a ``/dev/`` path that does not exist
    (paths relative to the working directory, where the services run)."""
    problems = []

    def walk(obj: Any, where: str) -> None:
        if not configlib.is_section(type(obj)):
            return
        for name in configlib.field_names(type(obj)):
            value = getattr(obj, name)
            key = f"{where}.{name}"
            if configlib.is_section(type(value)):
                walk(value, key)
            elif isinstance(value, str) and value.strip():
                if key == "perception.camera" and value == "sim":
                    continue
                if (key in FILE_KEYS or name.endswith("_file")) and not Path(value).expanduser().is_file():
                    problems.append(f"{key}: file not found: {value}")
                elif name.endswith("_port") and value.startswith("/dev/") and not Path(value).exists():
                    problems.append(f"{key}: no such device: {value}")

    for name, section_obj in cfg.sections.items():
        walk(section_obj, name)
    return problems


def load(path: str | Path, overrides: tuple[str, ...] | list[str] = ()) -> RobotConfig:
    """Read, override (``section.key=value``) and validate a robot config file."""
    raw = configlib.apply_overrides(configlib.load_file(path), overrides)
    return validate(raw, str(path))


# ---------------------------------------------------------------------------------------
# The bus of the operator tools (record, replay, monitor): same [bus] rules as a service.
# ---------------------------------------------------------------------------------------


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="robot config (TOML); its [bus] section says where the bus is")
    parser.add_argument("--robot", help="robot name in the key expressions (default: [bus].robot, FOLLOW_ROBOT or 'robot')")
    parser.add_argument("--connect", help="comma-separated Zenoh endpoints to connect to (default: the hub, tcp/127.0.0.1:7447)")
    parser.add_argument("--listen", help=argparse.SUPPRESS)


def tool_bus_config(args: argparse.Namespace) -> BusConfig:
    """[bus] of ``--config``, then FOLLOW_* environment, then ``--robot``/``--connect``
    (shared.runner.bus_config, the rule every service follows). ConfigError on a bad file."""
    from shared.runner import bus_config

    raw = configlib.load_file(getattr(args, "config", None))
    cfg = bus_config(raw, args)
    from shared.keys import robot_name

    try:
        robot_name(cfg.robot)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    return cfg



def stop_event(duration_s: float | None = None):
    """An asyncio.Event set by SIGINT/SIGTERM, or after ``duration_s`` (call inside the loop):
    how every operator tool ends cleanly, closing its files and Zenoh session."""
    import asyncio
    import signal

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    if duration_s is not None:
        loop.call_later(duration_s, stop.set)
    return stop


def collect_frames(args: argparse.Namespace, take, timeout_s: float) -> int:
    """Feed camera frames from the robot's bus (``camera/frame``, as the capture service
    publishes them) to ``take(image) -> bool`` until it returns True or ``timeout_s`` passes;
    returns the number of frames seen. ``take`` runs in the loop: the latest frame wins while
    it works, nothing queues. ConfigError on a bad ``--config``, and when no frame came,
    saying what the bus had instead (follow/bus_presence.py)."""
    import asyncio
    import time

    from follow.bus_presence import BusPresence
    from shared.bus import Bus
    from shared.messages import Frame

    async def main() -> int:
        cfg = tool_bus_config(args)
        bus = Bus.open(cfg)
        presence = BusPresence(bus, cfg)
        try:
            slot = bus.latest(bus.keys.frame, Frame)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                frame = await slot.wait_new(timeout=max(0.01, deadline - time.monotonic()))
                if frame is not None and take(frame.image()):
                    break
            if slot.count == 0:
                raise ConfigError(f"no camera frames in {timeout_s:g} s: {presence.hint([bus.keys.frame])}")
            return slot.count
        finally:
            presence.close()
            bus.close()

    return asyncio.run(main())
