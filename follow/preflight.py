"""Opening the files a robot config names before anything starts (``follow run``, ``--check``).

:func:`follow.config_schema.missing_files` finds names that do not exist; this opens what
exists, through each service's own loaders, so that what a service would refuse at start
(exit 2) is refused here first, in the same words:

- ``[capture]`` with ``source`` video, images or replay: the source opens (a video OpenCV
  decodes, a folder with readable images, a recording with camera frames) and delivers the
  configured size, if one is configured; ``camera_file`` is a calibration file. A camera
  device is not opened: the running capture service may hold it.
- ``[perception]``: the pipeline builds (the template is an image with enough features,
  ``camera`` a calibration file).

Only the services that will start (``[run] services``, or ``--services``) are checked.
"""
from __future__ import annotations

from follow.config_schema import RobotConfig
from shared.config import ConfigError

#: Capture sources backed by files (``camera`` and ``sim`` are not opened here).
FILE_SOURCES = ("video", "images", "replay")


def capture_problems(section) -> list[str]:
    """Why the capture service would refuse these files at start (empty: it would not)."""
    from services.capture.service import frame_size, open_source
    from services.capture.sources import SourceError
    from shared.camera import CameraFileError, CameraModel

    problems = []
    if section.source in FILE_SOURCES:
        try:
            source = open_source(section)
        except SourceError as error:
            problems.append(f"capture.path: {error}")
        else:
            try:
                frame_size(section, source)
            except ConfigError as error:
                problems.append(str(error))
            finally:
                source.close()
    if section.camera_file:
        try:
            CameraModel.load(section.camera_file)
        except CameraFileError as error:
            problems.append(f"capture.camera_file: {error}")
    return problems


def perception_problems(section) -> list[str]:
    """Why the perception service would refuse its template or calibration at start."""
    from services.perception.service import build_perception

    try:
        build_perception(section)
    except ConfigError as error:
        return [str(error)]
    return []


CHECKS = {"capture": capture_problems, "perception": perception_problems}


def problems(cfg: RobotConfig) -> list[str]:
    """Every problem of the started services' files, ``section.key: ...`` each."""
    out = []
    for name in cfg.run.services:
        if name in CHECKS and name in cfg.sections:
            out += CHECKS[name](cfg.sections[name])
    return out
