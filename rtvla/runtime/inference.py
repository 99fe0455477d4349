"""The inference loop: plan a request, call the backend off-loop, validate, resample, merge.

Every request gets a line in `requests.jsonl`, failed or not. A reply that is not exactly
(H, D) finite numbers is rejected before it touches the buffer (`chunk_rejected`); a merge is
staged by the strategy and committed by the core, so a strategy that raises changes nothing.
After `max_consecutive_failures` failed requests in a row the episode stops with that reason.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence

import numpy as np
import structlog

from rtvla.clock.base import Clock
from rtvla.config.models import InferenceConfig, ResampleConfig
from rtvla.core.buffer import ActionBuffer
from rtvla.core.history import PublishedHistory
from rtvla.core.resample import resample
from rtvla.core.ticks import TickGrid
from rtvla.core.types import Chunk, Observation, PolicyRequest, RequestPlan
from rtvla.interfaces.strategy import PlanningContext, Strategy
from rtvla.runtime.collector import Collector
from rtvla.runtime.delay import DelayEstimator
from rtvla.runtime.errors import EpisodeStop
from rtvla.runtime.executor import Runner, RunnerResult
from rtvla.runtime.ids import RunIds
from rtvla.runtime.stats import RunStats
from rtvla.runtime.watchdog import Watchdog
from rtvla.trace.writer import TraceWriter

log = structlog.get_logger("rtvla.inference")


class RejectedReply(ValueError):
    """A reply that failed validation; it never reached the buffer."""


def validate_actions(actions: object, horizon: int, action_dim: int) -> np.ndarray:
    """The reply's actions as float64 (H, D), or RejectedReply naming what is wrong."""
    try:
        arr = np.asarray(actions)
    except Exception as exc:  # ragged lists and the like
        raise RejectedReply(f"actions are not an array: {exc}") from exc
    if arr.dtype.kind not in "fiu":
        raise RejectedReply(f"actions have dtype {arr.dtype}, expected numbers")
    if arr.shape != (horizon, action_dim):
        raise RejectedReply(f"actions have shape {arr.shape}, expected ({horizon}, {action_dim})")
    arr = arr.astype(np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        rows = sorted({int(i) for i in np.nonzero(bad)[0]})
        raise RejectedReply(f"non-finite actions at indices {rows[:10]}")
    return arr


def missing_inputs(
    obs: Observation,
    required: frozenset[str],
    now: float | None = None,
    max_age_s: float | None = None,
) -> list[str]:
    """The required inputs ("state", "image:<cam>", "extra:<key>") the observation lacks, or
    has only older than `max_age_s` by its sensor's reported stamp (named "... (stale)")."""
    missing = []
    for name in sorted(required):
        kind, _, key = name.partition(":")
        if kind == "state":
            ok, sensor = obs.state is not None and np.asarray(obs.state).size > 0, "state"
        elif kind == "image":
            ok, sensor = key in obs.images, key
        elif kind == "extra":
            ok, sensor = key in obs.extras, None
        else:  # an input kind the core does not know is the backend's to check
            ok, sensor = True, None
        if not ok:
            missing.append(name)
            continue
        stamp = obs.sensor_stamps.get(sensor) if sensor else None
        known = max_age_s is not None and now is not None and stamp is not None
        if known and now - stamp > max_age_s:
            missing.append(f"{name} (stale)")
    return missing


class InferenceLoop:
    def __init__(
        self,
        *,
        clock: Clock,
        grid: TickGrid,
        collector: Collector,
        strategy: Strategy,
        buffer: ActionBuffer,
        history: PublishedHistory,
        runner: Runner,
        estimator: DelayEstimator,
        rate_hz: float | None,
        horizon: int,
        action_dim: int,
        action_period: float,
        resampling: ResampleConfig,
        gripper_dims: Sequence[int],
        required_inputs: frozenset[str],
        config: InferenceConfig,
        ids: RunIds,
        seed: int,
        trace: TraceWriter,
        stats: RunStats,
        watchdog: Watchdog | None = None,
    ) -> None:
        self.clock = clock
        self.watchdog = watchdog
        self.grid = grid
        self.collector = collector
        self.strategy = strategy
        self.buffer = buffer
        self.history = history
        self.runner = runner
        self.estimator = estimator
        self.period = None if rate_hz is None else 1.0 / rate_hz
        self.horizon = horizon
        self.action_dim = action_dim
        self.action_period = action_period
        self.resampling = resampling
        self.gripper_dims = tuple(gripper_dims)
        self.required_inputs = required_inputs
        self.config = config
        self.ids = ids
        self.seed = seed
        self.trace = trace
        self.stats = stats
        self.episode = 0
        self.consecutive_failures = 0

    def reset(self, episode: int, seed: int) -> None:
        self.episode = episode
        self.seed = seed
        self.consecutive_failures = 0

    # --- pacing --------------------------------------------------------------------------

    async def _wait_for_turn(self, last_send: float | None) -> float:
        timer_deadline = self.clock.now()
        if self.period is not None and last_send is not None:
            timer_deadline = max(timer_deadline, last_send + self.period)
        await self.clock.sleep_until(timer_deadline)
        while True:
            try:
                gate = self.strategy.earliest_request_tick(self.buffer)
            except Exception as exc:  # a plugin bug: no request until it answers again
                self.stats.errors += 1
                self.trace.event("error", source="strategy.earliest_request_tick", error=repr(exc))
                await self.clock.sleep_until(self.clock.now() + self.config.error_backoff_s)
                continue
            if gate is None or self.grid.due(gate) <= self.clock.now():
                return self.clock.now()
            await self.clock.sleep_until(self.grid.due(gate))

    async def _observation(self, fresh_after: float | None, newer_than: int) -> Observation:
        """The next usable observation: one that carries every input the policy requires.

        Waits at most `input_wait_s`, then stops the episode naming what was missing.
        """
        started = self.clock.now()
        seq = newer_than
        while True:
            remaining = self.config.input_wait_s - (self.clock.now() - started)
            try:
                obs = await asyncio.wait_for(
                    self.collector.wait_for(fresh_after, newer_than=seq), max(remaining, 0.0)
                )
            except TimeoutError:
                last = self.collector.latest
                lacking = (
                    missing_inputs(
                        last, self.required_inputs, self.clock.now(), self.config.max_input_age_s
                    )
                    if last
                    else ["observation"]
                )
                raise EpisodeStop(
                    "missing_inputs",
                    f"no observation with {lacking} within {self.config.input_wait_s} s",
                ) from None
            lacking = missing_inputs(
                obs, self.required_inputs, self.clock.now(), self.config.max_input_age_s
            )
            if not lacking:
                return obs
            self.stats.count("observations_incomplete")
            seq = obs.seq

    async def run(self) -> None:
        last_send: float | None = None
        last_seq = -1  # never two requests from one observation
        while True:
            t_request = await self._wait_for_turn(last_send)
            fresh_after = t_request if self.strategy.fresh_observation else None
            obs = await self._observation(fresh_after, last_seq)
            last_seq = obs.seq
            last_send = self.clock.now()
            try:
                await self.request_once(obs)
                self.consecutive_failures = 0
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                self.consecutive_failures += 1
                if not isinstance(exc, RejectedReply):
                    self.stats.errors += 1
                    self.trace.event("error", source="inference", error=repr(exc))
                    log.error("inference failed", error=repr(exc))
                if self.consecutive_failures >= self.config.max_consecutive_failures:
                    raise EpisodeStop(
                        "inference_failed",
                        f"{self.consecutive_failures} failed requests in a row, last: {exc}",
                    ) from exc
                await self.clock.sleep_until(self.clock.now() + self.config.error_backoff_s)

    # --- one request ---------------------------------------------------------------------

    def _planning_context(self, obs: Observation) -> PlanningContext:
        now = self.clock.now()
        start_tick = self.grid.first_tick_after(obs.stamp)
        now_tick = self.grid.first_tick_at_or_after(now)
        latency = self.estimator.latency()
        delay = self.estimator.delay_ticks(
            self.grid,
            now,
            start_tick,
            self.buffer.first_writable_tick(now_tick),
            latency.expected_roundtrip_s,
        )
        return PlanningContext(
            obs=obs,
            now=now,
            now_tick=now_tick,
            start_tick=start_tick,
            delay=delay,
            latency=latency,
            buffer=self.buffer,
            history=self.history,
            strategy=self.strategy.ctx,
        )

    def _request(self, request_id: int, obs: Observation, plan: RequestPlan, start_tick: int):
        return PolicyRequest(
            request_id=request_id,
            state=obs.state,
            images=obs.images,
            prompt=obs.prompt,
            plan=plan,
            noise_seed=hash((self.seed, request_id)) & 0x7FFFFFFF,
            extras=obs.extras,
            start_offset_s=self.grid.due(start_tick) - obs.stamp,
        )

    @staticmethod
    def _chunk_start(plan: RequestPlan, k0: int) -> int:
        if plan.start_tick is None:
            return k0
        if plan.start_tick < k0:
            raise ValueError(f"plan.start_tick {plan.start_tick} is before k0 {k0}")
        return int(plan.start_tick)

    def _record(self, base: dict, **fields) -> None:
        self.trace.write("requests", {**base, **fields})

    async def request_once(self, obs: Observation) -> Chunk | None:
        request_id = self.ids.next("request")
        ctx = self._planning_context(obs)
        base = {
            "request": request_id,
            "episode": self.episode,
            "obs_seq": obs.seq,
            "obs_stamp": obs.stamp,
            "obs_received": obs.received,
            "obs_age_s": ctx.obs_age_s,
            "sensor_stamps": obs.sensor_stamps,
            "planned": ctx.now,
            "start_tick": ctx.start_tick,
            "delay_estimated": ctx.delay,
            "expected_roundtrip_s": ctx.latency.expected_roundtrip_s,
            "runner": self.runner.name,
        }
        try:
            plan = self.strategy.plan(ctx)
            chunk_start = self._chunk_start(plan, ctx.start_tick)
        except Exception as exc:
            self._record(base, chunk=None, error=f"plan: {exc!r}")
            raise
        request = self._request(request_id, obs, plan, chunk_start)
        t_send = self.clock.now()
        self.stats.requests_sent += 1
        base.update(
            sent=t_send,
            horizon=plan.horizon,
            prefix_len=0 if plan.prefix_valid is None else int(plan.prefix_valid.sum()),
        )
        try:
            result = await self.runner.infer(request)
        except Exception as exc:
            self._record(base, chunk=None, received=self.clock.now(), error=repr(exc))
            raise
        t_recv = self.clock.now()
        timing = self._timing(result, t_send, t_recv)
        try:
            model_actions = validate_actions(result.reply.actions, self.horizon, self.action_dim)
        except RejectedReply as exc:
            self.stats.count("chunks_rejected")
            self._record(base, chunk=None, received=t_recv, rejected=str(exc), **timing)
            self.trace.event("chunk_rejected", request=request_id, reason=str(exc))
            log.warning("chunk rejected", request=request_id, reason=str(exc))
            self.strategy.on_chunk_rejected(request_id, str(exc))
            raise
        return self._accept(
            base, request_id, obs, plan, ctx, chunk_start, model_actions, t_send, t_recv, timing
        )

    def _timing(self, result: RunnerResult, t_send: float, t_recv: float) -> dict:
        timing = result.reply.timing
        local = result.transfer_s == 0.0
        return {
            "T_pre": timing.get("pre_s"),
            "T_up": timing.get("up_s", 0.0 if local else None),
            "T_model": result.compute_s,
            "T_down": timing.get("down_s", 0.0 if local else None),
            "T_transfer": result.transfer_s,
            "T_roundtrip": t_recv - t_send,
            "T_queue_executor": result.queue_s,
        }

    def _accept(
        self,
        base: dict,
        request_id: int,
        obs: Observation,
        plan: RequestPlan,
        ctx: PlanningContext,
        chunk_start: int,
        model_actions: np.ndarray,
        t_send: float,
        t_recv: float,
        timing: dict,
    ) -> Chunk:
        actions, positions = resample(
            model_actions,
            self.action_period,
            self.grid.period,
            self.resampling.method,
            self.gripper_dims,
            self.resampling.gripper,
        )
        now_tick = self.grid.first_tick_at_or_after(t_recv)
        ready_tick = max(self.buffer.first_writable_tick(now_tick), ctx.start_tick)
        chunk = Chunk(
            chunk_id=self.ids.next("chunk"),
            request_id=request_id,
            obs_seq=obs.seq,
            obs_stamp=obs.stamp,
            start_tick=chunk_start,
            obs_tick=ctx.start_tick,
            ready_tick=ready_tick,
            actions=actions,
            plan=plan,
            model_actions=model_actions,
            action_period=self.action_period,
            publish_period=self.grid.period,
        )
        placements: list[int | None] = [None] * chunk.horizon
        merge_error = None
        if ready_tick >= chunk.end_tick:
            # Useless, and an outlier: it must not pin the delay estimate at H.
            self.stats.count("chunks_expired")
            self.trace.event("chunk_expired", chunk=chunk.chunk_id, ready_tick=ready_tick)
        else:
            staged = self.buffer.stage()
            try:
                self.strategy.merge(chunk, staged)
                self.buffer.commit(staged)
                placements = staged.placements(chunk.chunk_id, chunk.horizon)
                if self.watchdog is not None:
                    self.watchdog.fresh(t_recv)
            except Exception as exc:
                merge_error = repr(exc)
            self.estimator.observe(t_recv - t_send, timing["T_model"])
        self.stats.chunks_received += 1
        self.stats.inference_latency.append(t_recv - t_send)
        queue = max(0.0, self.grid.due(ready_tick) - t_recv)
        self._record(
            base,
            chunk=chunk.chunk_id,
            received=t_recv,
            ready_tick=ready_tick,
            delay_realized=chunk.delay,
            T_queue=timing["T_queue_executor"] + queue,
            **({"merge_error": merge_error} if merge_error else {}),
            **timing,
        )
        self.trace.chunk(
            chunk,
            self.episode,
            placements=placements,
            delay_estimated=ctx.delay,
            positions=positions,
        )
        if merge_error is not None:
            raise RuntimeError(f"strategy merge failed (buffer unchanged): {merge_error}")
        return chunk
