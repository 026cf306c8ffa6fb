"""The files a sim run's services read: the camera calibration, the enrolled template and
the TOML config (plus a portable config beside a recording, for ``follow replay --only``)."""
from __future__ import annotations

import json
from pathlib import Path

from follow.sim_world import world_files


def write_run_files(opts, run_dir: Path) -> Path:
    """Camera file, enrolled template and the TOML config every service reads (its path)."""
    from shared.camera import sim_camera

    camera = sim_camera()
    camera.save(run_dir / "camera.json")
    files = world_files(opts.world, run_dir, opts.desired_range_m, opts.seed, opts.matcher)  # EnrolError: the caller's
    links = {"pioneer": str(run_dir / "pioneer.pty"), "ptu": str(run_dir / "ptu.pty")}
    config = {
        "sim": {"scenario": opts.scenario, "speed_m_s": opts.speed_m_s, "seed": opts.seed,
                "pioneer_link": links["pioneer"], "ptu_link": links["ptu"],
                "start_distance_m": opts.desired_range_m, "pioneer_watchdog_s": opts.pioneer_watchdog_s},
        "hardware": {"pioneer_port": links["pioneer"], "ptu_port": links["ptu"]},
        "capture": {"source": "sim", "fps": opts.fps, "camera_file": str(run_dir / "camera.json"), "seed": opts.seed},
        "perception": {"matcher": opts.matcher, "template": str(files.template),
                       "template_width_m": files.template_width_m, "camera": str(files.perception_camera)},
        "world": files.table,
        "tracker": {},
        "controller": {"law": opts.controller, "desired_range_m": opts.desired_range_m},
    }
    path = run_dir / "config.toml"
    path.write_text(_to_toml(config))
    if opts.record is not None:
        # Beside the recording, a config that needs no run files, for `follow replay --only`.
        portable = {"tracker": config["tracker"], "controller": config["controller"], "perception": {**config["perception"], "template": f"sim:{opts.desired_range_m}", "camera": "sim"},
                    "capture": {k: v for k, v in config["capture"].items() if k != "camera_file"}}
        Path(opts.record).with_suffix(".toml").write_text(_to_toml(portable))
    return path


def _to_toml(config: dict) -> str:
    lines = []
    for section, values in config.items():
        lines.append(f"[{section}]")
        for key, value in values.items():
            lines.append(f"{key} = {json.dumps(value)}")
        lines.append("")
    return "\n".join(lines)
