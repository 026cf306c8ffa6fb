"""The whole-robot config: the example validates; bad keys, types, sections and files are
refused with one line that names the key (`follow run` with real services:
test_run_robot.py)."""
import json
import math
from pathlib import Path

import pytest

from follow import config_schema
from shared.config import ConfigError

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "deploy" / "config" / "robot.toml"


def test_example_robot_config_is_valid_against_the_services_schemas():
    cfg = config_schema.load(EXAMPLE)
    assert cfg.bus.robot == "p3at"
    assert cfg.bus.multicast_scouting is False
    assert all(e.startswith("tcp/127.0.0.1:") for e in cfg.bus.connect + cfg.bus.listen)
    assert cfg.run.services == list(config_schema.ROBOT_SERVICES)
    for name in config_schema.ROBOT_SERVICES:  # each section is the class its service reads
        module, cls = config_schema.SECTION_CLASSES[name]
        assert type(cfg.sections[name]).__name__ == cls and type(cfg.sections[name]).__module__ == module
    assert cfg.sections["capture"].source == "camera"
    assert cfg.sections["controller"].gains.k1 == -1.5
    assert cfg.sections["hardware"].limits.v_max_m_s == 0.7
    # On this machine the serial devices and calibration files do not exist: named, key first.
    problems = config_schema.missing_files(cfg)
    assert "hardware.pioneer_port: no such device: /dev/ttyUSB0" in problems
    assert any(p.startswith("perception.template: file not found") for p in problems)


@pytest.mark.parametrize("toml, key", [
    ("[controller]\nlaw = 'hybrid'\nspeed = 3\n", "controller: unknown key(s) speed"),
    ("[controller.gains]\nk1 = 'fast'\n", "controller.gains.k1: expected a number"),
    ("[hardware]\nwatchdog_s = true\n", "hardware.watchdog_s: expected a number"),
    ("[hardware.limits]\nv_max_m_s = 1\nmax_w = 2\n", "hardware.limits: unknown key(s) max_w"),
    ("[bus]\nconnect = 'tcp/127.0.0.1:7447'\n", "bus.connect: expected a list"),
    ("[run]\nservices = ['hardware', 'navigator']\n", "run: services: unknown service(s) navigator"),
    ("[camera]\nfps = 10\n", "unknown section(s) camera"),
    ("[tracker]\nmodel = 3\n", "tracker.model: expected a string"),
    ("[capture]\nfps = 'fast'\n", "capture.fps: expected a number"),
    ("[perception]\ntemplate = 'x.png'\nmatcher = 'surf'\n", "perception: matcher 'surf'"),
])
def test_bad_configs_name_the_key(tmp_path, toml, key):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    with pytest.raises(ConfigError) as error:
        config_schema.load(path)
    assert key in str(error.value) and str(path) in str(error.value)


def test_follow_run_refuses_a_bad_config_with_one_line(tmp_path, follow_cli):
    path = tmp_path / "bad.toml"
    example = EXAMPLE.read_text()
    assert "\nwatchdog_s = " in example  # the typo below goes next to the real key
    path.write_text(example.replace("\nwatchdog_s = ", "\nwatchdgo_s = 1.0\nwatchdog_s = ", 1))
    proc = follow_cli("run", "--config", str(path), "--check")
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "hardware: unknown key(s) watchdgo_s" in proc.stderr
    proc = follow_cli("run", "--config", str(tmp_path / "missing.toml"))
    assert proc.returncode == 2 and "missing.toml" in proc.stderr
    proc = follow_cli("run", "--config", str(EXAMPLE), "--set", "controller.rate_hz=fast", "--check")
    assert proc.returncode == 2 and "controller.rate_hz: expected a number" in proc.stderr
    good = tmp_path / "good.toml"
    good.write_text('[run]\nservices = ["hardware", "tracker"]\n[hardware]\npioneer_port = "none"\n')
    proc = follow_cli("run", "--config", str(good), "--check", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.splitlines()[-1])
    assert result["valid"] is True and result["sections"]["hardware"]["pioneer_port"] == "none"


