"""Temporal ensembling (ACT, Zhao et al. 2023): every tick is the weighted mean of every
prediction made for it, `w_j = exp(-m j)` with j = 0 the oldest prediction, m = 0.01.

Done online as LeRobot's `ACTTemporalEnsembler` does: a tick holding the mean of n predictions
(its provenance names them) takes the next one as

    a <- (a * C[n-1] + exp(-m n) * new) / C[n],      C[n] = sum_{k<=n} exp(-m k),

and each older contribution's weight is scaled by C[n-1] / C[n], so the staged provenance is
exactly the normalized weights and the value is their mix. LeRobot assumes a new chunk every
tick; here chunks arrive when inference allows, and j counts the predictions a tick actually
received, oldest first. Predictions for ticks already published are dropped.
"""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import StagedWrites
from rtvla.core.types import Chunk, Contribution, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy
from rtvla_methods.strategies.common import delay_plan


class TemporalEnsemblingParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    m: float = Field(0.01, ge=0, description="decay: the j-th oldest prediction weighs exp(-m j)")
    horizon: int | None = Field(None, ge=1, description="execution horizon s reported in requests")


def ensemble_weights(n: int, m: float) -> list[float]:
    """The normalized weights of n predictions for one tick, oldest first."""
    raw = [math.exp(-m * j) for j in range(n)]
    total = sum(raw)
    return [w / total for w in raw]


class TemporalEnsemblingStrategy(Strategy):
    Params = TemporalEnsemblingParams

    def plan(self, ctx: PlanningContext) -> RequestPlan:
        return delay_plan(ctx, self.params.horizon)

    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        m = self.params.m
        for j in range(chunk.ready_tick - chunk.start_tick, chunk.horizon):
            tick = chunk.predicted_tick(j)
            new = chunk.actions[j]
            old = staged.get(tick)
            if old is None or not old.provenance:
                staged.put(tick, new, (Contribution(chunk.chunk_id, j, 1.0),))
                continue
            n = len(old.provenance)
            c_prev = sum(math.exp(-m * k) for k in range(n))
            w_new = math.exp(-m * n)
            c_now = c_prev + w_new
            value = (old.value * c_prev + new * w_new) / c_now
            scale = c_prev / c_now
            scaled = [Contribution(c.chunk_id, c.index, c.weight * scale) for c in old.provenance]
            provenance = (*scaled, Contribution(chunk.chunk_id, j, w_new / c_now))
            staged.put(tick, value, provenance)
