"""The files a sim run's services read: the camera calibration, the enrolled template and
the TOML config (plus a portable config beside a recording, for ``follow replay --only``)."""
from __future__ import annotations

from pathlib import Path

from follow.sim_world import world_files
from shared.config import dump_toml, to_dict
from shared.platform import DESIGN_LIMITS


def write_run_files(opts, run_dir: Path) -> Path:
    """Camera file, enrolled template and the TOML config every service reads (its path)."""
    files = world_files(opts.world, run_dir, opts.desired_range_m, opts.seed, opts.matcher)  # EnrolError: the caller's
    # The code's default speed limits are the robot's safe ones (0.7 m/s); the scenarios walk
    # at 1-1.5 m/s, so the sim declares the thesis's design maxima (2 m/s, pi/2 rad/s).
    limits = to_dict(DESIGN_LIMITS)
    links = {"pioneer": str(run_dir / "pioneer.pty"), "ptu": str(run_dir / "ptu.pty")}
    config = {
        "sim": {"scenario": opts.scenario, "speed_m_s": opts.speed_m_s, "seed": opts.seed,
                "pioneer_link": links["pioneer"], "ptu_link": links["ptu"],
                "start_distance_m": opts.desired_range_m, "pioneer_watchdog_s": opts.pioneer_watchdog_s},
        "hardware": {"pioneer_port": links["pioneer"], "ptu_port": links["ptu"], "limits": limits},
        "capture": {"source": "sim", "fps": opts.fps, "camera_file": str(run_dir / "camera.json"), "seed": opts.seed},
        "perception": {"matcher": opts.matcher, "template": str(files.template),
                       "template_width_m": files.template_width_m, "camera": str(files.perception_camera)},
        "world": files.table,
        "tracker": {},
        "controller": {"law": opts.controller, "desired_range_m": opts.desired_range_m, "limits": limits},
    }
    path = run_dir / "config.toml"
    path.write_text(dump_toml(config))
    if opts.record is not None:
        # Beside the recording, a config that needs no run files, for `follow replay --only`.
        portable = {"tracker": config["tracker"], "controller": config["controller"], "perception": {**config["perception"], "template": f"sim:{opts.desired_range_m}", "camera": "sim"},
                    "capture": {k: v for k, v in config["capture"].items() if k != "camera_file"}}
        Path(opts.record).with_suffix(".toml").write_text(dump_toml(portable))
    return path

