"""Euler sampler with N uniform steps: t_k = 1 - k/N (openpi and pi0.5 default N = 10)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.flow.integrate import FlowStep
from rtvla.interfaces.sampler import Sampler


class EulerParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    steps: int = Field(10, ge=1)


class EulerSampler(Sampler):
    Params = EulerParams

    def steps(self) -> list[FlowStep]:
        n = self.params.steps
        grid = [1.0 - k / n for k in range(n + 1)]
        return [FlowStep(grid[k], grid[k], grid[k + 1]) for k in range(n)]
