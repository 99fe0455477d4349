"""Execute a fixed prefix of every chunk, then replan.

Unlike synchronous execution the robot does not stop: the next request is sent `lead` ticks
before the executed prefix ends, and the new chunk replaces the buffer from its first tick not
yet due, keeping only `execute` actions of it.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import BufferView, StagedWrites
from rtvla.core.types import Chunk, Contribution, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy


class PrefixReplanParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    execute: int = Field(20, ge=1, description="actions kept from each chunk")
    lead: int = Field(5, ge=0, description="ticks before the prefix ends to request again")


class PrefixReplanStrategy(Strategy):
    Params = PrefixReplanParams

    def earliest_request_tick(self, buffer: BufferView) -> int | None:
        last = buffer.last_tick()
        return None if last is None else max(0, last + 1 - self.params.lead)

    def plan(self, ctx: PlanningContext) -> RequestPlan:
        return RequestPlan(delay=ctx.delay, horizon=min(self.params.execute, self.ctx.horizon))

    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        first = chunk.ready_tick - chunk.start_tick
        last = min(chunk.horizon, first + self.params.execute)
        staged.clear_from(chunk.ready_tick)
        for j in range(first, last):
            provenance = (Contribution(chunk.chunk_id, j, 1.0),)
            staged.put(chunk.predicted_tick(j), chunk.actions[j], provenance)
