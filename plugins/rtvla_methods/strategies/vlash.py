"""VLASH (mit-han-lab/vlash): condition on the state the robot will be in when the new chunk
takes over, the commanded action for tick k0 + d - 1 (published, else still buffered),
instead of the measured state, and execute the chunk from there: its action 0 is for tick
k0 + d, the tick after the state it was conditioned on (VLASH's `VLASHAsyncManager` switches to
the new chunk's action 0 right after the action it used as state; its objective trains state
a[t+o-1] with target a[t+o : t+o+H]). The plan says so (`RequestPlan.start_tick = k0 + d`), so
the chunk's `start_tick` is k0 + d and index j, placed at `chunk.predicted_tick(j)`, is for
tick k0 + d + j in the trace too.

d is the planning context's estimate in publish ticks. With d = 0, or nothing commanded for
that tick yet, the measured state is used (VLASH's offset 0) and the chunk starts at k0. A
chunk that arrives later than planned loses the indices whose ticks have passed; until an
early one's start, the old plan runs on. Needs a checkpoint trained with the `vlash` objective.
"""

from __future__ import annotations

from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import StagedWrites
from rtvla.core.types import Chunk, Contribution, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy, StrategyContext
from rtvla_methods.strategies.common import PlanLog, model_horizon


class VlashParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    horizon: int | None = Field(None, ge=1, description="execution horizon s reported")


class VlashStrategy(Strategy):
    Params = VlashParams
    requires: ClassVar[frozenset[str]] = frozenset({"future_state"})

    def __init__(self, params: BaseModel, ctx: StrategyContext) -> None:
        super().__init__(params, ctx)
        self.plans = PlanLog()

    def plan(self, ctx: PlanningContext) -> RequestPlan:
        h = model_horizon(ctx)
        d = ctx.delay_in_actions()
        s = self.params.horizon or max(1, h - d)
        tick = ctx.start_tick + ctx.delay - 1 if ctx.delay > 0 else None
        state = None if tick is None else ctx.committed(tick)
        start = ctx.start_tick if state is None else tick + 1
        plan = RequestPlan(
            delay=d,
            horizon=min(s, h),
            future_state=None if state is None else state.copy(),
            start_tick=start,
        )
        self.plans.add(ctx, plan, future_tick=None if state is None else tick)
        return plan

    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        first = max(chunk.ready_tick, chunk.start_tick)
        staged.clear_from(first)
        for j in range(first - chunk.start_tick, chunk.horizon):
            provenance = (Contribution(chunk.chunk_id, j, 1.0),)
            staged.put(chunk.predicted_tick(j), chunk.actions[j], provenance)
