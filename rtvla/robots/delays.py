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


KNOT_S = 0.05  # the delay processes' knot spacing: jitter varies on a 50 ms scale


class DelayProcess:
    """One delay stream (a sensor's or the command link's) as a smooth random process.

    Independent draws per sample make a stream that overtakes itself (a 100 Hz state older
    than the one before) and, behind a `max(last, ...)` that keeps it in order, a mean that
    grows with the sampling rate. Here the delay at time t is `mean + std * z(t)` with
    z(t) = cos(pi a / 2) z_k + sin(pi a / 2) z_{k+1} between independent standard normal
    knots z_k every `knot_s` (a the fraction of the way): z(t) is exactly N(0, 1) at every t,
    so the delay has the spec's distribution (truncated at 0) however often it is sampled,
    and its slope stays far below 1 (|dz/dt| <= pi / (2 knot_s) * |(z_k, z_{k+1})|: about
    0.2 for a 6 ms std), so `t - delay(t)` and `t + delay(t)` only move forward.
    `fixed` is exactly its value, `off` zero.
    """

    def __init__(
        self, spec: DelaySpec, rng: np.random.Generator, origin: float, knot_s: float = KNOT_S
    ) -> None:
        self.spec = spec
        self.rng = rng
        self.origin = float(origin)
        self.knot_s = float(knot_s)
        self._knots: list[float] = []

    def _knot(self, k: int) -> float:
        while len(self._knots) <= k:
            self._knots.append(float(self.rng.standard_normal()))
        return self._knots[k]

    def at(self, t: float) -> float:
        """The delay (seconds) at time t (t before the origin: the origin's)."""
        s = self.spec
        if s.kind == "off":
            return 0.0
        if s.kind == "fixed" or s.std_ms == 0:
            return s.mean_ms / 1000.0
        x = max(0.0, (t - self.origin) / self.knot_s)
        k = int(x)
        a = 0.5 * np.pi * (x - k)
        z = np.cos(a) * self._knot(k) + np.sin(a) * self._knot(k + 1)
        return max(0.0, s.mean_ms + s.std_ms * float(z)) / 1000.0
