"""The collector: keeps the latest observation snapshot at the observation rate."""

from __future__ import annotations

import asyncio
from dataclasses import replace

import structlog

from rtvla.clock.base import Clock
from rtvla.core.types import Observation
from rtvla.interfaces.robot import Robot
from rtvla.runtime.stats import RunStats
from rtvla.trace.writer import TraceWriter

log = structlog.get_logger("rtvla.collector")


class Collector:
    def __init__(
        self, robot: Robot, clock: Clock, rate_hz: float, trace: TraceWriter, stats: RunStats
    ) -> None:
        self.robot = robot
        self.clock = clock
        self.period = 1.0 / rate_hz
        self.trace = trace
        self.stats = stats
        self.latest: Observation | None = None
        self._seq = 0
        self._waiters: list[tuple[float, int, asyncio.Future[Observation]]] = []
        self.episode = 0

    def reset(self, episode: int) -> None:
        self.latest = None
        self.episode = episode

    async def wait_for(
        self, received_after: float | None = None, newer_than: int = -1
    ) -> Observation:
        """The latest observation received at or after `received_after` with a sequence number
        above `newer_than`, waiting for the collector to take one if needed."""
        after = received_after if received_after is not None else -1e300
        obs = self.latest
        if obs is not None and obs.received >= after and obs.seq > newer_than:
            return obs
        fut: asyncio.Future[Observation] = asyncio.get_running_loop().create_future()
        self._waiters.append((after, newer_than, fut))
        return await fut

    async def observe_once(self) -> Observation:
        obs = await self.robot.observe()
        obs = replace(obs, seq=self._seq, received=self.clock.now())
        self._seq += 1
        self.latest = obs
        waiting, self._waiters = self._waiters, []
        for after, newer_than, fut in waiting:
            if fut.done():
                continue
            if obs.received >= after and obs.seq > newer_than:
                fut.set_result(obs)
            else:
                self._waiters.append((after, newer_than, fut))
        self.trace.observation(obs, self.episode)
        return obs

    async def run(self, until: float | None = None) -> None:
        """Observe until stopped; with `until`, no observation is taken at or after it."""
        timer = self.clock.timer()
        start = self.clock.now()
        n = 0
        try:
            while True:
                try:
                    await self.observe_once()
                except asyncio.CancelledError:
                    raise
                except Exception as exc:
                    self.stats.errors += 1
                    self.trace.event("error", source="collector", error=repr(exc))
                    log.error("observation failed", error=repr(exc))
                n += 1
                deadline = start + n * self.period
                now = self.clock.now()
                if deadline < now:  # overran: skip to the next period, never burst
                    n = int((now - start) / self.period) + 1
                    deadline = start + n * self.period
                if until is not None and deadline >= until:
                    await timer.wait_until(until)
                    return
                await timer.wait_until(deadline)
        finally:
            timer.close()
