"""Running statistics the status endpoint and the run summary report."""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

WINDOW = 200_000


def _percentiles(values: deque[float], scale: float = 1000.0) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p99": None, "max": None}
    arr = np.asarray(values) * scale
    return {
        "p50": float(np.percentile(arr, 50)),
        "p99": float(np.percentile(arr, 99)),
        "max": float(arr.max()),
    }


@dataclass
class EpisodeResult:
    episode: int
    seed: int
    success: bool
    reward: float
    elapsed_s: float
    reason: str

    def to_json(self) -> dict:
        return self.__dict__.copy()


@dataclass
class RunStats:
    started_wall: float = field(default_factory=time.monotonic)
    ticks_published: int = 0
    holds: int = 0
    missed_ticks: int = 0
    no_command_ticks: int = 0  # nothing valid to send yet and no driver safe hold
    between_episode_ticks: int = 0  # due while the robot was being reset
    chunks_received: int = 0
    requests_sent: int = 0
    errors: int = 0
    # Percentiles cover the most recent samples, so memory and /status cost stay bounded on a
    # robot that runs for hours (200,000 ticks: 400 s at 500 Hz, 67 min at 50 Hz).
    publish_lateness: deque[float] = field(default_factory=lambda: deque(maxlen=WINDOW))
    inference_latency: deque[float] = field(default_factory=lambda: deque(maxlen=WINDOW))
    buffer_depth: int = 0
    health: str = "ok"  # "degraded" while the watchdog sees no fresh chunks
    counters: dict[str, int] = field(default_factory=dict)
    episodes: list[EpisodeResult] = field(default_factory=list)

    def count(self, name: str, n: int = 1) -> None:
        self.counters[name] = self.counters.get(name, 0) + n

    def uptime_s(self) -> float:
        return time.monotonic() - self.started_wall

    def snapshot(self) -> dict:
        inference = _percentiles(self.inference_latency)
        successes = sum(e.success for e in self.episodes)
        return {
            "uptime_s": self.uptime_s(),
            "health": self.health,
            "clips": {
                k.removeprefix("clips_"): v
                for k, v in self.counters.items()
                if k.startswith("clips_")
            },
            "ticks_published": self.ticks_published,
            "holds": self.holds,
            "missed_ticks": self.missed_ticks,
            "no_command_ticks": self.no_command_ticks,
            "between_episode_ticks": self.between_episode_ticks,
            "ticks_due": self.ticks_published
            + self.missed_ticks
            + self.no_command_ticks
            + self.between_episode_ticks,
            "publish_lateness_ms": _percentiles(self.publish_lateness),
            "inference_latency_ms": {"p50": inference["p50"], "p99": inference["p99"]},
            "requests_sent": self.requests_sent,
            "chunks_received": self.chunks_received,
            "chunks_rejected": self.counters.get("chunks_rejected", 0),
            "buffer_depth": self.buffer_depth,
            "errors": self.errors,
            "counters": dict(self.counters),
            "episodes": len(self.episodes),
            "successes": successes,
        }
