"""The watchdog: how long since the last fresh chunk, and what that means for the robot.

Past `degraded_after_s` without a fresh chunk the publisher holds (it stops executing what is
left of old plans) and `/status` says `degraded`; past `stop_after_s` the episode stops. The
clock starts at the episode's start, so a policy that never answers is caught too.
"""

from __future__ import annotations

from rtvla.config.models import WatchdogConfig

OK, DEGRADED, STOP = "ok", "degraded", "stop"


class Watchdog:
    def __init__(self, config: WatchdogConfig) -> None:
        self.config = config
        self.last_fresh = 0.0

    def reset(self, now: float) -> None:
        self.last_fresh = now

    def fresh(self, now: float) -> None:
        """A chunk was accepted into the buffer."""
        self.last_fresh = now

    def state(self, now: float) -> str:
        quiet = now - self.last_fresh
        c = self.config
        if c.stop_after_s is not None and quiet >= c.stop_after_s:
            return STOP
        if c.degraded_after_s is not None and quiet >= c.degraded_after_s:
            return DEGRADED
        return OK
