"""The publisher's tick accounting when the machine pauses it past one or more deadlines."""

from __future__ import annotations

import numpy as np
import pytest

from rtvla.clock.base import Timer
from rtvla.clock.virtual import VirtualClock
from rtvla.core.buffer import ActionBuffer
from rtvla.core.ticks import TickGrid
from tests.helpers import bare_publisher


class PausingClock(VirtualClock):
    """Virtual time in which the wait for one deadline overshoots it, as a VM pause does."""

    def __init__(self, pause_at: float, pause_s: float) -> None:
        super().__init__()
        self.pause_at, self.pause_s = pause_at, pause_s

    def timer(self) -> Timer:
        inner, clock = super().timer(), self

        class _Late(Timer):
            async def wait_until(self, deadline: float) -> None:
                if abs(deadline - clock.pause_at) < 1e-9:
                    deadline += clock.pause_s
                await inner.wait_until(deadline)

        return _Late()


class RecordingRobot:
    """A driver that names a safe hold (its setpoint), so every tick gets a command."""

    def __init__(self) -> None:
        self.commands: list[float] = []

    def safe_hold_command(self) -> np.ndarray:
        return np.zeros(2)

    def command(self, value: np.ndarray, t: float) -> None:
        self.commands.append(t)


def run_publisher(pause_tick: int, pause_s: float, until: float = 1.0):
    grid = TickGrid(0.0, 50.0)
    clock = PausingClock(grid.due(pause_tick), pause_s)
    robot = RecordingRobot()
    publisher = bare_publisher(clock, ActionBuffer(2), robot)
    published: list[int] = []
    original = publisher.publish
    publisher.publish = lambda tick: published.append(tick) or original(tick)
    clock.run(lambda: publisher.run(until=until))
    return published, publisher.stats, robot


def test_a_pause_mid_run_skips_the_passed_ticks_and_keeps_the_grid():
    published, stats, robot = run_publisher(pause_tick=10, pause_s=0.05)  # 2.5 periods late
    assert stats.missed_ticks == 2  # ticks 10 and 11 passed while paused
    assert published == [*range(10), *range(12, 50)]
    assert len(robot.commands) == len(published) == stats.ticks_published


@pytest.mark.parametrize(
    ("pause_s", "expected", "missed"),
    [
        (0.03, [*range(48), 49], 1),  # wakes at 0.99 s: tick 49 (0.98 s) is still the run's
        (0.1, list(range(48)), 2),  # wakes after the end (1.0 s): 48 and 49 passed
        (0.5, list(range(48)), 2),
    ],
)
def test_a_pause_near_the_end_counts_only_the_run_s_own_ticks(pause_s, expected, missed):
    published, stats, _ = run_publisher(pause_tick=48, pause_s=pause_s)
    assert published == expected  # nothing due at or after the end is published
    assert stats.missed_ticks == missed
    assert stats.ticks_published + stats.missed_ticks == 50  # the run's grid, never more
