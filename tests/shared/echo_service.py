"""A minimal service for the bus tests: republishes every valid pose it receives."""
from shared.messages import PoseMeasurement
from shared.runner import run_service


async def main(ctx):
    out = ctx.bus.publisher(ctx.keys.root + "/test/out")

    def on_pose(msg: PoseMeasurement) -> None:
        ctx.count("echoed")
        out.put(msg)

    ctx.bus.subscribe(ctx.keys.root + "/test/in", PoseMeasurement, on_pose)
    await ctx.stop.wait()


if __name__ == "__main__":
    raise SystemExit(run_service("echo", main))
