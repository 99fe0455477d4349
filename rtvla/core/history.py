"""A bounded history of published ticks: what went out, from where, and whether it was a hold.

By the time a request is planned, the ticks [k0, now) are already published: they are the
frozen prefix RTC-like strategies must condition on, so they stay readable here.
"""

from __future__ import annotations

from collections import OrderedDict

from rtvla.core.types import PublishedAction


class PublishedHistory:
    def __init__(self, capacity: int = 4096) -> None:
        self.capacity = capacity
        self._by_tick: OrderedDict[int, PublishedAction] = OrderedDict()

    def record(self, action: PublishedAction) -> None:
        self._by_tick[action.tick] = action
        while len(self._by_tick) > self.capacity:
            self._by_tick.popitem(last=False)

    def get(self, tick: int) -> PublishedAction | None:
        return self._by_tick.get(tick)

    def between(self, first: int, end: int) -> list[PublishedAction]:
        """Published actions for ticks in [first, end), in tick order (gaps left out)."""
        return [a for k in range(first, end) if (a := self._by_tick.get(k)) is not None]

    @property
    def last(self) -> PublishedAction | None:
        if not self._by_tick:
            return None
        return next(reversed(self._by_tick.values()))

    def clear(self) -> None:
        self._by_tick.clear()

    def __len__(self) -> int:
        return len(self._by_tick)
