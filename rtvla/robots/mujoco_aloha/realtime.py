"""Real-clock physics: a thread that keeps the sim at wall-clock time, off the event loop.

MuJoCo releases the GIL while it steps, so the thread costs the event loop little; it holds
the core's lock only for a few steps at a time, so an observation or command never waits long.
The lag (wall time minus sim time after each catch-up) is recorded for the run's summary.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable

import numpy as np

from rtvla.robots.mujoco_aloha.sim import SimCore


class RealtimePhysics:
    def __init__(
        self,
        core: SimCore,
        lock: threading.Lock,
        now: Callable[[], float],
        slice_steps: int = 5,
    ) -> None:
        self.core = core
        self.lock = lock
        self.now = now
        self.slice_steps = slice_steps
        self.lag: collections.deque[float] = collections.deque(maxlen=200_000)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mujoco-physics", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        core, dt = self.core, self.core.dt
        try:
            while not self._stop.is_set():
                target = self.now()
                with self.lock:
                    core.advance_to(target, self.slice_steps)
                    sim_t = core.time
                now = self.now()
                behind = now - sim_t
                if behind >= dt:  # still catching up: record and continue at once
                    self.lag.append(behind)
                    continue
                self.lag.append(max(0.0, target - sim_t))
                wait = sim_t + dt - self.now()
                if wait > 0:
                    time.sleep(wait)
        except BaseException as exc:  # surfaced by the driver on its next call
            self.error = exc

    def clear_lag(self) -> None:
        """Start the lag statistics afresh (at an episode start)."""
        self.lag.clear()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._thread = None

    def lag_stats(self) -> dict:
        if not self.lag:
            return {"p50_ms": None, "p99_ms": None, "max_ms": None}
        arr = np.asarray(self.lag) * 1000.0
        return {
            "p50_ms": float(np.percentile(arr, 50)),
            "p99_ms": float(np.percentile(arr, 99)),
            "max_ms": float(arr.max()),
        }
