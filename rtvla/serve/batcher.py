"""The request queue in front of the model: windowed batching in fair order.

Each connection's requests wait in its own FIFO. A batch takes at most one request per
connection per round, connections ordered by the age of their oldest waiting request, so a
client that sends fast cannot starve the others. A batch leaves when it is full, when every
connected client has a request waiting (a lone robot never waits for the window), or when
the oldest request has waited `window_s`. The model runs in one worker thread, so the event
loop keeps reading, validating and answering while it computes (a backend whose recent batches
all took under `inline_below_s` runs on the loop: the hand-off would cost more).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

from rtvla.serve.engine import Engine, Outcome
from rtvla.serve.requests import ParsedRequest


@dataclass
class _Waiting:
    parsed: ParsedRequest
    future: asyncio.Future
    enqueued: float = field(default_factory=time.perf_counter)


class Batcher:
    def __init__(
        self,
        engine: Engine,
        *,
        window_s: float,
        max_batch: int,
        clients: Callable[[], int],
        inline: bool = False,
        inline_below_s: float = 0.0,
    ) -> None:
        self.engine = engine
        self.window_s = window_s
        self.max_batch = max_batch
        self.clients = clients
        self.inline = inline
        self.inline_below_s = inline_below_s
        self._recent: deque[float] = deque(maxlen=16)  # engine seconds of recent batches
        self._queues: dict[int, deque[_Waiting]] = {}
        self._wake = asyncio.Event()
        self._pool = None if inline else ThreadPoolExecutor(1, thread_name_prefix="rtvla-serve")
        self._task: asyncio.Task | None = None
        self._busy = False  # a batch is running (on the loop or in the worker)
        self.batches = 0
        self.batch_sizes: list[int] = []

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run(), name="rtvla-batcher")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for q in self._queues.values():
            for w in q:
                if not w.future.done():
                    w.future.set_exception(ConnectionError("server stopping"))
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    async def submit(self, conn_id: int, parsed: ParsedRequest) -> tuple[Outcome, float]:
        """Queue one request; returns its outcome and how long it waited (seconds).

        When the model is idle, nothing waits and no other request could join a batch (one
        client, or batching off), the request runs at once without the queue's hand-off.
        """
        if not self._busy and not self._pending() and (self.max_batch == 1 or self.clients() <= 1):
            self._busy = True
            try:
                outcome = (await self._execute([parsed]))[0]
            finally:
                self._busy = False
                self._wake.set()
            self._note(1)
            return outcome, 0.0
        waiting = _Waiting(parsed, asyncio.get_running_loop().create_future())
        self._queues.setdefault(conn_id, deque()).append(waiting)
        self._wake.set()
        return await waiting.future

    async def _execute(self, items: list[ParsedRequest]) -> list[Outcome]:
        try:
            if self.inline or self._fast():
                outcomes, compute_s = self._timed_run(items)
            else:
                loop = asyncio.get_running_loop()
                outcomes, compute_s = await loop.run_in_executor(self._pool, self._timed_run, items)
        except Exception as exc:  # the engine reports per-request errors itself
            return [Outcome(error=f"{type(exc).__name__}: {exc}") for _ in items]
        self._recent.append(compute_s)  # compute only: a slow hand-off must not count
        return outcomes

    def _timed_run(self, items: list[ParsedRequest]) -> tuple[list[Outcome], float]:
        start = time.perf_counter()
        outcomes = self.engine.run(items)
        return outcomes, time.perf_counter() - start

    def _note(self, size: int) -> None:
        self.batches += 1
        self.batch_sizes.append(size)

    def drop(self, conn_id: int) -> None:
        """A connection went away: its waiting requests are cancelled."""
        for w in self._queues.pop(conn_id, ()):
            w.future.cancel()

    def _fast(self) -> bool:
        """Recent batches were so short that a thread hand-off would cost more than they do
        (a test policy, a cached reply): the median of the last 16; the first few go to the
        thread."""
        if self.inline_below_s <= 0 or len(self._recent) < 4:
            return False
        return sorted(self._recent)[len(self._recent) // 2] < self.inline_below_s

    def _pending(self) -> int:
        return sum(len(q) for q in self._queues.values())

    def _oldest(self) -> float | None:
        heads = [q[0].enqueued for q in self._queues.values() if q]
        return min(heads) if heads else None

    def _take(self) -> list[_Waiting]:
        batch: list[_Waiting] = []
        while len(batch) < self.max_batch:
            heads = sorted((q[0].enqueued, cid) for cid, q in self._queues.items() if q)
            if not heads:
                break
            for _, cid in heads[: self.max_batch - len(batch)]:
                batch.append(self._queues[cid].popleft())
        for cid in [cid for cid, q in self._queues.items() if not q]:
            del self._queues[cid]
        return batch

    async def _run(self) -> None:
        while True:
            oldest = self._oldest()
            if oldest is None or self._busy:
                self._wake.clear()
                await self._wake.wait()
                continue
            waiting_clients = sum(1 for q in self._queues.values() if q)
            full = self._pending() >= self.max_batch or waiting_clients >= self.clients()
            remaining = oldest + self.window_s - time.perf_counter()
            if not full and remaining > 0:
                self._wake.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self._wake.wait(), remaining)
                continue
            batch = [w for w in self._take() if not w.future.done()]
            if not batch:
                continue
            started = time.perf_counter()
            self._busy = True
            try:
                outcomes = await self._execute([w.parsed for w in batch])
            finally:
                self._busy = False
            self._note(len(batch))
            for w, outcome in zip(batch, outcomes, strict=True):
                if not w.future.done():
                    w.future.set_result((outcome, started - w.enqueued))
