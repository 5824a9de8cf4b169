"""The guard on viser's message wake-up: off-loop ``set()`` never touches the loop's waiters."""

from __future__ import annotations

import asyncio
import threading
from collections import deque

import pytest

from uuv_dash.dashboard.loop_safe import LoopSafeEvent, install


class LoopThread:
    """An event loop running in its own thread, as viser's server runs it."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

    def run(self, coro: object, timeout: float = 60.0) -> object:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)  # type: ignore[arg-type]

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5.0)
        self.loop.close()


class OwnedWaiters(deque):  # type: ignore[type-arg]
    """An event's waiter deque that records iteration from any thread but the loop's."""

    def __init__(self, owner: int) -> None:
        super().__init__()
        self.owner, self.foreign = owner, 0

    def __iter__(self):  # type: ignore[no-untyped-def]
        if threading.get_ident() != self.owner:
            self.foreign += 1
        return super().__iter__()


@pytest.fixture
def loop_thread():  # type: ignore[no-untyped-def]
    lt = LoopThread()
    yield lt
    lt.close()


def _parked_waiter(lt: LoopThread, event: asyncio.Event) -> tuple[OwnedWaiters, object]:
    """Give ``event`` a recording waiter deque and one task waiting on it; return both."""
    waiters = OwnedWaiters(lt.thread.ident or 0)

    async def setup() -> object:
        event._waiters = waiters  # type: ignore[attr-defined]
        task = asyncio.ensure_future(event.wait())
        await asyncio.sleep(0)  # let it park
        return task

    task = lt.run(setup())
    assert len(waiters) == 1
    return waiters, task


def test_plain_event_set_iterates_waiters_off_loop(loop_thread: LoopThread) -> None:
    # The hazard itself: asyncio.Event.set() from another thread walks the loop's waiters.
    event = asyncio.Event()
    waiters, _ = _parked_waiter(loop_thread, event)
    event.set()
    assert waiters.foreign == 1


def test_loop_safe_event_defers_off_loop_set(loop_thread: LoopThread) -> None:
    event = LoopSafeEvent(loop_thread.loop)
    waiters, task = _parked_waiter(loop_thread, event)
    event.set()
    future = asyncio.run_coroutine_threadsafe(asyncio.wait_for(task, 60.0), loop_thread.loop)
    assert future.result(5.0) is True  # the waiter was woken, on the loop
    assert waiters.foreign == 0
    assert event.is_set()


def test_loop_safe_event_sets_at_once_on_loop(loop_thread: LoopThread) -> None:
    event = LoopSafeEvent(loop_thread.loop)

    async def set_and_read() -> bool:
        event.set()
        return event.is_set()  # synchronous on the loop thread, as asyncio.Event

    assert loop_thread.run(set_and_read()) is True


def test_loop_safe_event_after_loop_closed() -> None:
    lt = LoopThread()
    event = LoopSafeEvent(lt.loop)
    lt.close()
    event.set()  # no error: a closed loop has no waiters
    assert event.is_set()


def test_many_threads_setting_wake_every_round(loop_thread: LoopThread) -> None:
    # Liveness under contention: a waiter that clears and waits again is woken each round
    # while four threads set the event as fast as they can.
    event = LoopSafeEvent(loop_thread.loop)
    waiters = OwnedWaiters(loop_thread.thread.ident or 0)
    stop = threading.Event()

    async def consume(rounds: int) -> int:
        event._waiters = waiters  # type: ignore[attr-defined]
        for _ in range(rounds):
            await asyncio.wait_for(event.wait(), 60.0)
            event.clear()
        return rounds

    def hammer() -> None:
        while not stop.is_set():
            event.set()

    threads = [threading.Thread(target=hammer) for _ in range(4)]
    for t in threads:
        t.start()
    try:
        # Each round's own 60 s wait is the liveness check (a lost wake-up fails the first round
        # it happens in); the whole may take long when the machine is starved: 2.6 s on a quiet
        # machine, 322 s in one CI rehearsal beside busy loops at a load average near 40.
        assert loop_thread.run(consume(500), timeout=3600.0) == 500
    finally:
        stop.set()
        for t in threads:
            t.join(5.0)
    assert waiters.foreign == 0


def test_viser_buffers_get_the_loop_safe_event() -> None:
    import viser

    assert install() and install()  # idempotent
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        buffer = server._websock_server._broadcast_buffer  # type: ignore[attr-defined]
        assert isinstance(buffer.message_event, LoopSafeEvent)
        assert buffer.message_event._owner is buffer.event_loop
        server.gui.add_markdown("pushed from the test thread")  # goes through push()
    finally:
        server.stop()
