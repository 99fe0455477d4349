"""Modelled compute latency (virtual time) and the strategies' inference-delay estimate."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from rtvla.config.models import DelayEstimateConfig, LatencyModelConfig


class ModelLatency:
    """Seconds a model call takes in virtual time, from the config's latency model."""

    def __init__(self, config: LatencyModelConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng

    @property
    def deterministic(self) -> bool:
        return self.config.kind != "measured"

    def seconds(self, measured_s: float) -> float:
        c = self.config
        if c.kind == "fixed":
            return c.ms / 1000.0
        if c.kind == "normal":
            return max(c.min_ms, float(self.rng.normal(c.ms, c.std_ms))) / 1000.0
        return max(c.min_ms / 1000.0, measured_s * c.factor)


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
