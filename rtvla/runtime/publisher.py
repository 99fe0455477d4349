"""The publisher: one command per control tick, scheduled by absolute deadlines.

Every tick of the run is accounted for exactly once: published (from the buffer, or a hold
that repeats the last published command), missed (the loop woke too late), no command (nothing
valid was ever sent this episode and the driver names no safe hold), or between episodes (the
robot was being reset). A runtime never invents a command: no zeros, no state-as-command.
"""

from __future__ import annotations

import numpy as np
import structlog

from rtvla.clock.base import Clock
from rtvla.core.buffer import ActionBuffer
from rtvla.core.history import PublishedHistory
from rtvla.core.ticks import TickGrid
from rtvla.core.types import Contribution, PublishedAction
from rtvla.interfaces.robot import Robot
from rtvla.interfaces.strategy import Strategy
from rtvla.runtime.errors import EpisodeStop
from rtvla.runtime.safety import SafetyEnvelope
from rtvla.runtime.stats import RunStats
from rtvla.runtime.watchdog import DEGRADED, OK, STOP, Watchdog
from rtvla.trace.writer import TraceWriter

log = structlog.get_logger("rtvla.publisher")

Command = tuple[np.ndarray, tuple[Contribution, ...], bool]  # value, provenance, hold


class Publisher:
    """Publishes tick k at t0 + k*h (never `sleep(h)`, so no drift) and records lateness.

    A wake-up later than the next tick's due time skips the ticks whose time has passed (they
    are recorded as missed, never published late). One publisher serves the whole run, so the
    ticks between episodes are counted too.
    """

    def __init__(
        self,
        *,
        clock: Clock,
        grid: TickGrid,
        buffer: ActionBuffer,
        history: PublishedHistory,
        strategy: Strategy,
        robot: Robot,
        trace: TraceWriter,
        stats: RunStats,
        envelope: SafetyEnvelope | None = None,
        watchdog: Watchdog | None = None,
    ) -> None:
        self.clock = clock
        self.envelope = envelope
        self.watchdog = watchdog
        self.grid = grid
        self.buffer = buffer
        self.history = history
        self.strategy = strategy
        self.robot = robot
        self.trace = trace
        self.stats = stats
        self.last: PublishedAction | None = None
        self.episode = 0
        self.next_tick: int | None = None  # the first tick not yet accounted for
        self._hold_start = 0
        self._no_command: tuple[int, int] | None = None  # (first, count) of the current run

    def reset(self, episode: int) -> None:
        """A new episode: nothing published in it yet (the last episode's command is not
        this one's: the robot was reset)."""
        self.episode = episode
        self.last = None
        self.stats.health = OK
        if self.envelope is not None:
            self.envelope.reset()
        if self.watchdog is not None:
            self.watchdog.reset(self.clock.now())

    # --- one tick ------------------------------------------------------------------------

    def _check_watchdog(self) -> None:
        if self.watchdog is None:
            return
        state = self.watchdog.state(self.clock.now())
        if state == STOP:
            self.trace.event("watchdog_stop", episode=self.episode)
            raise EpisodeStop(
                "watchdog", f"no fresh chunk for {self.watchdog.config.stop_after_s} s"
            )
        if state != self.stats.health:
            self.trace.event(f"watchdog_{'degraded' if state == DEGRADED else 'recovered'}")
            log.warning("watchdog", state=state)
            self.stats.health = state

    def _command_for(self, tick: int) -> Command | None:
        entry = self.buffer.take(tick)
        if entry is not None and self.stats.health != DEGRADED:
            return entry.value, entry.provenance, False
        if self.last is not None:
            value = self._strategy_hold(tick)
            if self.envelope is not None:
                value = self.envelope.hold_target(value)
            return value, (), True
        safe = self.robot.safe_hold_command()
        if safe is not None:
            self.trace.event("safe_hold", tick=tick, episode=self.episode)
            return np.asarray(safe, dtype=np.float64), (), True
        return None

    def _strategy_hold(self, tick: int) -> np.ndarray:
        """The strategy's hold; if its code raises, the last command (and the error is
        reported): a plugin bug must not leave the robot without a command mid-motion."""
        assert self.last is not None
        try:
            return np.asarray(self.strategy.hold(tick, self.last), dtype=np.float64)
        except Exception as exc:
            self._plugin_error("hold", exc)
            return self.last.value

    def _plugin_error(self, hook: str, exc: Exception) -> None:
        self.stats.errors += 1
        self.stats.count("strategy_hook_errors")
        self.trace.event("error", source=f"strategy.{hook}", error=repr(exc))
        log.error("strategy hook failed", hook=hook, error=repr(exc))

    def _limited(self, command: Command | None) -> tuple[Command | None, tuple[str, ...]]:
        """The command as the safety envelope lets it out (None: nothing safe to send), and
        why the envelope changed it."""
        if command is None or self.envelope is None:
            return command, ()
        value, provenance, hold = command
        verdict = self.envelope.apply(value)
        for reason in verdict.reasons:
            self.stats.count(f"clips_{reason}")
        if verdict.value is None:
            return None, verdict.reasons
        if verdict.hold:
            provenance, hold = (), True
        return (verdict.value, provenance, hold), verdict.reasons

    def publish(self, tick: int) -> PublishedAction | None:
        self._check_watchdog()
        command, clipped = self._limited(self._command_for(tick))
        if command is None:
            self._note_no_command(tick)
            return None
        self._flush_no_command()
        value, provenance, hold = command
        published = self.clock.now()
        self.robot.command(value, published)
        action = PublishedAction(
            tick, self.grid.due(tick), published, value, provenance, hold, clipped
        )
        self._note_hold_run(action)
        self.last = action
        self.history.record(action)
        self.stats.ticks_published += 1
        self.stats.holds += hold
        self.stats.publish_lateness.append(action.lateness)
        self.stats.buffer_depth = len(self.buffer)
        self.trace.action(action, self.episode)
        try:
            self.strategy.on_publish(action)
        except Exception as exc:
            self._plugin_error("on_publish", exc)
        return action

    def _note_hold_run(self, action: PublishedAction) -> None:
        was_holding = self.last is not None and self.last.hold
        if action.hold and not was_holding:
            self._hold_start = action.tick
            self.trace.event("hold_start", tick=action.tick)
        elif not action.hold and was_holding:
            self.trace.event("hold_end", tick=action.tick, held=action.tick - self._hold_start)

    def _note_no_command(self, tick: int) -> None:
        self.stats.no_command_ticks += 1
        if self._no_command is None:
            self._no_command = (tick, 1)
        else:
            first, count = self._no_command
            self._no_command = (first, count + 1)

    def _flush_no_command(self) -> None:
        if self._no_command is not None:
            first, count = self._no_command
            self.trace.ticks_unpublished("no_command", first, count, self.episode)
            self._no_command = None

    def _count_missed(self, first: int, count: int) -> None:
        if count > 0:
            self._flush_no_command()
            self.buffer.skip_to(first + count)
            self.stats.missed_ticks += count
            self.trace.ticks_unpublished("missed_ticks", first, count, self.episode)

    # --- the loop ------------------------------------------------------------------------

    def _first_tick(self) -> int:
        tick = max(0, self.grid.first_tick_at_or_after(self.clock.now()))  # tick 0 is t0
        if self.buffer.last_published_tick is not None:
            tick = max(tick, self.buffer.last_published_tick + 1)
        if self.next_tick is not None and tick > self.next_tick:
            gap = tick - self.next_tick
            self.stats.between_episode_ticks += gap
            self.trace.ticks_unpublished("between_episodes", self.next_tick, gap, self.episode)
        elif self.next_tick is not None:
            tick = self.next_tick
        return tick

    async def run(self, until: float | None = None) -> None:
        """Publish until stopped; with `until`, ticks due at or after it are not published."""
        timer = self.clock.timer()
        tick = self._first_tick()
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
                    self.next_tick = end
                    return
                if latest > tick:
                    self._count_missed(tick, latest - tick)
                    tick = latest
                self.publish(tick)
                tick += 1
                self.next_tick = tick
        finally:
            self._flush_no_command()
            timer.close()
