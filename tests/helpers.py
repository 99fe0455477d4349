"""Shared helpers for agent tests: configs for the kinematic robot and the scripted policy."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path
from typing import Any

from rtvla.config.loading import validate
from rtvla.runtime.agent import Agent, RunResult
from rtvla.trace.writer import read_trace

BASE: dict[str, Any] = {
    "name": "test",
    "seed": 0,
    "duration_s": 4.0,
    "clock": {"kind": "virtual", "model_latency": {"kind": "normal", "ms": 60, "std_ms": 8}},
    "rates": {"observation_hz": 30, "inference_hz": None, "publish_hz": 50},
    "robot": {
        "name": "kinematic",
        "params": {
            "dof": 6,
            "command_delay": {"kind": "normal", "mean_ms": 15.3, "std_ms": 5.4},
            "feedback_delay": {"kind": "normal", "mean_ms": 26.4, "std_ms": 6.2},
        },
    },
    "policy": {"name": "scripted", "params": {"horizon": 25}},
    "strategy": {"name": "naive_async"},
    "sampler": {"name": "euler", "params": {"steps": 5}},
    "status": {"enabled": False},
}


def merge(base: dict, patch: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in patch.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def make_config(**patch: Any):
    return validate(merge(BASE, patch))


def run_agent(run_dir: Path, **patch: Any) -> RunResult:
    return Agent(make_config(**patch), run_dir=run_dir).run()


def trace(run_dir: Path) -> dict[str, list[dict]]:
    return {
        kind: read_trace(run_dir, kind)
        for kind in ("observations", "requests", "chunks", "actions", "events")
    }


_SENTINEL = """
import signal, sys, time
rate = float(sys.argv[1])
period, t0, k, missed = 1.0 / rate, time.monotonic(), 0, 0

def report(*_):
    print(missed, flush=True)
    sys.exit(0)

signal.signal(signal.SIGTERM, report)
while time.monotonic() < t0 + 120:
    delay = t0 + k * period - time.monotonic()
    if delay > 0:
        time.sleep(delay)
    latest = int((time.monotonic() - t0) / period)
    if latest > k:
        missed += latest - k
        k = latest
    k += 1
report()
"""


class PauseSentinel:
    """A bare `time.sleep` deadline loop in its own process while a real-time test runs.

    This VM pauses as a whole at times (tens of ms, in bursts); no publisher keeps its ticks
    through that. The ticks the sentinel misses measure those pauses, so a test can tell the
    machine's losses from the publisher's own.
    """

    def __init__(self, rate: float) -> None:
        self.args = [sys.executable, "-c", _SENTINEL, str(rate)]
        self.missed = 0

    def __enter__(self) -> PauseSentinel:
        self._proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, text=True)
        return self

    def __exit__(self, *exc: object) -> None:
        self._proc.terminate()
        out, _ = self._proc.communicate(timeout=30)
        self.missed = int(out.strip() or 0)


def bare_publisher(clock, buffer, robot, dim: int = 2, rate_hz: float = 50.0):
    """A Publisher on its own (no agent): naive_async holds, no trace, fresh stats."""
    from rtvla.core.history import PublishedHistory
    from rtvla.core.ticks import TickGrid
    from rtvla.interfaces.strategy import StrategyContext
    from rtvla.plugins.factory import build_strategy
    from rtvla.runtime.publisher import Publisher
    from rtvla.runtime.stats import RunStats
    from rtvla.trace.writer import TraceWriter

    grid = TickGrid(0.0, rate_hz)
    return Publisher(
        clock=clock,
        grid=grid,
        buffer=buffer,
        history=PublishedHistory(),
        strategy=build_strategy("naive_async", {}, StrategyContext(10, dim, grid)),
        robot=robot,
        trace=TraceWriter(None),
        stats=RunStats(),
    )
