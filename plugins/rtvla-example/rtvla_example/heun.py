"""Heun's method on the uniform grid: average the velocity at both ends of each step.

Built on rtvla's shared integration loop by handing it an effective velocity, so strategy
hooks (guidance, inpainting) keep working. 2 NFE per step.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.flow.integrate import FlowStep, SamplerHooks, VelocityFn, integrate, uniform_steps
from rtvla.interfaces.sampler import Sampler


class HeunParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    steps: int = Field(5, ge=1)


class HeunSampler(Sampler):
    Params = HeunParams

    def steps(self) -> list[FlowStep]:
        return uniform_steps(self.params.steps)

    @property
    def nfe(self) -> int:
        return 2 * self.params.steps

    def sample(self, velocity: VelocityFn, x1, hooks: SamplerHooks | None = None):
        next_time = {step.t: step.t_next for step in self.steps()}

        def heun_velocity(x, t, s):
            v0 = velocity(x, t, s)
            t_next = next_time[t]
            v1 = velocity(x + (t_next - t) * v0, t_next, t_next)
            return 0.5 * (v0 + v1)

        return integrate(heun_velocity, x1, self.steps(), hooks=hooks, clip=self.clip)
