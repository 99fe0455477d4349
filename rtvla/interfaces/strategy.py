"""Execution strategies: what goes into a request, how a chunk merges, what a hold is.

The contract, in the order the core calls it:
- `earliest_request_tick(buffer)` gates when the next request may be sent;
- `plan(ctx)` builds the request from a `PlanningContext` (current tick and time, the
  observation and its age, the delay estimate that counts that age, recent latencies in
  seconds, the buffer and the published history);
- `merge(chunk, staged)` stages the chunk's writes; the core commits them atomically, so a
  strategy that raises leaves the buffer as it was, and the staged provenance is the record of
  where each action was placed;
- `on_publish(action)` after every tick that went out, `on_chunk_rejected(...)` when a reply
  failed validation;
- `hold(tick, last)` for a tick the buffer has nothing for, once something was published.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from pydantic import BaseModel

from rtvla.core.buffer import BufferView, StagedWrites
from rtvla.core.history import PublishedHistory
from rtvla.core.ticks import TickGrid
from rtvla.core.types import Chunk, Observation, PublishedAction, RequestPlan
from rtvla.interfaces.base import Plugin


@dataclass(frozen=True)
class StrategyContext:
    """What is fixed for a run: chunk sizes, the tick grid and the two periods.

    `horizon` is a chunk's length on the publish grid (what `merge` sees), `model_horizon` the
    policy's H (what the sampler and a prefix see); they are equal when the policy's action
    period equals the publish period.
    """

    horizon: int
    action_dim: int
    grid: TickGrid
    model_horizon: int | None = None
    action_period: float | None = None

    @property
    def steps_per_action(self) -> float:
        """Publish ticks per policy action (1.0 when the periods match)."""
        if self.action_period is None:
            return 1.0
        return self.action_period * self.grid.rate_hz


@dataclass(frozen=True)
class LatencyEstimate:
    """Recent latencies in seconds and the round trip the next request is expected to take."""

    expected_roundtrip_s: float
    recent_roundtrip_s: tuple[float, ...] = ()
    recent_model_s: tuple[float, ...] = ()


@dataclass(frozen=True)
class PlanningContext:
    """Everything a strategy may read when it plans one request."""

    obs: Observation
    now: float
    now_tick: int  # the first tick not yet due
    start_tick: int  # k0: the first tick after the observation's stamp
    delay: int  # estimated d in ticks, counting this observation's age
    latency: LatencyEstimate
    buffer: BufferView
    history: PublishedHistory
    strategy: StrategyContext
    extra: dict = field(default_factory=dict)

    @property
    def obs_age_s(self) -> float:
        return self.now - self.obs.stamp

    @property
    def grid(self) -> TickGrid:
        return self.strategy.grid

    def committed(self, tick: int) -> np.ndarray | None:
        """What the robot gets at `tick` as things stand: published, else still buffered."""
        published = self.history.get(tick)
        if published is not None:
            return published.value
        entry = self.buffer.get(tick)
        return None if entry is None else entry.value

    def model_tick(self, index: int) -> float:
        """The (possibly fractional) tick action `index` of the new chunk is due at."""
        return self.start_tick + index * self.strategy.steps_per_action

    def committed_at(self, tick: float) -> np.ndarray | None:
        """`committed` at a fractional tick, linear between the two ticks around it."""
        lo = math.floor(tick + 1e-9)
        a = self.committed(lo)
        f = tick - lo
        if a is None or f < 1e-9:
            return a
        b = self.committed(lo + 1)
        return None if b is None else (1.0 - f) * a + f * b

    def committed_prefix(self) -> tuple[np.ndarray, np.ndarray]:
        """Y (H, D) on the policy's action grid and its validity mask: what is published or
        committed for each of the new chunk's actions (RTC's prefix, Legato's previous plan)."""
        h = self.strategy.model_horizon or self.strategy.horizon
        prefix = np.zeros((h, self.strategy.action_dim))
        valid = np.zeros(h, dtype=bool)
        for i in range(h):
            value = self.committed_at(self.model_tick(i))
            if value is not None:
                prefix[i] = value
                valid[i] = True
        return prefix, valid

    def delay_in_actions(self) -> int:
        """d in the policy's action indices (what the sampler's masks count)."""
        return math.ceil(self.delay / self.strategy.steps_per_action - 1e-9)


class Strategy(Plugin, abc.ABC):
    """Decides requests and stages chunk merges into the tick-keyed buffer.

    `requires` names backend features the strategy cannot work without; `fresh_observation`
    makes the inference loop wait for an observation received after the request time (a
    synchronous robot that stopped must be observed after it stopped).
    """

    requires: ClassVar[frozenset[str]] = frozenset()
    fresh_observation: ClassVar[bool] = False

    def __init__(self, params: BaseModel, ctx: StrategyContext) -> None:
        self.params = params
        self.ctx = ctx

    def reset(self) -> None:
        """Forget any state from a previous episode."""

    def earliest_request_tick(self, buffer: BufferView) -> int | None:
        """The tick before which no request may be sent (None: only the inference rate gates)."""
        return None

    @abc.abstractmethod
    def plan(self, ctx: PlanningContext) -> RequestPlan: ...

    @abc.abstractmethod
    def merge(self, chunk: Chunk, staged: StagedWrites) -> None:
        """Stage the chunk's actions (never at ticks already published); the core commits."""

    def on_publish(self, action: PublishedAction) -> None:
        """Called after every published tick (holds included)."""

    def on_chunk_rejected(self, request_id: int, reason: str) -> None:
        """Called when a reply failed validation; the buffer is unchanged."""

    def hold(self, tick: int, last: PublishedAction) -> np.ndarray:
        """The command for a tick the buffer has nothing for: the last command by default."""
        return last.value
