"""capture's wait for the next truth (services/capture/service.py): it ends when a truth arrives
(set from the bus's thread), when the service stops, or after its bound, whichever comes first."""
import asyncio
import threading
import time

from services.capture.service import _wait_for_event


class Ctx:
    def __init__(self):
        self.stop = asyncio.Event()


def test_a_truth_arriving_on_another_thread_ends_the_wait():
    async def main():
        ctx, arrived = Ctx(), asyncio.Event()
        loop = asyncio.get_running_loop()
        threading.Thread(target=lambda: loop.call_soon_threadsafe(arrived.set)).start()
        await _wait_for_event(ctx, arrived, 60.0)
        return arrived.is_set()

    assert asyncio.run(main())


def test_stopping_ends_the_wait():
    async def main():
        ctx, arrived = Ctx(), asyncio.Event()
        asyncio.get_running_loop().call_soon(ctx.stop.set)
        await _wait_for_event(ctx, arrived, 60.0)
        return ctx.stop.is_set(), arrived.is_set()

    assert asyncio.run(main()) == (True, False)


def test_no_truth_ends_the_wait_at_its_bound_and_leaves_no_task_behind():
    async def main():
        ctx, arrived = Ctx(), asyncio.Event()
        start = time.monotonic()
        await _wait_for_event(ctx, arrived, 0.05)
        waited = time.monotonic() - start
        await asyncio.sleep(0)  # let the cancelled waiters finish
        others = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
        return waited, others

    waited, others = asyncio.run(main())
    assert waited >= 0.04 and others == []  # it waited (not returned at once), and cleaned up
