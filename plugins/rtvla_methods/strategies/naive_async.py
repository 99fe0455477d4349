"""Naive asynchronous execution: infer while executing; a new chunk replaces the buffer from
its first tick not yet due. Actions for ticks that passed during inference are dropped."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import StagedWrites
from rtvla.core.types import Chunk, Contribution, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy


class NaiveAsyncParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    horizon: int | None = Field(None, ge=1, description="execution horizon s reported in requests")


class NaiveAsyncStrategy(Strategy):
    Params = NaiveAsyncParams

    def plan(self, ctx: PlanningContext) -> RequestPlan:
        h = self.ctx.model_horizon or self.ctx.horizon
        d = ctx.delay_in_actions()
        s = self.params.horizon or max(1, h - d)
        return RequestPlan(delay=d, horizon=min(s, h))

    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        staged.clear_from(chunk.ready_tick)
        for j in range(chunk.ready_tick - chunk.start_tick, chunk.horizon):
            provenance = (Contribution(chunk.chunk_id, j, 1.0),)
            staged.put(chunk.predicted_tick(j), chunk.actions[j], provenance)
