"""Synchronous execution: infer, execute s actions, stop and wait, repeat.

The robot is paused (held) while the policy computes, so the chunk is executed from its first
action at the first tick after it arrives: the state it was predicted from is the state the
robot still holds.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import BufferView, StagedWrites
from rtvla.core.types import Chunk, Contribution, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy


class SyncParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    horizon: int | None = Field(None, ge=1, description="policy actions executed per chunk (s)")


class SyncStrategy(Strategy):
    Params = SyncParams
    fresh_observation = True

    @property
    def model_horizon(self) -> int:
        h = self.ctx.model_horizon or self.ctx.horizon
        return min(self.params.horizon or h, h)

    @property
    def horizon(self) -> int:
        """Ticks executed per chunk: s policy actions on the publish grid."""
        ticks = round(self.model_horizon * self.ctx.steps_per_action)
        return max(1, min(ticks, self.ctx.horizon))

    def earliest_request_tick(self, buffer: BufferView) -> int | None:
        last = buffer.last_tick()
        return None if last is None else last + 1

    def plan(self, ctx: PlanningContext) -> RequestPlan:
        return RequestPlan(delay=0, horizon=self.model_horizon)

    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        staged.clear_from(chunk.ready_tick)
        for j in range(min(self.horizon, chunk.horizon)):
            staged.put(
                chunk.ready_tick + j, chunk.actions[j], (Contribution(chunk.chunk_id, j, 1.0),)
            )
