"""Configurable latency components of a robot (fixed, normal, or off)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class DelaySpec(BaseModel):
    """One latency component: `fixed` (mean_ms), `normal` (mean_ms +- std_ms, >= 0) or `off`."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["fixed", "normal", "off"] = "fixed"
    mean_ms: float = Field(0.0, ge=0)
    std_ms: float = Field(0.0, ge=0)

    def sample(self, rng: np.random.Generator) -> float:
        """A delay in seconds."""
        if self.kind == "off":
            return 0.0
        if self.kind == "fixed":
            return self.mean_ms / 1000.0
        return max(0.0, float(rng.normal(self.mean_ms, self.std_ms))) / 1000.0

    @property
    def mean_s(self) -> float:
        return 0.0 if self.kind == "off" else self.mean_ms / 1000.0


def fixed(ms: float) -> DelaySpec:
    return DelaySpec(kind="fixed", mean_ms=ms)


def normal(ms: float, std: float) -> DelaySpec:
    return DelaySpec(kind="normal", mean_ms=ms, std_ms=std)


def off() -> DelaySpec:
    return DelaySpec(kind="off")
