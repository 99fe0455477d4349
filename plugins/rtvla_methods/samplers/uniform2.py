"""Uniform 2-step Euler (1 -> 0.5 -> 0): the equal-NFE baseline two-stage must beat."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.flow.integrate import FlowStep
from rtvla.interfaces.sampler import Sampler


class Uniform2Params(BaseModel):
    model_config = ConfigDict(extra="forbid")

    clip: float | None = Field(None, gt=0, description="velocity clip C (None: off)")


class Uniform2Sampler(Sampler):
    Params = Uniform2Params

    def steps(self) -> list[FlowStep]:
        return [FlowStep(1.0, 1.0, 0.5), FlowStep(0.5, 0.5, 0.0)]

    @property
    def clip(self) -> float | None:
        return self.params.clip
