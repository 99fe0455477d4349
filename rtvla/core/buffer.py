"""The action buffer: actions keyed by absolute control tick, with provenance."""

from __future__ import annotations

import numpy as np

from rtvla.core.types import BufferedAction, Contribution


class StaleTickError(ValueError):
    """Raised when something tries to buffer an action for a tick already published."""


class ActionBuffer:
    """Holds at most one action per future tick.

    Strategies write into it when a chunk arrives; the publisher takes exactly the entry for
    the tick it publishes. Entries for ticks already published are dropped and can never be
    written again, so a stale action is never replayed.
    """

    def __init__(self, action_dim: int) -> None:
        self.action_dim = action_dim
        self._entries: dict[int, BufferedAction] = {}
        self.last_published_tick: int | None = None

    def put(self, tick: int, value: np.ndarray, provenance: tuple[Contribution, ...]) -> None:
        if self.last_published_tick is not None and tick <= self.last_published_tick:
            raise StaleTickError(
                f"tick {tick} was already published (last published {self.last_published_tick})"
            )
        value = np.asarray(value, dtype=np.float64)
        if value.shape != (self.action_dim,):
            raise ValueError(f"action shape {value.shape} != ({self.action_dim},)")
        self._entries[tick] = BufferedAction(tick, value.copy(), tuple(provenance))

    def get(self, tick: int) -> BufferedAction | None:
        return self._entries.get(tick)

    def take(self, tick: int) -> BufferedAction | None:
        """Mark `tick` published and return what the buffer held for it (None: a hold)."""
        if self.last_published_tick is not None and tick <= self.last_published_tick:
            raise StaleTickError(f"tick {tick} already published")
        entry = self._entries.pop(tick, None)
        for old in [k for k in self._entries if k < tick]:
            del self._entries[old]
        self.last_published_tick = tick
        return entry

    def clear_from(self, tick: int) -> None:
        for k in [k for k in self._entries if k >= tick]:
            del self._entries[k]

    def clear(self) -> None:
        self._entries.clear()

    def ticks(self) -> list[int]:
        return sorted(self._entries)

    def last_tick(self) -> int | None:
        return max(self._entries) if self._entries else None

    def first_writable_tick(self, now_tick: int) -> int:
        """The first tick a new chunk may still write: not published and not yet due."""
        if self.last_published_tick is None:
            return now_tick
        return max(now_tick, self.last_published_tick + 1)

    def __len__(self) -> int:
        return len(self._entries)
