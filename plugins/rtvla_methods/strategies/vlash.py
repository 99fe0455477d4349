"""VLASH (mit-han-lab/vlash): condition on the state the robot will be in when the new chunk
takes over, the commanded action for tick k0 + d - 1 (published, else still buffered),
instead of the measured state; the chunk then hands over like naive async.

d is the planning context's estimate in publish ticks. With d = 0, or nothing commanded for
that tick yet, the measured state is used (VLASH's offset 0). Needs a checkpoint trained with
the `vlash` objective (offset augmentation).
"""

from __future__ import annotations

from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import StagedWrites
from rtvla.core.types import Chunk, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy, StrategyContext
from rtvla_methods.strategies.common import PlanLog, model_horizon, replace_from_ready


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
        plan = RequestPlan(
            delay=d,
            horizon=min(s, h),
            future_state=None if state is None else state.copy(),
        )
        self.plans.add(ctx, plan, future_tick=None if state is None else tick)
        return plan

    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        replace_from_ready(chunk, staged)
