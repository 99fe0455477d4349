"""The strategies' inference-delay estimate d (ticks) from recent realized delays."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from rtvla.config.models import DelayEstimateConfig


class DelayEstimator:
    """Estimates d (ticks) for the next request from the realized delays of recent chunks."""

    def __init__(self, config: DelayEstimateConfig, publish_hz: float) -> None:
        self.config = config
        self.initial = math.ceil(config.initial_ms / 1000.0 * publish_hz)
        self._recent: deque[int] = deque(maxlen=config.window)

    def observe(self, realized_delay: int) -> None:
        self._recent.append(realized_delay)

    def estimate(self) -> int:
        if not self._recent:
            return self.initial
        values = np.asarray(self._recent, dtype=float)
        stat = self.config.statistic
        if stat == "max":
            value = values.max()
        elif stat == "mean":
            value = values.mean()
        elif stat == "median":
            value = float(np.median(values))
        elif stat == "p90":
            value = float(np.percentile(values, 90))
        else:
            value = values[-1]
        return max(0, math.ceil(value - 1e-9))
