"""Flow samplers: a time grid from noise (t=1) to action (t=0) run by one shared loop."""

from __future__ import annotations

import abc

from pydantic import BaseModel

from rtvla.flow.integrate import FlowStep, SamplerHooks, VelocityFn, integrate
from rtvla.interfaces.base import Plugin


class Sampler(Plugin, abc.ABC):
    """A sampler is a schedule of (t, s, t_next) steps and an optional velocity clip.

    All samplers share `integrate`, so guidance, inpainting and anchoring hooks work with any
    of them and the prefix is encoded once per call by the backend, whatever the NFE.
    """

    def __init__(self, params: BaseModel) -> None:
        self.params = params

    @abc.abstractmethod
    def steps(self) -> list[FlowStep]: ...

    @property
    def clip(self) -> float | None:
        return None

    @property
    def nfe(self) -> int:
        return len(self.steps())

    def sample(self, velocity: VelocityFn, x1, hooks: SamplerHooks | None = None):
        return integrate(velocity, x1, self.steps(), hooks=hooks, clip=self.clip)

    def describe(self) -> dict:
        return {"nfe": self.nfe, "steps": [s.as_tuple() for s in self.steps()]}
