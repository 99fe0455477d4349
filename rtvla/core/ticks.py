"""The control-tick axis: tick k is due at t0 + k * h."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class TickGrid:
    """Maps between absolute control ticks and clock time.

    Ticks are integers so that chunks, prefixes and metrics align exactly; nothing is aligned
    by counting pops.
    """

    t0: float
    rate_hz: float

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    def due(self, tick: int) -> float:
        return self.t0 + tick * self.period

    def first_tick_after(self, t: float) -> int:
        """The first tick strictly after time t (a chunk from an observation at t starts here)."""
        k = math.floor((t - self.t0) * self.rate_hz) + 1
        # Guard against float rounding at exact tick boundaries.
        while self.due(k - 1) > t:
            k -= 1
        while self.due(k) <= t:
            k += 1
        return k

    def first_tick_at_or_after(self, t: float) -> int:
        """The first tick whose due time is not before t."""
        k = math.ceil((t - self.t0) * self.rate_hz)
        while self.due(k - 1) >= t:
            k -= 1
        while self.due(k) < t:
            k += 1
        return k

    def latest_due(self, t: float) -> int:
        """The last tick whose due time is at or before t."""
        return self.first_tick_after(t) - 1
