"""Pieces the execution strategies share: the replace-from-ready merge, the sampler-hook
request, and a bounded record of recent plans (what a trace cannot show: the prefix Y and an
injected state), so a run can be checked against what was asked of the policy."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel

from rtvla.core.buffer import StagedWrites
from rtvla.core.types import Chunk, Contribution, RequestPlan
from rtvla.interfaces.strategy import PlanningContext

PLAN_LOG_SIZE = 512


@dataclass(frozen=True)
class PlanRecord:
    """One request as planned: its k0, d (ticks and actions), s, Y and injected state."""

    start_tick: int
    delay_ticks: int
    delay_actions: int
    horizon: int
    prefix: np.ndarray | None
    prefix_valid: np.ndarray | None
    future_state: np.ndarray | None
    future_tick: int | None = None


class PlanLog:
    """The last `PLAN_LOG_SIZE` plans, oldest first."""

    def __init__(self) -> None:
        self.records: deque[PlanRecord] = deque(maxlen=PLAN_LOG_SIZE)

    def add(self, ctx: PlanningContext, plan: RequestPlan, future_tick: int | None = None):
        self.records.append(
            PlanRecord(
                start_tick=ctx.start_tick,
                delay_ticks=ctx.delay,
                delay_actions=int(plan.delay),
                horizon=int(plan.horizon),
                prefix=None if plan.prefix is None else np.array(plan.prefix),
                prefix_valid=None if plan.prefix_valid is None else np.array(plan.prefix_valid),
                future_state=None if plan.future_state is None else np.array(plan.future_state),
                future_tick=future_tick,
            )
        )

    def by_start_tick(self) -> dict[int, PlanRecord]:
        return {r.start_tick: r for r in self.records}


def replace_from_ready(chunk: Chunk, staged: StagedWrites) -> None:
    """The naive handover: the chunk replaces the buffer from its ready tick on."""
    staged.clear_from(chunk.ready_tick)
    for j in range(chunk.ready_tick - chunk.start_tick, chunk.horizon):
        staged.put(
            chunk.predicted_tick(j), chunk.actions[j], (Contribution(chunk.chunk_id, j, 1.0),)
        )


def hooks_request(name: str, params: BaseModel | dict) -> dict:
    """`RequestPlan.extra` asking the backend for the `rtvla.sampler_hooks` plugin `name`."""
    raw = params.model_dump() if isinstance(params, BaseModel) else dict(params)
    return {"sampler_hooks": {"name": name, "params": raw}}


def model_horizon(ctx: PlanningContext) -> int:
    return ctx.strategy.model_horizon or ctx.strategy.horizon


def delay_plan(ctx: PlanningContext, horizon: int | None) -> RequestPlan:
    """The plan of a strategy that sends only d and s: d from the planning context, s the
    configured execution horizon, else what the delay leaves of the chunk (at least 1)."""
    h = model_horizon(ctx)
    d = ctx.delay_in_actions()
    s = horizon or max(1, h - d)
    return RequestPlan(delay=d, horizon=min(s, h))


def leading_valid(valid: np.ndarray) -> int:
    """How many of the first entries of `valid` are True in a row."""
    bad = np.flatnonzero(~np.asarray(valid, dtype=bool))
    return int(bad[0]) if bad.size else len(valid)
