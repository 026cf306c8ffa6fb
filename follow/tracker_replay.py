"""The tracker replayed on recorded inputs and scored against the sim's ground truth.

A closed-loop ``follow sim`` run is one draw: the robot's motion, the frames, the detections and
the outcome all move when the tracker changes, so two tracker settings compared end to end
differ by far more than the setting. Here the tracker's own inputs, as they arrived
(``perception/pose`` and ``hardware/odom``, with their arrival times), are fed to a fresh
:class:`services.tracker.service.TrackerNode` with the configuration under test, and its
estimate is taken every ``step_s`` and placed in the world from the camera's true pose, as
``follow sim``'s summary does (follow/sim_metrics.py). Every setting sees the same detections.
It is open loop: what the robot would have done differently with the other estimate is not
replayed (a prediction error shows here; whether it loses the person shows only end to end).

Scores (:func:`score`), over all steps of all replayed runs:

- ``position_error_m``: the world distance between the estimate and the person, by the time
  since the last fused measurement (``BINS``; 0-0.2 s is tracking, the rest a gap the tracker
  predicts or, past its ``lost_after_s``, coasts through); ``n``, ``median``, ``p90``;
- ``bearing_error_deg``: the same for the bearing from the camera (where the PTU aims the
  search's first look), absolute, degrees;
- ``wrong_in_gap_share``: of the steps 0.2-``lost_after_s`` s into a gap, the share where the
  estimate was nearer another person than the target (``wrong_target_s``'s rule);
- ``turn_rate_error_rad_s``: the estimate's turn rate against the person's true one (the change
  of the true walking direction across ``TURN_WINDOW_S`` either side, where the person walks at 0.3 m/s or
  more), while tracking: ``rms``, ``mean``, ``n``;
- ``counters``: the tracker's verdicts (fused, gated, reset, init, elsewhere, refused).
"""
from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from follow.sim_metrics import estimate_in_world, nearer_another, truth_series
from follow.sim_records import TruthSample
from follow.simulation.recorder import truth_sample
from services.tracker.ekf import TrackerConfig
from services.tracker.service import TrackerNode
from shared.geometry import wrap_angle
from shared.messages import MessageError, Odometry, PoseMeasurement, SimTruth, decode_any

log = logging.getLogger(__name__)

#: time since the last fused measurement (s): the bins the position error is reported by
BINS = ((0.0, 0.2), (0.2, 0.6), (0.6, 1.2), (1.2, 2.0), (2.0, 3.0), (3.0, 5.0))
#: the true walking direction is taken over this window either side, its change across the
#: two: the turn that carries a 1-2 s prediction. The sim's walkers wander at the gait's scale
#: (a realistic `straight` run: true rate rms 0.37 rad/s over 0.25 s windows, 0.25 over 0.5 s)
TURN_WINDOW_S = 0.5
MIN_WALKING_SPEED_M_S = 0.3
REPLAYED_TOPICS = ("perception/pose", "hardware/odom", "sim/truth")


class ReplayError(ValueError):
    """A recording that cannot be replayed (no poses, no truth)."""


@dataclass
class Inputs:
    """One run's tracker inputs, (arrival time, message) in arrival order, and its truth."""

    arrivals: list[tuple[float, PoseMeasurement | Odometry]]
    truth: list[TruthSample]
    name: str = ""
    refused: int = 0  # recorded payloads on the replayed topics that did not decode (skipped)


@dataclass
class Replayed:
    """The estimates of one replay, one row per step (arrays of equal length)."""

    t: np.ndarray
    status: np.ndarray  # tracking | predicting | lost
    since: np.ndarray  # s since the last fused measurement (inf: none yet)
    range_m: np.ndarray
    bearing_rad: np.ndarray
    omega_rad_s: np.ndarray
    counters: dict


def replay(inputs: Inputs, config: TrackerConfig, step_s: float = 0.05) -> Replayed:
    """Feed ``inputs`` to a fresh tracker (``config``) in arrival order; its estimate every
    ``step_s`` from the first pose's arrival to the last input's."""
    arrivals = sorted(inputs.arrivals, key=lambda a: a[0])
    first_pose = next((t for t, m in arrivals if isinstance(m, PoseMeasurement)), None)
    if first_pose is None:
        raise ReplayError(f"{inputs.name or 'recording'}: no perception/pose messages to replay")
    node = TrackerNode(config)
    times = np.arange(first_pose, arrivals[-1][0], step_s)
    rows = []
    i = 0
    for t in times:
        while i < len(arrivals) and arrivals[i][0] <= t:
            at, msg = arrivals[i]
            if isinstance(msg, PoseMeasurement):
                node.on_pose(msg, at)
            else:
                node.on_odom(msg)
            i += 1
        est = node.tracker.estimate(float(t))
        has_pose = est.status != "lost" or est.coasted
        rows.append((est.status, est.since_measurement_s, math.hypot(est.tx, est.tz) if has_pose else math.nan,
                     math.atan2(-est.tx, est.tz) if has_pose else math.nan, est.omega))
    counters = {k: int(v) for k, v in node.counters.items() if k.startswith("samples_")}
    status, since, range_m, bearing, omega = (np.array(column) for column in (list(zip(*rows)) or [()] * 5))
    return Replayed(times, status, since, range_m, bearing, omega, counters)


