"""`follow bench codec`: what one strict decode (and encode) of each bus message costs, hot and cold.

Cold is how the pipeline meets the codec: at 30 Hz a service sleeps between messages and
this VM's caches are gone by the time it wakes (docs/bus.md, "What a frame costs now").
So each cold sample is one call after a 33 ms sleep and a 900 KB copy, the procedure the
figures in docs/bus.md were taken with; hot is the same call in a tight loop. Figures are
µs, p50 (and p95 for cold) over ``--samples`` calls per message. The messages carry
realistic values (a detected pose, a tracking state, a status with ten counters, a
640x480 frame sent whole). Only the messages' public ``encode``/``decode`` are used, so
the same file measures an older tree too (``PYTHONPATH=<old tree> python
follow/commands/bench_codec.py``).
"""
from __future__ import annotations

import time

import numpy as np

from follow.commands.common import CliError, emit_json, progress

PAUSE_S = 1 / 30  # one frame period at 30 Hz
COPY_BYTES = 921_600  # one 640x480 BGR frame: what a service touches between two messages


def sample_messages() -> dict:
    """One realistic message of each type, by its ``TYPE`` (of a type added since without a
    sample here: its defaults, if they are a valid message)."""
    from shared import messages as m

    h = m.Header(41, 1_797_000_000.25, 1_797_000_000.21)
    image = np.random.default_rng(0).integers(0, 256, (480, 640, 3), dtype=np.uint8)
    msgs = [
        m.PoseMeasurement(h, detected=True, tx=0.12, ty=-0.31, tz=1.52, roll=0.01, pitch=-0.02, yaw=0.2,
                          certainty=0.61, weight=0.83, inliers=61, matches=92, roi=[180, 90, 260, 300],
                          centroid=[318.5, 241.2], pan_error_rad=0.03, tilt_error_rad=-0.01, frame_pan_rad=0.1,
                          frame_seq=40, matcher="sift", processing_ms=38.5),
        m.TrackerState(h, status="tracking", tx=0.1, tz=1.5, phi=0.2, covariance=[0.01, 0, 0, 0, 0.02, 0, 0, 0, 0.03],
                       bearing_rad=-0.066, vx=0.05, vz=0.9, omega_rad_s=0.1, since_measurement_s=0.05, model="ctrv"),
        m.VelocityCommand(h, v_m_s=0.62, omega_rad_s=-0.11, reason="track", law="hybrid"),
        m.PtuCommand(h, pan_rad=0.21, tilt_rad=-0.05),
        m.Odometry(h, x_m=3.2, y_m=-0.4, theta_rad=0.3, v_m_s=0.6, omega_rad_s=0.1, left_m_s=0.58, right_m_s=0.62),
        m.PlatformStatus(h, connected=True, battery_v=12.6, motors_enabled=True),
        m.PtuState(h, connected=True, pan_rad=0.2, tilt_rad=-0.05),
        m.Sonar(h, max_range_m=5.0, ranges_m=[5.0] * 12 + [1.2, 0.8, 2.5, 5.0], ages_s=[0.04 * i for i in range(16)],
                x_m=[0.1] * 16, y_m=[0.0] * 16, heading_rad=[0.1 * i for i in range(16)]),
        m.SimTruth(h, t_s=12.0, person_x_m=4.0, person_y_m=0.5, robot_x_m=2.5, pan_rad=0.2, person_speed_m_s=1.0),
        m.SimControl(h, command="serial-noise", duration_s=2.0),
        m.FollowerState(h, state="searching", since=1_796_999_998.5, bearing_rad=0.9, pan_target_rad=0.6),
        m.ServiceStatus(h, service="perception", pid=4242, uptime_s=12.5, counters={f"c{i}": float(i) for i in range(10)}),
        m.Frame.from_image(image, h, pan_rad=0.1, source="sim"),
    ]
    out = {msg.TYPE: msg for msg in msgs}
    for cls in m.ALL_MESSAGES:  # a message added since: its defaults, when they make a valid one
        if cls.TYPE not in out:
            try:
                cls(h).encode()
                out[cls.TYPE] = cls(h)
            except m.MessageError:
                pass
    return out


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def measure(call, samples: int, cold: bool) -> list[float]:
    """µs of ``call()``, once per sample; ``cold``: after a 33 ms sleep and a 900 KB copy each time."""
    src, dst = bytearray(COPY_BYTES), bytearray(COPY_BYTES)
    out = []
    for _ in range(samples):
        if cold:
            time.sleep(PAUSE_S)
            dst[:] = src
        start = time.perf_counter_ns()
        call()
        out.append((time.perf_counter_ns() - start) / 1e3)
    return out


def bench(msg, samples: int) -> dict:
    payload = msg.encode()
    decode = type(msg).decode
    result = {"bytes": len(payload)}
    for what, call in (("decode", lambda: decode(payload)), ("encode", msg.encode)):
        measure(call, 20, cold=False)  # warm up
        hot = measure(call, samples, cold=False)
        cold = measure(call, samples, cold=True)
        result[what] = {"hot_p50": round(_percentile(hot, 50), 1), "cold_p50": round(_percentile(cold, 50), 1),
                        "cold_p95": round(_percentile(cold, 95), 1)}
    return result


def add_arguments(parser) -> None:
    parser.add_argument("--samples", type=int, default=150, help="calls per message and variant (cold: 33 ms each)")
    parser.add_argument("--only", nargs="+", help="message types (pose, state, cmd_vel, frame, ...)")
    parser.add_argument("--json", action="store_true")


def run(args) -> int:
    if args.samples < 10:
        raise CliError("--samples must be at least 10")
    msgs = sample_messages()
    unknown = sorted(set(args.only or ()) - set(msgs))
    if unknown:
        raise CliError(f"unknown message type(s) {', '.join(unknown)}; known: {', '.join(msgs)}")
    results = {name: bench(msgs[name], args.samples) for name in progress(args.only or list(msgs), desc="bench")}
    out = {"samples": args.samples, "pause_ms": round(PAUSE_S * 1e3, 1), "copy_bytes": COPY_BYTES, "us": results}
    if args.json:
        emit_json(out)
    else:
        print(f"{'message':15s} {'bytes':>7s}   decode hot / cold p50 / cold p95 µs   encode hot / cold p50 / cold p95 µs")
        for name, r in results.items():
            d, e = r["decode"], r["encode"]
            print(f"{name:15s} {r['bytes']:7d}   {d['hot_p50']:8.1f} / {d['cold_p50']:8.1f} / {d['cold_p95']:8.1f}"
                  f"      {e['hot_p50']:8.1f} / {e['cold_p50']:8.1f} / {e['cold_p95']:8.1f}")
    return 0


if __name__ == "__main__":  # run as a file against another tree (see the docstring)
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(parser)
    raise SystemExit(run(parser.parse_args()))
