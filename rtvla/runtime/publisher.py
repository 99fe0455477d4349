"""The publisher: one command per control tick, scheduled by absolute deadlines."""

from __future__ import annotations

import numpy as np
import structlog

from rtvla.clock.base import Clock
from rtvla.core.buffer import ActionBuffer
from rtvla.core.ticks import TickGrid
from rtvla.core.types import PublishedAction
from rtvla.interfaces.robot import Robot
from rtvla.interfaces.strategy import Strategy
from rtvla.runtime.collector import Collector
from rtvla.runtime.stats import RunStats
from rtvla.trace.writer import TraceWriter

log = structlog.get_logger("rtvla.publisher")


class Publisher:
    """Publishes tick k at t0 + k*h (never `sleep(h)`, so no drift) and records lateness.

    A wake-up later than the next tick's due time skips the ticks whose time has passed (they
    are recorded as missed, never published late).
    """

    def __init__(
        self,
        *,
        clock: Clock,
        grid: TickGrid,
        buffer: ActionBuffer,
        strategy: Strategy,
        robot: Robot,
        collector: Collector,
        trace: TraceWriter,
        stats: RunStats,
    ) -> None:
        self.clock = clock
        self.grid = grid
        self.buffer = buffer
        self.strategy = strategy
        self.robot = robot
        self.collector = collector
        self.trace = trace
        self.stats = stats
        self.last: PublishedAction | None = None
        self.episode = 0
        self.next_tick: int | None = None
        self._hold_start = 0

    def reset(self, episode: int) -> None:
        self.episode = episode
        self.last = None

    def _hold_value(self, tick: int) -> np.ndarray:
        obs = self.collector.latest
        state = obs.state if obs is not None else np.zeros(self.buffer.action_dim)
        return np.asarray(self.strategy.hold(tick, self.last, state), dtype=np.float64)

    def publish(self, tick: int) -> PublishedAction:
        entry = self.buffer.take(tick)
        if entry is not None:
            value, provenance, hold = entry.value, entry.provenance, False
        else:
            value, provenance, hold = self._hold_value(tick), (), True
        published = self.clock.now()
        self.robot.command(value, published)
        action = PublishedAction(tick, self.grid.due(tick), published, value, provenance, hold)
        self._note_hold_run(action)
        self.last = action
        self.stats.ticks_published += 1
        self.stats.holds += hold
        self.stats.publish_lateness.append(action.lateness)
        self.stats.buffer_depth = len(self.buffer)
        self.trace.action(action, self.episode)
        return action

    def _note_hold_run(self, action: PublishedAction) -> None:
        was_holding = self.last is not None and self.last.hold
        if action.hold and not was_holding:
            self._hold_start = action.tick
            self.trace.event("hold_start", tick=action.tick)
        elif not action.hold and was_holding:
            self.trace.event("hold_end", tick=action.tick, held=action.tick - self._hold_start)

    def _count_missed(self, first: int, count: int) -> None:
        if count > 0:
            self.stats.missed_ticks += count
            self.trace.event("missed_ticks", first=first, count=count)

    async def run(self, until: float | None = None) -> None:
        """Publish until stopped; with `until`, ticks due at or after it are not published."""
        timer = self.clock.timer()
        tick = max(0, self.grid.first_tick_at_or_after(self.clock.now()))  # tick 0 is t0
        if self.buffer.last_published_tick is not None:
            tick = max(tick, self.buffer.last_published_tick + 1)
        # The first tick that is not the run's own (due at or after `until`).
        end = None if until is None else self.grid.first_tick_at_or_after(until)
        try:
            while True:
                self.next_tick = tick
                if end is not None and tick >= end:
                    await timer.wait_until(until)
                    return
                await timer.wait_until(self.grid.due(tick))
                latest = self.grid.latest_due(self.clock.now())
                if end is not None and latest >= end:  # woke past the end of the run
                    self._count_missed(tick, end - tick)
                    return
                if latest > tick:
                    self._count_missed(tick, latest - tick)
                    tick = latest
                self.publish(tick)
                tick += 1
        finally:
            timer.close()
