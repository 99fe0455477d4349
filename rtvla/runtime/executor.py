"""Where policy compute runs, so it never blocks the event loop.

- `InlineRunner` (virtual clock): compute inline, then sleep the modelled latency in virtual
  time. Deterministic.
- `ThreadRunner` (real clock): one worker thread. Right for GPU models, whose compute releases
  the GIL.
- `ProcessRunner` (real clock): the backend is built in a spawned worker process, so CPU-bound
  Python work cannot take the GIL from the publisher; optional CPU pinning and torch thread
  count.
- `RemoteRunner`: the backend's own async call (a websocket server elsewhere).
"""

from __future__ import annotations

import abc
import asyncio
import multiprocessing
import os
import sys
import time
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass

from rtvla.clock.base import Clock
from rtvla.core.types import PolicyReply, PolicyRequest
from rtvla.interfaces.policy import PolicyBackend, PolicySpec
from rtvla.runtime.model_latency import ModelLatency
from rtvla.scheduling import lower_priority, make_thread_normal


@dataclass(frozen=True)
class RunnerResult:
    reply: PolicyReply
    compute_s: float  # time spent computing (measured, or modelled in virtual time)
    queue_s: float  # time waiting for the executor before compute started
    transfer_s: float | None  # time moving request and reply (None: not applicable)


class Runner(abc.ABC):
    name: str

    @abc.abstractmethod
    async def infer(self, request: PolicyRequest) -> RunnerResult: ...

    async def start(self) -> None:  # noqa: B027 - optional hook
        """Warm up (build a worker, load weights)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Shut the worker down."""


class InlineRunner(Runner):
    name = "inline"

    def __init__(self, backend: PolicyBackend, clock: Clock, latency: ModelLatency) -> None:
        self.backend = backend
        self.clock = clock
        self.latency = latency

    async def infer(self, request: PolicyRequest) -> RunnerResult:
        start = time.perf_counter()
        reply = self.backend.infer(request)
        measured = time.perf_counter() - start
        modelled = self.latency.seconds(measured)
        await self.clock.sleep_until(self.clock.now() + modelled)
        return RunnerResult(reply, modelled, 0.0, None)


def _timed_infer(backend: PolicyBackend, request: PolicyRequest, submitted: float):
    started = time.perf_counter()
    reply = backend.infer(request)
    return reply, started - submitted, time.perf_counter() - started


class ThreadRunner(Runner):
    name = "thread"

    def __init__(
        self, backend: PolicyBackend, torch_threads: int | None = None, backend_chose: bool = False
    ) -> None:
        self.backend = backend
        set_torch_threads(torch_threads, backend_chose)
        self._pool: Executor = ThreadPoolExecutor(
            1, thread_name_prefix="rtvla-policy", initializer=make_thread_normal
        )

    async def infer(self, request: PolicyRequest) -> RunnerResult:
        loop = asyncio.get_running_loop()
        reply, queue_s, compute_s = await loop.run_in_executor(
            self._pool, _timed_infer, self.backend, request, time.perf_counter()
        )
        return RunnerResult(reply, compute_s, queue_s, 0.0)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


# --- subprocess worker -------------------------------------------------------------------

_WORKER_BACKEND: PolicyBackend | None = None


@dataclass(frozen=True)
class BackendRecipe:
    """How to build a backend in another process: plugin names, params and the robot spec."""

    policy: str
    policy_params: dict
    sampler: str | None
    sampler_params: dict
    spec: PolicySpec

    def build(self) -> PolicyBackend:
        from rtvla.plugins.factory import build_policy

        return build_policy(
            self.policy, self.policy_params, self.sampler, self.sampler_params, self.spec
        )


def default_worker_threads() -> int:
    """Leave one CPU to the event loop: intra-op threads on every core starve the publisher,
    and in a worker process they oversubscribe badly (measured: 10x slower calls on 2 cores;
    in a worker thread, 9.8 calls/s instead of 24.4 beside a 200 Hz publisher)."""
    return max(1, len(os.sched_getaffinity(0)) - 1)


def set_torch_threads(torch_threads: int | None, backend_chose: bool) -> None:
    """Torch's intra-op thread count for local compute: the executor's setting if given, else
    the backend's own choice, else one CPU fewer than this process may use."""
    if "torch" in sys.modules and (torch_threads or not backend_chose):
        import torch

        torch.set_num_threads(torch_threads or default_worker_threads())


def _worker_init(
    recipe: BackendRecipe, torch_threads: int | None, cpus: list[int] | None, nice: int
):
    global _WORKER_BACKEND
    make_thread_normal()
    lower_priority(nice)
    if cpus:
        os.sched_setaffinity(0, cpus)
    _WORKER_BACKEND = recipe.build()
    set_torch_threads(torch_threads, recipe.policy_params.get("torch_threads") is not None)


def _worker_infer(request: PolicyRequest):
    started_wall = time.time()
    started = time.perf_counter()
    assert _WORKER_BACKEND is not None
    reply = _WORKER_BACKEND.infer(request)
    return reply, started_wall, time.perf_counter() - started


def _worker_ping() -> int:
    return os.getpid()


class ProcessRunner(Runner):
    name = "process"

    def __init__(
        self,
        recipe: BackendRecipe,
        torch_threads: int | None,
        cpus: list[int] | None,
        nice: int = 0,
    ) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(
            1,
            mp_context=ctx,
            initializer=_worker_init,
            initargs=(recipe, torch_threads, cpus, nice),
        )

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(self._pool, _worker_ping)

    async def infer(self, request: PolicyRequest) -> RunnerResult:
        loop = asyncio.get_running_loop()
        sent_wall = time.time()
        sent = time.perf_counter()
        reply, started_wall, compute_s = await loop.run_in_executor(
            self._pool, _worker_infer, request
        )
        total = time.perf_counter() - sent
        queue_s = max(0.0, started_wall - sent_wall)
        transfer_s = max(0.0, total - compute_s - queue_s)
        return RunnerResult(reply, compute_s, queue_s, transfer_s)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


class RemoteRunner(Runner):
    name = "remote"

    def __init__(self, backend: PolicyBackend) -> None:
        self.backend = backend

    async def start(self) -> None:
        await self.backend.astart()

    async def infer(self, request: PolicyRequest) -> RunnerResult:
        start = time.perf_counter()
        reply = await self.backend.ainfer(request)
        total = time.perf_counter() - start
        model_s = reply.timing.get("model_s")
        transfer = None if model_s is None else max(0.0, total - model_s)
        return RunnerResult(reply, model_s if model_s is not None else total, 0.0, transfer)

    def close(self) -> None:
        self.backend.close()
