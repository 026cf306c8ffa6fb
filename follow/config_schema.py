"""The whole-robot config: one TOML file, one section per service plus ``[bus]`` and ``[run]``.

``follow run --config FILE`` validates the file with :func:`validate` before it starts
anything: an unknown section, an unknown key or a wrong type is refused with a message
naming the key (``controller.gains.k1: expected a number, got 'fast'``), and every
service then reads its own section from the same file (``--config FILE``).

Sections and where their schema lives (each service owns its section's dataclass; this
module only assembles them, and defines here only what a service does not define yet):

- ``[bus]``: :class:`shared.bus.BusConfig` (robot name, Zenoh endpoints, a Zenoh JSON5 file);
- ``[run]``: :class:`RunConfig` (this module: which services, the hub endpoint, logs);
- ``[capture]``, ``[perception]``, ``[tracker]``, ``[controller]``, ``[hardware]``: the
  class ``<Name>Config`` found in ``services.<name>.config``, ``services.<name>.service``
  (or, for the tracker, ``services.tracker.ekf``); when a service has none yet, the
  provisional class of the same name below (marked PROVISIONAL) is used.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from services.controller.laws import Gains, Limits
from shared import config as configlib
from shared.bus import DEFAULT_HUB, BusConfig
from shared.config import ConfigError

#: The services of the real robot, in start order (producers after their consumers would
#: lose nothing, but hardware first means the platform is stopped and listening early).
ROBOT_SERVICES = ("hardware", "controller", "tracker", "perception", "capture")


@dataclass
class RunConfig:
    """``[run]``: how ``follow run`` launches the robot.

    ``hub`` is the endpoint the supervisor listens on and every service connects to
    (loopback); ``hub_zenoh_config`` a Zenoh JSON5 file for the hub instead (remote
    monitoring over TLS with access control: deploy/zenoh/hub-remote.json5), in which
    case its listen endpoints must include ``hub``. ``threads``: OpenCV threads per
    service process (``--threads``); ``log_dir``: one ``<service>.log`` each.
    """

    services: list[str] = field(default_factory=lambda: list(ROBOT_SERVICES))
    hub: str = DEFAULT_HUB
    hub_zenoh_config: str = ""
    log_dir: str = "logs"
    restart: bool = True
    threads: dict[str, int] = field(default_factory=lambda: {"perception": 2, "capture": 1})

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
        if not self.hub.startswith(("tcp/", "tls/", "udp/", "quic/", "unixsock-stream/")):
            raise ValueError(f"hub: {self.hub!r} is not a Zenoh endpoint (e.g. {DEFAULT_HUB})")


# ---------------------------------------------------------------------------------------
# PROVISIONAL sections: used only while services.<name> defines no <Name>Config of its own.
# ---------------------------------------------------------------------------------------


@dataclass
class CaptureConfig:
    """PROVISIONAL ``[capture]`` (until services/capture defines its own): the camera.

    ``source``: ``camera`` (``device`` is a V4L2 path or an index), ``video`` or ``images``
    (``device`` is a file or a folder). ``calibration`` is the ``follow calibrate`` JSON.
    """

    source: str = "camera"
    device: str = "/dev/video0"
    width: int = 640
    height: int = 480
    fps: float = 15.0
    calibration: str = ""

    def validate(self) -> None:
        if self.source not in ("camera", "video", "images"):
            raise ValueError(f"source: {self.source!r} is not one of 'camera', 'video', 'images'")
        if not (0 < self.width <= 4096 and 0 < self.height <= 4096):
            raise ValueError(f"width/height: bad size {self.width}x{self.height}")
        if not 0.5 <= self.fps <= 120:
            raise ValueError(f"fps: {self.fps} outside 0.5..120")


@dataclass
class PerceptionConfig:
    """PROVISIONAL ``[perception]``: the template (``follow enrol`` output; its JSON sidecar
    gives ``width_m``), the calibration and the matcher."""

    template: str = ""
    calibration: str = ""
    matcher: str = "sift"
    max_features: int = 1000

    def validate(self) -> None:
        if self.matcher not in ("sift", "asift", "orb", "klt", "ferns"):
            raise ValueError(f"matcher: {self.matcher!r} is not one of sift, asift, orb, klt, ferns")
        if self.max_features < 10:
            raise ValueError("max_features: at least 10")


@dataclass
class ControllerConfig:
    """PROVISIONAL ``[controller]``: the law, its rate, gains (``[controller.gains]``,
    services.controller.laws.Gains) and limits (``[controller.limits]``, laws.Limits)."""

    law: str = "hybrid"
    rate_hz: float = 12.0
    stale_after_s: float = 0.5
    gains: Gains = field(default_factory=Gains)
    limits: Limits = field(default_factory=Limits)

    def validate(self) -> None:
        if not 1.0 <= self.rate_hz <= 100.0:
            raise ValueError(f"rate_hz: {self.rate_hz} outside 1..100")
        if not 0.05 <= self.stale_after_s <= 5.0:
            raise ValueError(f"stale_after_s: {self.stale_after_s} outside 0.05..5")


_PROVISIONAL: dict[str, Any] = {"capture": CaptureConfig, "perception": PerceptionConfig, "controller": ControllerConfig}
_EXTRA_MODULES = {"tracker": ["services.tracker.ekf"]}


def _find_section_class(name: str) -> tuple[type, str]:
    """The dataclass for section ``name`` and where it came from."""
    class_name = f"{name.capitalize()}Config"
    for module_name in [f"services.{name}.config", f"services.{name}.service", *_EXTRA_MODULES.get(name, [])]:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as error:
            if error.name in (module_name, module_name.rsplit(".", 1)[0]):
                continue  # that module does not exist (yet)
            raise
        cls = getattr(module, class_name, None)
        if cls is not None and dataclasses.is_dataclass(cls):
            return cls, f"{module_name}.{class_name}"
    return _PROVISIONAL[name], f"follow.config_schema.{class_name} (provisional)"


def section_classes() -> dict[str, type]:
    """Section name -> dataclass, for every section a robot config may have."""
    out: dict[str, type] = {"bus": BusConfig, "run": RunConfig}
    for name in ROBOT_SERVICES:
        out[name] = _find_section_class(name)[0]
    return out


def section_sources() -> dict[str, str]:
    """Section name -> the dataclass behind it (``follow run --check`` prints this)."""
    out = {"bus": "shared.bus.BusConfig", "run": "follow.config_schema.RunConfig"}
    for name in ROBOT_SERVICES:
        out[name] = _find_section_class(name)[1]
    return out


@dataclass
class RobotConfig:
    """A validated robot config: the sections as dataclasses, and the raw mapping the
    services read."""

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
    """Every section of ``raw`` checked against its dataclass; ConfigError names the first
    bad key (``source: section.key: ...``)."""
    classes = section_classes()
    configlib.check_sections(raw, classes, source)
    sections = {}
    for name, cls in classes.items():
        try:
            sections[name] = configlib.section(cls, raw.get(name), name)
        except ConfigError as error:
            raise ConfigError(f"{source}: {error}") from None
    return RobotConfig(raw, sections, source)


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

