"""Thesis filter vs constant-turn-rate EKF on the same simulated measurement streams.

Figures (printed with -s; docs/tracking-control.md quotes them): RMS position and heading
error of the estimate at 20 Hz control instants, over whole streams and inside gaps.
"""
import numpy as np

from services.tracker.ekf import Tracker, TrackerConfig
from tracker_streams import errors, make_stream, run_tracker

SEEDS = (0, 1, 2, 3)


DELAY_S = 0.08  # processing delay: a measurement is available this long after its capture


def held_measurement(stream):
    """Baseline: the latest raw measurement available, no filter (NaN before the first)."""
    t = np.array([s.t for s in stream.samples]) + DELAY_S
    z = np.array([(s.tx, s.tz, s.phi) for s in stream.samples])
    last = np.searchsorted(t, stream.truth_t, side="right") - 1
    out = np.where((last >= 0)[:, None], z[np.maximum(last, 0)], np.nan)
    return out


def test_ctrv_model_is_measurably_better_than_the_thesis_model():
    table = {"held": [], "thesis": [], "ctrv": []}
    gap_table = {"thesis": [], "ctrv": []}
    for seed in SEEDS:
        stream = make_stream(seed)
        table["held"].append(errors(held_measurement(stream), stream))
        for model in ("thesis", "ctrv"):
            est, statuses = run_tracker(Tracker(TrackerConfig(model=model)), stream, delay_s=DELAY_S)
            assert "predicting" in statuses  # the gaps were coasted through, not dropped
            table[model].append(errors(est, stream))
            gap_table[model].append(errors(est, stream, stream.gap))

    def mean(rows, key):
        return float(np.mean([r[key] for r in rows]))

    for name, rows in table.items():
        print(f"{name:7s} position {mean(rows, 'position_rms_m'):.3f} m  phi {mean(rows, 'phi_rms_deg'):.2f} deg")
    for name, rows in gap_table.items():
        print(f"{name:7s} in gaps: position {mean(rows, 'position_rms_m'):.3f} m  phi {mean(rows, 'phi_rms_deg'):.2f} deg")
    # the better model: at least 30 % lower error overall and in the gaps, on every axis
    for key in ("position_rms_m", "phi_rms_deg"):
        assert mean(table["ctrv"], key) < 0.7 * mean(table["thesis"], key)
        assert mean(gap_table["ctrv"], key) < 0.7 * mean(gap_table["thesis"], key)
    # and it filters: better than holding the raw measurement
    for key in ("position_rms_m", "phi_rms_deg"):
        assert mean(table["ctrv"], key) < mean(table["held"], key)
