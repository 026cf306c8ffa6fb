"""The PNG of a simulation run: the person's, the robot's and the other people's paths, and the
errors over time with the occlusions marked (in the manner of thesis figures 4.15/4.16/4.18)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def other_paths(truth) -> list[np.ndarray]:
    """The other people's paths, (n, 2) each, from truth samples listing them in the same order."""
    count = max((len(t.people) for t in truth), default=0)
    paths = []
    for i in range(count):
        points = [t.people[i][:2] for t in truth if len(t.people) > i]
        paths.append(np.asarray(points, dtype=float).reshape(-1, 2))
    return paths


def plot_run(opts, recording, start: float, summary: dict, path: Path) -> None:
    """Draw ``recording`` (follow/sim_records.Recording) of the run from wall time ``start``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from follow import sim_metrics

    truth = [t for t in recording.truth if t.stamp >= start]
    fig = plt.figure(figsize=(12, 7), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=[1.1, 1])
    ax_path = fig.add_subplot(grid[:, 0])
    if truth:
        person = np.array([(t.person_x, t.person_y) for t in truth])
        robot = np.array([(t.robot_x, t.robot_y) for t in truth])
        ax_path.plot(person[:, 0], person[:, 1], "-", color="tab:blue", label="person")
        ax_path.plot(robot[:, 0], robot[:, 1], "-", color="tab:orange", label="robot")
        ax_path.plot(person[0, 0], person[0, 1], "o", color="tab:blue")
        ax_path.plot(robot[0, 0], robot[0, 1], "o", color="tab:orange")
        for k, walked in enumerate(other_paths(truth)):
            ax_path.plot(walked[:, 0], walked[:, 1], "-", color="grey", lw=0.8, alpha=0.7, label="other people" if k == 0 else None)
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_xlabel("x (m)")
    ax_path.set_ylabel("y (m)")
    ax_path.grid(True, alpha=0.3)
    ax_path.legend(loc="best")
    ax_path.set_title(f"{opts.scenario} at {opts.speed_m_s} m/s, {opts.controller}, {opts.matcher}")

    axes = [fig.add_subplot(grid[i, 1]) for i in range(3)]
    if len(truth) >= 2:
        tr = sim_metrics.truth_series(truth)
        rel = tr.relative(tr.t)
        t = tr.t - start
        axes[0].plot(t, rel["range"], color="black", label="true range")
        axes[0].axhline(opts.desired_range_m, color="grey", ls="--", label="desired")
        states = [s for s in recording.states if s.stamp >= start and s.status != "lost"]
        if states:
            s = np.array([(x.stamp, x.tx, x.tz, x.phi, x.bearing) for x in states], dtype=float)
            axes[0].plot(s[:, 0] - start, np.hypot(s[:, 1], s[:, 2]), ".", ms=2, color="tab:green", label="tracker")
            axes[1].plot(s[:, 0] - start, np.degrees(s[:, 4]), ".", ms=2, color="tab:green", label="tracker")
        axes[1].plot(t, np.degrees(rel["bearing"]), color="black", label="true bearing")
        cmds = np.array([(c.stamp, c.v, c.omega) for c in recording.commands if c.stamp >= start]).reshape(-1, 3)
        if cmds.size:
            axes[2].plot(cmds[:, 0] - start, cmds[:, 1], color="tab:orange", label="v (m/s)")
            axes[2].plot(cmds[:, 0] - start, cmds[:, 2], color="tab:purple", label="omega (rad/s)")
        lost = [p.capture_stamp - start for p in recording.poses if p.capture_stamp >= start and not p.detected]
        if lost:
            axes[2].plot(lost, np.zeros(len(lost)), "|", color="red", ms=8, label="no detection")
    for k, occlusion in enumerate(summary.get("occlusions") or []):
        t0 = occlusion["start_s"]
        for ax in axes:
            ax.axvspan(t0, t0 + occlusion["duration_s"], color="tab:red", alpha=0.15, lw=0,
                       label="target occluded" if k == 0 and ax is axes[0] else None)
    axes[0].set_ylabel("range (m)")
    axes[1].set_ylabel("bearing (deg)")
    axes[2].set_ylabel("command")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    lat = summary.get("latency_ms", {})
    def fmt(value, spec):  # a metric is None when the run never produced it
        return "n/a" if value is None else format(value, spec)

    fig.suptitle(f"{'LOST' if summary['lost'] else 'followed'}   "
                 f"range estimation rms {fmt(summary.get('range_error_rms_m'), '.3f')} m   "
                 f"following error rms {fmt(summary.get('following_error_rms_m'), '.2f')} m   "
                 f"perception {fmt(summary.get('perception_fps'), '.1f')} fps   "
                 f"latency p95 {fmt(lat.get('p95'), '.0f')} ms", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
