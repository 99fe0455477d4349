"""The report's two-stage non-uniform sampler (sec. 4): 1 -> tau -> 0 in 2 NFE.

    x_tau = x_1 - (1 - tau) V(x_1, 1 -> 1)       (a local flow velocity, long step)
    x_0   = x_tau - tau V(x_tau, tau -> 0)        (SnapFlow mean velocity to the end)

with V = clip(v, -C, C); defaults tau = 0.3, C = 20. The model must have been trained with
the two-stage objective for the second (s = 0) evaluation to mean anything.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.flow.integrate import FlowStep
from rtvla.interfaces.sampler import Sampler


class TwoStageParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    tau: float = Field(0.3, gt=0, lt=1)
    clip: float | None = Field(20.0, gt=0, description="velocity clip C (None: off)")


class TwoStageSampler(Sampler):
    Params = TwoStageParams

    def steps(self) -> list[FlowStep]:
        tau = self.params.tau
        return [FlowStep(1.0, 1.0, tau), FlowStep(tau, 0.0, 0.0)]

    @property
    def clip(self) -> float | None:
        return self.params.clip
