"""The latency definitions of the sim summary (follow/sim_metrics.py)."""
from follow import sim_metrics


def test_first_command_per_frame():
    # frame captured at 0.0 acted on at 0.05 and re-issued at 0.10; frame at 0.05 acted on at 0.09
    commands = [(0.05, 0.0), (0.09, 0.05), (0.10, 0.0), (0.15, 0.05)]
    latencies = sorted(round(x, 6) for x in sim_metrics.first_command_latencies(commands))
    assert latencies == [0.04, 0.05]
    assert sim_metrics.percentiles_ms([])["p50"] is None
