"""A deterministic virtual clock: time advances only when every task waits.

The loop is asyncio's own selector loop with two changes: `time()` returns virtual time, and
when nothing is ready the selector jumps virtual time to the next timer instead of sleeping.
Real sockets still work (they are polled without blocking), so the status server answers
during a virtual run. Model compute must run inline (no executor threads): its latency is
modelled and slept in virtual time.
"""

from __future__ import annotations

import asyncio
import selectors
from collections.abc import Callable, Coroutine
from typing import Any

from rtvla.clock.base import Clock, Timer


class _VirtualSelector(selectors.BaseSelector):
    def __init__(self) -> None:
        self._real = selectors.DefaultSelector()
        self.loop: VirtualEventLoop | None = None

    def register(self, fileobj, events, data=None):
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj):
        return self._real.unregister(fileobj)

    def modify(self, fileobj, events, data=None):
        return self._real.modify(fileobj, events, data)

    def get_map(self):
        return self._real.get_map()

    def close(self) -> None:
        self._real.close()

    def select(self, timeout=None):
        events = self._real.select(0)
        if events or timeout == 0:
            return events
        if timeout is None:
            # Nothing scheduled at all: only real I/O can wake us.
            return self._real.select(None)
        assert self.loop is not None
        self.loop.advance_to_next_timer(timeout)
        return []


class VirtualEventLoop(asyncio.SelectorEventLoop):
    def __init__(self, start: float = 0.0) -> None:
        selector = _VirtualSelector()
        super().__init__(selector)
        selector.loop = self
        self._virtual_now = float(start)

    def time(self) -> float:
        return self._virtual_now

    def advance_to_next_timer(self, timeout: float) -> None:
        scheduled = self._scheduled  # the loop's timer heap
        target = scheduled[0].when() if scheduled else self._virtual_now + timeout
        self._virtual_now = max(self._virtual_now, target)

    def run_in_executor(self, executor, func, *args):
        raise RuntimeError(
            "the virtual clock runs model compute inline; an executor would let virtual time "
            "race ahead of the work"
        )


class _VirtualTimer(Timer):
    async def wait_until(self, deadline: float) -> None:
        loop = asyncio.get_running_loop()
        if deadline <= loop.time():
            await asyncio.sleep(0)
            return
        fut = loop.create_future()
        handle = loop.call_at(deadline, _resolve, fut)
        try:
            await fut
        finally:
            handle.cancel()


def _resolve(fut: asyncio.Future) -> None:
    if not fut.done():
        fut.set_result(None)


class VirtualClock(Clock):
    kind = "virtual"

    def __init__(self, start: float = 0.0) -> None:
        self.start = start
        self._loop: VirtualEventLoop | None = None

    @property
    def deterministic(self) -> bool:
        return True

    def now(self) -> float:
        if self._loop is None:
            return self.start
        return self._loop.time()

    def timer(self) -> Timer:
        return _VirtualTimer()

    async def sleep_until(self, deadline: float) -> None:
        await _VirtualTimer().wait_until(deadline)

    def run(self, main: Callable[[], Coroutine[Any, Any, Any]]) -> Any:
        loop = VirtualEventLoop(self.start)
        self._loop = loop
        try:
            asyncio.set_event_loop(loop)
            return loop.run_until_complete(main())
        finally:
            try:
                _cancel_all(loop)
                loop.run_until_complete(loop.shutdown_asyncgens())
            finally:
                asyncio.set_event_loop(None)
                loop.close()


def _cancel_all(loop: asyncio.AbstractEventLoop) -> None:
    tasks = [t for t in asyncio.all_tasks(loop) if not t.done()]
    for task in tasks:
        task.cancel()
    if tasks:
        loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))