def test_follow_run_checks_the_hub_zenoh_file_against_the_bus(tmp_path, follow_cli):
    path = tmp_path / "robot.toml"
    path.write_text(f'[bus]\nconnect = ["tcp/127.0.0.1:7555"]\n[run]\nservices = ["tracker"]\n'
                    f'hub_zenoh_config = "{REPO / "deploy" / "zenoh" / "robot.json5"}"\n')
    proc = follow_cli("run", "--config", str(path), "--check")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert "bus.connect: tcp/127.0.0.1:7555 is not among the listen endpoints of run.hub_zenoh_config" in proc.stderr
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    path.write_text(f'[run]\nservices = ["tracker"]\nhub_zenoh_config = "{bad}"\n')
    proc = follow_cli("run", "--config", str(path), "--check")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "not a Zenoh config" in proc.stderr


def test_the_hub_alone_starts_when_a_service_lacks_its_files(tmp_path, follow_cli, hub_endpoint):
    """The follow-bus unit must come up (monitoring works) while, say, the template is missing."""
    path = tmp_path / "robot.toml"
    path.write_text(f'[bus]\nconnect = ["{hub_endpoint}"]\n[perception]\ntemplate = "{tmp_path / "missing.png"}"\n')
    proc = follow_cli("run", "--config", str(path), "--check")
    assert proc.returncode == 2 and "perception.template: file not found" in proc.stderr
    proc = follow_cli("run", "--config", str(path), "--hub-only", "--duration", "0.5", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.splitlines()[-1])["hub"] == [hub_endpoint]


@pytest.fixture
def files(tmp_path):
    """A real 1280x720 video, a folder of images, a real template, and wrong files in their places."""
    import cv2
    import numpy as np

    from services.capture.render import fronto_parallel_template

    writer = cv2.VideoWriter(str(tmp_path / "hd.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, (1280, 720))
    for i in range(3):
        writer.write(np.full((720, 1280, 3), 50 * i, np.uint8))
    writer.release()
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "0.png"), np.zeros((480, 640, 3), np.uint8))
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "readme.txt").write_text("no images here")
    cv2.imwrite(str(tmp_path / "template.png"), fronto_parallel_template(1.5).image)
    (tmp_path / "template.txt").write_text("this is text, not a picture")
    (tmp_path / "not-a-video.mp4").write_text("this is text, not a video")
    (tmp_path / "camera.json").write_text("{not json")
    return tmp_path


@pytest.mark.parametrize("overrides, expected", [
    (["capture.source=video", "capture.path=nothere.mp4"], "capture.path: video 'nothere.mp4': no such file"),
    (["capture.source=video", "capture.path={d}/not-a-video.mp4"], "capture.path: video '{d}/not-a-video.mp4': OpenCV cannot decode it"),
    (["capture.source=images", "capture.path={d}/notes"], "capture.path: images '{d}/notes': no image files"),
    (["capture.source=video", "capture.path={d}/hd.avi", "capture.width=640", "capture.height=480"],
     "capture: configured size 640x480 differs from the source's 1280x720 (video {d}/hd.avi)"),
    (["capture.source=images", "capture.path={d}/images", "capture.camera_file={d}/camera.json"], "capture.camera_file: "),
    (["perception.template={d}/template.txt"], "perception.template: not a readable image: {d}/template.txt"),
    (["perception.template={d}/template.png", "perception.camera={d}/camera.json"], "perception.camera: "),
])
def test_check_opens_the_files_it_names(files, follow_cli, overrides, expected):
    """Issue 18.3: these passed --check and then crash-looped in `follow run`."""
    base = ["capture.source=images", f"capture.path={files}/images", f"perception.template={files}/template.png"]
    sets = [a for o in base + overrides for a in ("--set", o.format(d=files))]
    proc = follow_cli("run", "--services", "capture,perception", *sets, "--check")
    assert proc.returncode == 2, proc.stdout
    assert len(proc.stderr.strip().splitlines()) == 1 and expected.format(d=files) in proc.stderr, proc.stderr


