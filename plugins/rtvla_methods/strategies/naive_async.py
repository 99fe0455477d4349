"""Naive asynchronous execution: infer while executing; a new chunk replaces the buffer from
its first tick not yet due. Actions for ticks that passed during inference are dropped."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import ActionBuffer
from rtvla.core.types import Chunk, Contribution, Observation, RequestPlan
from rtvla.interfaces.strategy import Strategy


class NaiveAsyncParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    horizon: int | None = Field(None, ge=1, description="execution horizon s reported in requests")


class NaiveAsyncStrategy(Strategy):
    Params = NaiveAsyncParams

    def plan(
        self, obs: Observation, start_tick: int, buffer: ActionBuffer, delay_estimate: int
    ) -> RequestPlan:
        s = self.params.horizon or max(1, self.ctx.horizon - delay_estimate)
        return RequestPlan(delay=delay_estimate, horizon=min(s, self.ctx.horizon))

    def merge(self, chunk: Chunk, buffer: ActionBuffer) -> None:
        buffer.clear_from(chunk.ready_tick)
        for i in range(chunk.ready_tick - chunk.start_tick, chunk.horizon):
            provenance = (Contribution(chunk.chunk_id, i, 1.0),)
            buffer.put(chunk.tick_of(i), chunk.actions[i], provenance)
