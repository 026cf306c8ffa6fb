"""Stand-in services for the reliability tests. Each runs under the real runner, so it holds the
liveliness token of the service it stands in for, and publishes at 20 Hz:
``STANDIN=controller``: 0.3 m/s forward on cmd_vel; ``STANDIN=perception``: a target detected
1.5 m ahead on perception/pose."""
import asyncio
import os

from shared.messages import PoseMeasurement, VelocityCommand, header
from shared.runner import run_service

ROLE = os.environ.get("STANDIN", "controller")


def _message(seq: int):
    if ROLE == "controller":
        return VelocityCommand(header(0), v_m_s=0.3, omega_rad_s=0.0, reason="track", law="test")
    return PoseMeasurement(header(0), detected=True, tx=0.0, ty=0.0, tz=1.5, weight=0.5, inliers=50, matches=80,
                           frame_seq=seq, matcher="test")


async def main(ctx):
    pub = ctx.bus.publisher(ctx.keys.cmd_vel if ROLE == "controller" else ctx.keys.pose)
    seq = 0
    while not ctx.stop.is_set():
        seq += 1
        pub.put(_message(seq))
        try:
            await asyncio.wait_for(ctx.stop.wait(), 0.05)
        except asyncio.TimeoutError:
            pass


if __name__ == "__main__":
    raise SystemExit(run_service(ROLE, main))