def test_check_passes_good_files_at_the_sources_own_size(files, follow_cli):
    proc = follow_cli("run", "--services", "capture,perception", "--set", "capture.source=video",
                      "--set", f"capture.path={files}/hd.avi", "--set", f"perception.template={files}/template.png", "--check")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("defaults: valid")


def test_check_validates_the_services_option(follow_cli, tmp_path):
    proc = follow_cli("run", "--services", "hardware,percepton", "--check")
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("follow run: error: --services: unknown service(s) percepton; "
                                   "known: hardware, controller, tracker, perception, capture")
    # only the services started need their files: perception's missing template does not matter here
    proc = follow_cli("run", "--services", "tracker", "--check")
    assert proc.returncode == 0, proc.stderr
    proc = follow_cli("run", "--services", "tracker,perception", "--check")
    assert proc.returncode == 2 and "perception: template: set the template image file" in proc.stderr


def test_an_infinite_approach_angle_is_accepted_and_other_infinities_are_not(tmp_path):
    """docs/tracking-control.md: ``approach_max_rad = inf`` gives eq. 3.6.11 as printed; the one
    gain whose type admits inf. A plain float stays finite, and nan or -inf is refused there too."""
    path = tmp_path / "robot.toml"
    head = "[run]\nservices = ['controller']\n[controller.gains]\n"
    path.write_text(head + "approach_max_rad = inf\n")
    assert math.isinf(config_schema.load(path).sections["controller"].gains.approach_max_rad)
    for toml, key in [("approach_max_rad = -inf", "controller.gains.approach_max_rad"),
                      ("approach_max_rad = nan", "controller.gains.approach_max_rad"),
                      ("approach_max_rad = 0.0", "controller.gains.approach_max_rad"),
                      ("k1 = inf", "controller.gains.k1: expected a finite number")]:
        path.write_text(f"{head}{toml}\n")
        with pytest.raises(ConfigError, match=key):
            config_schema.load(path)


def _sections() -> dict:
    from services.sim.world import SimConfig
    from shared.world import WorldConfig

    return {**config_schema.section_classes(), "sim": SimConfig, "world": WorldConfig}


def _leaks(value, where: str) -> list[str]:
    """Where a section's default holds a field declaration instead of a value (a
    ``dataclasses.field`` in a msgspec Struct, or the other way round)."""
    import dataclasses

    import msgspec

    from shared import config as configlib

    if isinstance(value, (dataclasses.Field, type(msgspec.field()))):
        return [where]
    if configlib.is_section(type(value)):
        return [w for key in configlib.field_names(type(value)) for w in _leaks(getattr(value, key), f"{where}.{key}")]
    return []


@pytest.mark.parametrize("name", sorted(_sections()))
def test_every_section_default_is_plain_values_and_builds_from_what_it_writes(name):
    import msgspec

    from shared import config as configlib

    cls = _sections()[name]
    required = {"perception": {"template": "shirt.png"}}.get(name, {})  # a key with no default that validates
    default = cls(**required)
    assert _leaks(default, name) == []
    assert configlib.section(cls, required, name) == default
    assert configlib.section(cls, configlib.to_dict(default), name) == default  # what `follow config` writes reads back
    if issubclass(cls, msgspec.Struct):
        assert msgspec.structs.replace(default) == default


def test_the_converted_sections_are_msgspec_structs():
    import msgspec

    structs = {name for name, cls in _sections().items() if issubclass(cls, msgspec.Struct)}
    assert {"bus", "run", "hardware", "capture", "tracker", "sim", "controller", "perception", "world"} <= structs
