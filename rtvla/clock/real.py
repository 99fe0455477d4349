"""The real clock: uvloop, CLOCK_MONOTONIC, timerfd deadlines."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Coroutine
from typing import Any

from rtvla.clock import timerfd
from rtvla.clock.base import Clock, Timer


class _TimerFdTimer(Timer):
    def __init__(self) -> None:
        self._fd = timerfd.TimerFD()

    async def wait_until(self, deadline: float) -> None:
        if deadline <= time.monotonic():
            await asyncio.sleep(0)
            return
        await self._fd.wait_until(deadline)

    def close(self) -> None:
        self._fd.close()


class _LoopTimer(Timer):
    """Fallback where timerfd does not exist: the loop's own (1 ms) timers."""

    async def wait_until(self, deadline: float) -> None:
        await asyncio.sleep(max(0.0, deadline - time.monotonic()))


class RealClock(Clock):
    """Wall time. `now()` reads CLOCK_MONOTONIC directly: uvloop's loop.time() is cached per
    loop iteration at millisecond resolution, too coarse to measure lateness."""

    kind = "real"

    def __init__(self, use_uvloop: bool = True) -> None:
        self.use_uvloop = use_uvloop

    def now(self) -> float:
        return time.monotonic()

    def timer(self) -> Timer:
        return _TimerFdTimer() if timerfd.available() else _LoopTimer()

    async def sleep_until(self, deadline: float) -> None:
        await asyncio.sleep(max(0.0, deadline - time.monotonic()))

    def run(self, main: Callable[[], Coroutine[Any, Any, Any]]) -> Any:
        if self.use_uvloop:
            import uvloop

            return uvloop.run(main())
        return asyncio.run(main())
