"""The inference-delay estimate d (ticks), from recent round trips and this request's age.

d is `(tick at which the chunk becomes usable) - k0`. The chunk becomes usable when the reply
arrives, so the estimate is the first tick due at or after `now + expected round trip`,
counted from k0, which already lies `now - stamp` in the past: an old observation means a
larger d. (Counting only past realized delays underestimated d in 3/30 to 3/9 requests when
observation ages varied.)
"""

from __future__ import annotations

from collections import deque

import numpy as np

from rtvla.config.models import DelayEstimateConfig
from rtvla.core.ticks import TickGrid
from rtvla.interfaces.strategy import LatencyEstimate


class DelayEstimator:
    def __init__(self, config: DelayEstimateConfig) -> None:
        self.config = config
        self._roundtrips: deque[float] = deque(maxlen=config.window)
        self._model: deque[float] = deque(maxlen=config.window)

    def observe(self, roundtrip_s: float, model_s: float | None = None) -> None:
        self._roundtrips.append(roundtrip_s)
        if model_s is not None:
            self._model.append(model_s)

    def expected_roundtrip_s(self) -> float:
        c = self.config
        if not self._roundtrips:
            return c.initial_ms / 1000.0
        values = np.asarray(self._roundtrips, dtype=float)
        stat = c.statistic
        if stat == "max":
            value = float(values.max())
        elif stat == "mean":
            value = float(values.mean())
        elif stat == "median":
            value = float(np.median(values))
        elif stat == "p90":
            value = float(np.percentile(values, 90))
        else:
            value = float(values[-1])
        return value + c.margin_ms / 1000.0

    def latency(self) -> LatencyEstimate:
        return LatencyEstimate(
            self.expected_roundtrip_s(), tuple(self._roundtrips), tuple(self._model)
        )

    @staticmethod
    def delay_ticks(
        grid: TickGrid, now: float, start_tick: int, first_writable: int, roundtrip_s: float
    ) -> int:
        """d for a request planned at `now` from an observation whose chunk starts at k0."""
        ready = max(grid.first_tick_at_or_after(now + roundtrip_s), first_writable, start_tick)
        return ready - start_tick
