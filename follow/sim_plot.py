"""The PNG of a simulation run: the person's and the robot's paths, and the errors over time
(in the manner of thesis figures 4.15/4.16/4.18)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_run(opts, recorder, start: float, summary: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from follow import sim_metrics
    from shared.geometry import camera_pose

    truth = np.array([t[:11] for t in recorder.truth if t[0] >= start]) if recorder.truth else np.zeros((0, 11))
    fig = plt.figure(figsize=(12, 7), constrained_layout=True)
    grid = fig.add_gridspec(3, 2, width_ratios=[1.1, 1])
    ax_path = fig.add_subplot(grid[:, 0])
    if truth.size:
        ax_path.plot(truth[:, 1], truth[:, 2], "-", color="tab:blue", label="person")
        ax_path.plot(truth[:, 4], truth[:, 5], "-", color="tab:orange", label="robot")
        ax_path.plot(truth[0, 1], truth[0, 2], "o", color="tab:blue")
        ax_path.plot(truth[0, 4], truth[0, 5], "o", color="tab:orange")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_xlabel("x (m)")
    ax_path.set_ylabel("y (m)")
    ax_path.grid(True, alpha=0.3)
    ax_path.legend(loc="best")
    ax_path.set_title(f"{opts.scenario} at {opts.speed_m_s} m/s, {opts.controller}, {opts.matcher}")

    axes = [fig.add_subplot(grid[i, 1]) for i in range(3)]
    if truth.shape[0] >= 2:
        cams = np.array([camera_pose(r[4], r[5], r[6], r[7], r[8])[:3, 3] for r in truth])
        tr = sim_metrics.Truth(truth[:, 0], truth[:, 1], truth[:, 2], truth[:, 3], cams[:, 0], cams[:, 1], truth[:, 6], truth[:, 7])
        rel = tr.relative(truth[:, 0])
        t = truth[:, 0] - start
        axes[0].plot(t, rel["range"], color="black", label="true range")
        axes[0].axhline(opts.desired_range_m, color="grey", ls="--", label="desired")
        states = [s for s in recorder.states if s[0] >= start and s[2] != "lost"]
        if states:
            s = np.array([(x[0], x[3], x[4], x[5], x[6]) for x in states], dtype=float)
            axes[0].plot(s[:, 0] - start, np.hypot(s[:, 1], s[:, 2]), ".", ms=2, color="tab:green", label="tracker")
            axes[1].plot(s[:, 0] - start, np.degrees(s[:, 4]), ".", ms=2, color="tab:green", label="tracker")
        axes[1].plot(t, np.degrees(rel["bearing"]), color="black", label="true bearing")
        cmds = np.array([(c[0], c[2], c[3]) for c in recorder.commands if c[0] >= start]) if recorder.commands else np.zeros((0, 3))
        if cmds.size:
            axes[2].plot(cmds[:, 0] - start, cmds[:, 1], color="tab:orange", label="v (m/s)")
            axes[2].plot(cmds[:, 0] - start, cmds[:, 2], color="tab:purple", label="omega (rad/s)")
        lost = [p[0] - start for p in recorder.poses if p[0] >= start and not p[2]]
        if lost:
            axes[2].plot(lost, np.zeros(len(lost)), "|", color="red", ms=8, label="no detection")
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
