"""Euler sampler with N uniform steps: t_k = 1 - k/N (openpi and pi0.5 default N = 10)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.flow.integrate import FlowStep, uniform_steps
from rtvla.interfaces.sampler import Sampler


class EulerParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    steps: int = Field(10, ge=1)


class EulerSampler(Sampler):
    Params = EulerParams

    def steps(self) -> list[FlowStep]:
        return uniform_steps(self.params.steps)
