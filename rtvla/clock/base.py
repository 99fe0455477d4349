"""The clock interface every coroutine of the agent uses for time."""

from __future__ import annotations

import abc
import asyncio
from collections.abc import Callable, Coroutine
from typing import Any


class Timer(abc.ABC):
    """A reusable absolute-deadline sleeper owned by one periodic coroutine."""

    @abc.abstractmethod
    async def wait_until(self, deadline: float) -> None: ...

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release any OS resource the timer holds."""


class Clock(abc.ABC):
    """Time as the agent sees it. `now()` is in seconds on the clock's own axis."""

    kind: str

    @abc.abstractmethod
    def now(self) -> float: ...

    @abc.abstractmethod
    def timer(self) -> Timer:
        """A precise absolute-deadline timer (one per periodic coroutine)."""

    @abc.abstractmethod
    def run(self, main: Callable[[], Coroutine[Any, Any, Any]]) -> Any:
        """Create this clock's event loop, run `main()` to completion on it and close it."""

    @property
    def deterministic(self) -> bool:
        return False

    async def sleep_until(self, deadline: float) -> None:
        """Sleep until `deadline` with the loop's own timer resolution."""
        delay = deadline - self.now()
        await asyncio.sleep(max(0.0, delay))
