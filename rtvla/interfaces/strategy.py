"""Execution strategies: what goes into a request, how a chunk merges, what a hold is."""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from pydantic import BaseModel

from rtvla.core.buffer import ActionBuffer
from rtvla.core.ticks import TickGrid
from rtvla.core.types import Chunk, Observation, PublishedAction, RequestPlan
from rtvla.interfaces.base import Plugin


@dataclass(frozen=True)
class StrategyContext:
    horizon: int
    action_dim: int
    grid: TickGrid


class Strategy(Plugin, abc.ABC):
    """Decides requests and merges chunks into the tick-keyed buffer.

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

    def earliest_request_tick(self, buffer: ActionBuffer) -> int | None:
        """The tick before which no request may be sent (None: only the inference rate gates)."""
        return None

    @abc.abstractmethod
    def plan(
        self, obs: Observation, start_tick: int, buffer: ActionBuffer, delay_estimate: int
    ) -> RequestPlan: ...

    @abc.abstractmethod
    def merge(self, chunk: Chunk, buffer: ActionBuffer) -> None:
        """Write the chunk's actions into the buffer (never at ticks already published)."""

    def hold(self, tick: int, last: PublishedAction | None, state: np.ndarray) -> np.ndarray:
        """The command for a tick the buffer has nothing for: the last command by default."""
        if last is not None:
            return last.value
        return np.asarray(state, dtype=np.float64)
