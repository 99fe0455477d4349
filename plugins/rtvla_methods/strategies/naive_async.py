"""Naive asynchronous execution: infer while executing; a new chunk replaces the buffer from
its first tick not yet due. Actions for ticks that passed during inference are dropped."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import StagedWrites
from rtvla.core.types import Chunk, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy
from rtvla_methods.strategies.common import delay_plan, replace_from_ready


class NaiveAsyncParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    horizon: int | None = Field(None, ge=1, description="execution horizon s reported in requests")


class NaiveAsyncStrategy(Strategy):
    Params = NaiveAsyncParams

    def plan(self, ctx: PlanningContext) -> RequestPlan:
        return delay_plan(ctx, self.params.horizon)

    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        replace_from_ready(chunk, staged)
