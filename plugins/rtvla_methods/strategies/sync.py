"""Synchronous execution: infer, execute s actions, stop and wait, repeat.

The robot is paused (held) while the policy computes, so the chunk is executed from its first
action at the first tick after it arrives: the state it was predicted from is the state the
robot still holds.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import ActionBuffer
from rtvla.core.types import Chunk, Contribution, Observation, RequestPlan
from rtvla.interfaces.strategy import Strategy


class SyncParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    horizon: int | None = Field(None, ge=1, description="actions executed per chunk (s)")


class SyncStrategy(Strategy):
    Params = SyncParams
    fresh_observation = True

    @property
    def horizon(self) -> int:
        s = self.params.horizon or self.ctx.horizon
        return min(s, self.ctx.horizon)

    def earliest_request_tick(self, buffer: ActionBuffer) -> int | None:
        last = buffer.last_tick()
        return None if last is None else last + 1

    def plan(
        self, obs: Observation, start_tick: int, buffer: ActionBuffer, delay_estimate: int
    ) -> RequestPlan:
        return RequestPlan(delay=0, horizon=self.horizon)

    def merge(self, chunk: Chunk, buffer: ActionBuffer) -> None:
        buffer.clear_from(chunk.ready_tick)
        for i in range(self.horizon):
            buffer.put(
                chunk.ready_tick + i, chunk.actions[i], (Contribution(chunk.chunk_id, i, 1.0),)
            )
