"""The shared shape of the prefix-conditioned strategies (inference-time RTC, training-time
RTC, Legato): plan d from the planning context, give the policy the committed prefix Y
(`PlanningContext.committed_prefix`: what is published for ticks k0 .. k0+d-1 and still
buffered after, on the policy's action grid), name the sampler hooks that use it, and hand
over like naive async (the new chunk replaces the buffer from its ready tick)."""

from __future__ import annotations

import abc
from typing import ClassVar

from pydantic import BaseModel

from rtvla.core.buffer import StagedWrites
from rtvla.core.types import Chunk, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy, StrategyContext
from rtvla_methods.strategies.common import (
    PlanLog,
    hooks_request,
    leading_valid,
    model_horizon,
    replace_from_ready,
)


class PrefixStrategy(Strategy):
    """Subclasses name `hook` (an `rtvla.sampler_hooks` entry point) and `hook_params()`."""

    hook: ClassVar[str]

    def __init__(self, params: BaseModel, ctx: StrategyContext) -> None:
        super().__init__(params, ctx)
        self.plans = PlanLog()

    @abc.abstractmethod
    def hook_params(self) -> dict: ...

    def execution_horizon(self, h: int, d: int, valid_prefix: int) -> int:
        """s: the configured one, else what the prefix leaves uncovered (the mask's end
        H - s is then the end of Y), at least 1 and at most H."""
        s = getattr(self.params, "horizon", None) or max(1, h - valid_prefix)
        return max(1, min(s, h))

    def plan(self, ctx: PlanningContext) -> RequestPlan:
        h = model_horizon(ctx)
        d = min(ctx.delay_in_actions(), h)
        prefix, valid = ctx.committed_prefix()
        plan = RequestPlan(
            delay=d,
            horizon=self.execution_horizon(h, d, leading_valid(valid)),
            prefix=prefix,
            prefix_valid=valid,
            extra=hooks_request(self.hook, self.hook_params()),
        )
        self.plans.add(ctx, plan)
        return plan

    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        replace_from_ready(chunk, staged)
