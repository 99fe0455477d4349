"""Modelled compute latency: how long a model call takes in virtual time."""

from __future__ import annotations

import numpy as np

from rtvla.config.models import LatencyModelConfig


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
        if c.spike_probability > 0 and self.rng.random() < c.spike_probability:
            return c.spike_ms / 1000.0
        if c.kind == "fixed":
            return c.ms / 1000.0
        if c.kind == "normal":
            return max(c.min_ms, float(self.rng.normal(c.ms, c.std_ms))) / 1000.0
        return max(c.min_ms / 1000.0, measured_s * c.factor)
