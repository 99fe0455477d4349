"""The inference loop: ask the strategy for a request, call the backend off-loop, merge."""

from __future__ import annotations

import asyncio

import numpy as np
import structlog

from rtvla.clock.base import Clock
from rtvla.core.buffer import ActionBuffer
from rtvla.core.ticks import TickGrid
from rtvla.core.types import Chunk, PolicyRequest
from rtvla.interfaces.strategy import Strategy
from rtvla.runtime.collector import Collector
from rtvla.runtime.delay import DelayEstimator
from rtvla.runtime.executor import Runner
from rtvla.runtime.stats import RunStats
from rtvla.trace.writer import TraceWriter

log = structlog.get_logger("rtvla.inference")


class InferenceLoop:
    def __init__(
        self,
        *,
        clock: Clock,
        grid: TickGrid,
        collector: Collector,
        strategy: Strategy,
        buffer: ActionBuffer,
        runner: Runner,
        estimator: DelayEstimator,
        rate_hz: float | None,
        action_dim: int,
        seed: int,
        trace: TraceWriter,
        stats: RunStats,
        error_backoff_s: float = 0.5,
    ) -> None:
        self.clock = clock
        self.grid = grid
        self.collector = collector
        self.strategy = strategy
        self.buffer = buffer
        self.runner = runner
        self.estimator = estimator
        self.period = None if rate_hz is None else 1.0 / rate_hz
        self.action_dim = action_dim
        self.seed = seed
        self.trace = trace
        self.stats = stats
        self.error_backoff_s = error_backoff_s
        self.episode = 0
        self._request_id = 0
        self._chunk_id = 0

    def reset(self, episode: int) -> None:
        self.episode = episode

    async def _wait_for_turn(self, last_send: float | None) -> float:
        timer_deadline = self.clock.now()
        if self.period is not None and last_send is not None:
            timer_deadline = max(timer_deadline, last_send + self.period)
        await self.clock.sleep_until(timer_deadline)
        while True:
            gate = self.strategy.earliest_request_tick(self.buffer)
            if gate is None or self.grid.due(gate) <= self.clock.now():
                return self.clock.now()
            await self.clock.sleep_until(self.grid.due(gate))

    async def run(self) -> None:
        last_send: float | None = None
        last_seq = -1  # never two requests from one observation
        while True:
            t_request = await self._wait_for_turn(last_send)
            fresh_after = t_request if self.strategy.fresh_observation else None
            obs = await self.collector.wait_for(fresh_after, newer_than=last_seq)
            last_seq = obs.seq
            last_send = self.clock.now()
            try:
                await self.request_once(obs)
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                self.stats.errors += 1
                self.trace.event("error", source="inference", error=repr(exc))
                log.error("inference failed", error=repr(exc))
                await self.clock.sleep_until(self.clock.now() + self.error_backoff_s)

    async def request_once(self, obs) -> Chunk:
        request_id = self._request_id
        self._request_id += 1
        start_tick = self.grid.first_tick_after(obs.stamp)
        delay_estimate = self.estimator.estimate()
        plan = self.strategy.plan(obs, start_tick, self.buffer, delay_estimate)
        request = PolicyRequest(
            request_id=request_id,
            state=obs.state,
            images=obs.images,
            prompt=obs.prompt,
            plan=plan,
            noise_seed=hash((self.seed, request_id)) & 0x7FFFFFFF,
            extras=obs.extras,
        )
        t_send = self.clock.now()
        self.stats.requests_sent += 1
        result = await self.runner.infer(request)
        t_recv = self.clock.now()
        actions = np.asarray(result.reply.actions, dtype=np.float64)
        if actions.ndim != 2 or actions.shape[1] != self.action_dim:
            raise ValueError(
                f"policy returned actions of shape {actions.shape}, expected (H, {self.action_dim})"
            )
        now_tick = self.grid.first_tick_at_or_after(t_recv)
        ready_tick = max(self.buffer.first_writable_tick(now_tick), start_tick)
        chunk = Chunk(
            chunk_id=self._chunk_id,
            request_id=request_id,
            obs_seq=obs.seq,
            obs_stamp=obs.stamp,
            start_tick=start_tick,
            ready_tick=ready_tick,
            actions=actions,
            plan=plan,
        )
        self._chunk_id += 1
        self.strategy.merge(chunk, self.buffer)
        self.estimator.observe(chunk.delay)
        self.stats.chunks_received += 1
        self.stats.inference_latency.append(t_recv - t_send)
        timing = result.reply.timing
        self.trace.write(
            "requests",
            {
                "request": request_id,
                "chunk": chunk.chunk_id,
                "episode": self.episode,
                "obs_seq": obs.seq,
                "obs_stamp": obs.stamp,
                "obs_received": obs.received,
                "sensor_stamps": obs.sensor_stamps,
                "sent": t_send,
                "received": t_recv,
                "start_tick": start_tick,
                "ready_tick": ready_tick,
                "delay_estimated": delay_estimate,
                "delay_realized": chunk.delay,
                "horizon": plan.horizon,
                "prefix_len": 0 if plan.prefix_valid is None else int(plan.prefix_valid.sum()),
                "runner": self.runner.name,
                "T_pre": timing.get("pre_s"),
                "T_up": timing.get("up_s", 0.0 if result.transfer_s == 0.0 else None),
                "T_model": result.compute_s,
                "T_down": timing.get("down_s", 0.0 if result.transfer_s == 0.0 else None),
                "T_transfer": result.transfer_s,
                "T_queue": result.queue_s + max(0.0, self.grid.due(ready_tick) - t_recv),
                "T_roundtrip": t_recv - t_send,
            },
        )
        self.trace.chunk(chunk, self.episode)
        return chunk
