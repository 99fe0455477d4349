"""The action buffer: actions keyed by absolute control tick, with provenance.

Strategies never write the buffer directly: they stage writes (`ActionBuffer.stage()`), the core
commits them in one step (`ActionBuffer.commit`). A strategy that raises half-way, or stages an
action the buffer would refuse, leaves the buffer exactly as it was.
"""

from __future__ import annotations

import abc

import numpy as np

from rtvla.core.types import BufferedAction, Contribution


class StaleTickError(ValueError):
    """Raised when something tries to buffer an action for a tick already published."""


def checked_action(
    tick: int, value: np.ndarray, action_dim: int, last_published: int | None
) -> np.ndarray:
    """`value` as a float64 (action_dim,) copy, or the error a write for `tick` deserves."""
    if last_published is not None and tick <= last_published:
        raise StaleTickError(f"tick {tick} was already published (last published {last_published})")
    value = np.array(value, dtype=np.float64)
    if value.shape != (action_dim,):
        raise ValueError(f"action shape {value.shape} != ({action_dim},)")
    if not np.all(np.isfinite(value)):
        raise ValueError(f"non-finite action for tick {tick}")
    return value


class BufferView(abc.ABC):
    """Read access to buffered actions (what strategies see)."""

    action_dim: int
    last_published_tick: int | None

    @abc.abstractmethod
    def get(self, tick: int) -> BufferedAction | None: ...

    @abc.abstractmethod
    def ticks(self) -> list[int]: ...

    def last_tick(self) -> int | None:
        ticks = self.ticks()
        return ticks[-1] if ticks else None

    def first_writable_tick(self, now_tick: int) -> int:
        """The first tick a new chunk may still write: not published and not yet due."""
        if self.last_published_tick is None:
            return now_tick
        return max(now_tick, self.last_published_tick + 1)

    def __len__(self) -> int:
        return len(self.ticks())


class ActionBuffer(BufferView):
    """Holds at most one action per future tick.

    The publisher takes exactly the entry for the tick it publishes. Entries for ticks already
    published are dropped and can never be written again, so a stale action is never replayed.
    """

    def __init__(self, action_dim: int) -> None:
        self.action_dim = action_dim
        self._entries: dict[int, BufferedAction] = {}
        self.last_published_tick: int | None = None

    def _check(self, tick: int, value: np.ndarray) -> np.ndarray:
        return checked_action(tick, value, self.action_dim, self.last_published_tick)

    def put(self, tick: int, value: np.ndarray, provenance: tuple[Contribution, ...]) -> None:
        self._entries[tick] = BufferedAction(tick, self._check(tick, value), tuple(provenance))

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

    def skip_to(self, tick: int) -> None:
        """Forget entries before `tick` without publishing (ticks that were missed)."""
        for old in [k for k in self._entries if k < tick]:
            del self._entries[old]

    def clear_from(self, tick: int) -> None:
        for k in [k for k in self._entries if k >= tick]:
            del self._entries[k]

    def clear(self) -> None:
        self._entries.clear()

    def reset(self) -> None:
        """A new episode: nothing buffered, nothing published yet."""
        self._entries.clear()
        self.last_published_tick = None

    def ticks(self) -> list[int]:
        return sorted(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    # --- staged writes ---------------------------------------------------------------------

    def stage(self) -> StagedWrites:
        return StagedWrites(self)

    def commit(self, staged: StagedWrites) -> None:
        """Apply staged writes atomically: every write is checked before any is applied."""
        if staged.buffer is not self:
            raise ValueError("staged writes belong to another buffer")
        checked = {tick: self._check(tick, e.value) for tick, e in staged.writes.items()}
        if staged.cleared_from is not None:
            self.clear_from(staged.cleared_from)
        for tick, value in checked.items():
            self._entries[tick] = BufferedAction(tick, value, staged.writes[tick].provenance)


class StagedWrites(BufferView):
    """Writes a strategy proposes for one chunk; reads see the buffer with them applied.

    `placements()` reports, per chunk index, the tick it was written at: that is the record of
    where a strategy placed each action, so provenance never has to guess.
    """

    def __init__(self, buffer: ActionBuffer) -> None:
        self.buffer = buffer
        self.action_dim = buffer.action_dim
        self.last_published_tick = buffer.last_published_tick
        self.writes: dict[int, BufferedAction] = {}
        self.cleared_from: int | None = None

    def get(self, tick: int) -> BufferedAction | None:
        if tick in self.writes:
            return self.writes[tick]
        if self.cleared_from is not None and tick >= self.cleared_from:
            return None
        return self.buffer.get(tick)

    def ticks(self) -> list[int]:
        base = [
            k for k in self.buffer.ticks() if self.cleared_from is None or k < self.cleared_from
        ]
        return sorted(set(base) | set(self.writes))

    def put(self, tick: int, value: np.ndarray, provenance: tuple[Contribution, ...]) -> None:
        """Checked now (stale tick, shape, finite), so a strategy's bug names its own write."""
        value = checked_action(tick, value, self.action_dim, self.last_published_tick)
        self.writes[tick] = BufferedAction(tick, value, tuple(provenance))

    def clear_from(self, tick: int) -> None:
        """Drop every buffered and staged action at or after `tick`."""
        for k in [k for k in self.writes if k >= tick]:
            del self.writes[k]
        if self.cleared_from is None or tick < self.cleared_from:
            self.cleared_from = tick

    def placements(self, chunk_id: int, length: int) -> list[int | None]:
        """For each index of chunk `chunk_id`, the tick it was staged at (None: not placed)."""
        out: list[int | None] = [None] * length
        for tick, entry in sorted(self.writes.items()):
            for c in entry.provenance:
                if c.chunk_id == chunk_id and 0 <= c.index < length and c.weight > 0:
                    out[c.index] = tick if out[c.index] is None else min(out[c.index], tick)
        return out
