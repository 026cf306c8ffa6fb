"""A capture-like service for the bus tests: frames of seeded noise (seed = ``source``) on
``camera/frame`` through the frame publisher, as services/capture publishes them (odd
seeds written into a loaned slot, even ones copied in by ``put``)."""
import asyncio

import numpy as np

from shared.messages import Frame, Header, now
from shared.runner import run_service

SHAPE = (120, 160, 3)


def image_for(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 255, SHAPE, dtype=np.uint8)


async def main(ctx):
    publisher = ctx.bus.publisher(ctx.keys.frame, shared_memory=True)
    seed = 0
    while not ctx.stop.is_set():
        seed += 1
        if seed % 2:  # as capture does: written straight into a loaned ring slot
            loan = publisher.loan_frame(SHAPE[1], SHAPE[0])
            loan.image[:] = image_for(seed)
            stamp = now()
            publisher.put(loan.frame(Header(0, stamp, stamp), source=str(seed)))
        else:  # an array that exists already: put copies it into the ring
            stamp = now()
            publisher.put(Frame.from_image(image_for(seed), Header(0, stamp, stamp), source=str(seed), copy=False))
        ctx.count("frames_out")
        try:
            await asyncio.wait_for(ctx.stop.wait(), 0.02)
        except asyncio.TimeoutError:
            pass


if __name__ == "__main__":
    raise SystemExit(run_service("frames", main))