def true_turn_rate(truth, times: np.ndarray, window_s: float = TURN_WINDOW_S) -> tuple[np.ndarray, np.ndarray]:
    """The person's true walking speed and turn rate at ``times``: the direction of the true
    displacement over [t - w, t] and [t, t + w] (w = ``window_s``), and its change over w."""
    def position(t):
        return np.interp(t, truth.t, truth.person_x), np.interp(t, truth.t, truth.person_y)
    x0, y0 = position(times - window_s)
    x1, y1 = position(times)
    x2, y2 = position(times + window_s)
    before, after = np.arctan2(y1 - y0, x1 - x0), np.arctan2(y2 - y1, x2 - x1)
    speed = np.hypot(x2 - x0, y2 - y0) / (2.0 * window_s)
    return speed, wrap_angle(after - before) / window_s


def errors(replayed: Replayed, truth_rows: Sequence[TruthSample]) -> dict[str, np.ndarray]:
    """Per step of ``replayed`` within the truth's time span: the world position error (m),
    nearer another person (bool), the turn-rate error (rad/s; nan where the person walks
    slower than ``MIN_WALKING_SPEED_M_S``), the absolute bearing error (deg), with the step's status and time since measurement."""
    if len(truth_rows) < 2:
        raise ReplayError("fewer than two sim/truth samples: a replay is scored against the sim's ground truth")
    truth = truth_series(truth_rows)
    r = replayed
    keep = (r.t >= truth.t[0]) & (r.t <= truth.t[-1]) & np.isfinite(r.range_m)
    t = r.t[keep]
    est_x, est_y = estimate_in_world(truth, t, r.range_m[keep], r.bearing_rad[keep])
    at = truth.at(t)
    k = np.clip(np.searchsorted(truth.t, t, side="right") - 1, 0, len(truth_rows) - 1)
    wrong = nearer_another(est_x, est_y, at["person_x"], at["person_y"], [truth_rows[i].people for i in k])
    speed, omega = true_turn_rate(truth, t)
    turn_error = np.where(speed >= MIN_WALKING_SPEED_M_S, r.omega_rad_s[keep] - omega, np.nan)
    bearing = np.degrees(np.abs(wrap_angle(r.bearing_rad[keep] - truth.relative(t)["bearing"])))
    return {"position": np.hypot(est_x - at["person_x"], est_y - at["person_y"]), "bearing": bearing, "wrong": wrong,
            "turn": turn_error, "status": r.status[keep], "since": r.since[keep]}


def score(per_run: Iterable[dict[str, np.ndarray]], lost_after_s: float, counters: Iterable[dict] = ()) -> dict:
    """The scores of the module docstring over the steps of every run's :func:`errors`."""
    runs = list(per_run)
    if not runs:
        raise ReplayError("nothing replayed")
    cat = {key: np.concatenate([e[key] for e in runs]) for key in runs[0]}
    def by_gap(values):
        out = {}
        for lo, hi in BINS:
            e = values[(cat["since"] >= lo) & (cat["since"] < hi)]
            out[f"{lo:g}-{hi:g}"] = ({"n": int(e.size), "median": round(float(np.median(e)), 3),
                                      "p90": round(float(np.percentile(e, 90)), 3)} if e.size else {"n": 0})
        return out
    in_gap = (cat["since"] >= 0.2) & (cat["since"] < lost_after_s)
    turn = cat["turn"][(cat["status"] == "tracking") & np.isfinite(cat["turn"])]
    total = sum((Counter(c) for c in counters), Counter())
    return {
        "runs": len(runs),
        "position_error_m": by_gap(cat["position"]),
        "bearing_error_deg": by_gap(cat["bearing"]),
        "wrong_in_gap_share": round(float(cat["wrong"][in_gap].mean()), 4) if in_gap.any() else None,
        "turn_rate_error_rad_s": ({"rms": round(float(np.sqrt(np.mean(turn**2))), 3), "mean": round(float(turn.mean()), 3),
                                   "n": int(turn.size)} if turn.size else None),
        "counters": dict(total),
    }


def read_inputs(path: str | Path) -> Inputs:
    """The tracker's inputs and the truth from an MCAP recording (shared/recording.py: ``follow
    sim --record``, or ``follow record --keys perception/pose hardware/odom sim/truth`` beside a
    run), with the recorder's log time as the arrival time; any robot name. Only those keys are
    read (a `follow sim --record` file is mostly camera frames), as capture's MCAP source does."""
    from shared.recording import info, read

    keys = [k for k in info(path).counts if k.split("/", 2)[-1] in REPLAYED_TOPICS]  # follow/<robot>/<topic>
    arrivals: list[tuple[float, PoseMeasurement | Odometry]] = []
    truth: list[TruthSample] = []
    refused = 0
    for rec in read(path, keys):
        try:
            msg = decode_any(rec.payload)
        except MessageError as error:  # a malformed payload was recorded as it crossed the bus
            refused += 1
            if refused == 1:
                log.warning("%s: skipping undecodable %s payloads (%s)", path, rec.key, error)
            continue
        if isinstance(msg, SimTruth):
            truth.append(truth_sample(msg))
        elif isinstance(msg, (PoseMeasurement, Odometry)):
            arrivals.append((rec.log_time_ns / 1e9, msg))
    return Inputs(arrivals, truth, str(path), refused)
