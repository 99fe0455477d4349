"""Temporal smoothing (the report's client): at a handover the old chunk's tail is cross-faded
into the new chunk over the overlap, then the new chunk runs on.

With r the new chunk's ready tick and L the overlap (the buffered old tail from r on, at least
`min_overlap` ticks: a shorter tail is padded with its last action), for i < L

    a[r + i] = w_old[i] * old[r + i] + (1 - w_old[i]) * new[r + i],  w_old = linspace(1, 0, L),

L cut to what the new chunk covers. Provenance composes: an old tick that is itself a blend
keeps its contributions, scaled by w_old. With nothing buffered (the old plan ran out) the new
chunk is written as it is.

Trace caveat: a padded tick names the old chunk's last action, which the chunk's record places
at its own tick, so `rtvla.trace.check` flags padded ticks (one placement per chunk index); with
the configs' rates the old tail is far longer than 8 ticks and padding does not occur.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.buffer import StagedWrites
from rtvla.core.types import BufferedAction, Chunk, Contribution, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy
from rtvla_methods.strategies.common import delay_plan


class TemporalSmoothingParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    min_overlap: int = Field(8, ge=1, description="shortest cross-fade in ticks (tail padded)")
    horizon: int | None = Field(None, ge=1, description="execution horizon s reported in requests")


def old_tail(staged: StagedWrites, first: int) -> list[BufferedAction]:
    """The buffered entries at first, first + 1, ... while there is one."""
    tail = []
    tick = first
    while (entry := staged.get(tick)) is not None:
        tail.append(entry)
        tick += 1
    return tail


def blend_weights(tail: int, min_overlap: int, available: int) -> np.ndarray:
    """w_old over the overlap: linspace(1, 0, L), L = max(tail, min_overlap) cut to available."""
    length = min(max(tail, min_overlap), available)
    return np.linspace(1.0, 0.0, length)


class TemporalSmoothingStrategy(Strategy):
    Params = TemporalSmoothingParams

    def plan(self, ctx: PlanningContext) -> RequestPlan:
        return delay_plan(ctx, self.params.horizon)

    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        r = chunk.ready_tick
        first = r - chunk.start_tick
        tail = old_tail(staged, r)
        w_old = (
            blend_weights(len(tail), self.params.min_overlap, chunk.horizon - first)
            if tail
            else np.zeros(0)
        )
        writes = []
        for j in range(first, chunk.horizon):
            i = j - first
            new = chunk.actions[j]
            mine = Contribution(chunk.chunk_id, j, 1.0)
            if i >= len(w_old) or w_old[i] == 0.0:
                writes.append((chunk.predicted_tick(j), new, (mine,)))
                continue
            w = float(w_old[i])
            old = tail[min(i, len(tail) - 1)]  # past the tail's end: its last action
            value = w * old.value + (1.0 - w) * new
            provenance = tuple(
                Contribution(c.chunk_id, c.index, c.weight * w) for c in old.provenance
            )
            if w < 1.0:
                provenance += (Contribution(chunk.chunk_id, j, 1.0 - w),)
            writes.append((chunk.predicted_tick(j), value, provenance))
        staged.clear_from(r)
        for tick, value, provenance in writes:
            staged.put(tick, value, provenance)
